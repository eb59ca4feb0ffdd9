"""One replica of N = 10⁴ cells through the whole pipeline on the CPU (docs/performance.md, "Large systems").

The sweep plans it (device bytes as warp_pf.layout), runs 18 steps (0.3 s each on one core), writes its
tables, the phase-diagram figures and the hexatic report of its last sample.  18 steps from the lattice
leave a crystal: every check below is a fact about a crystal of 10⁴ cells in the paper's box.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

LARGE = """
[system]
n = 100
[grid]
points = [[0.1, 2.0]]
replicas = 1
seed = 29
[protocol]
relax_steps = 2
equilibrate_steps = 0
production_steps = 16
sample_every = 2
checkpoint_every = 16
[numerics]
L = 41
[run]
device = "cpu"
output = "{out}"
keep = "full"
"""


def test_ten_thousand_cells_run_and_are_analysed(tmp_path, capsys):
    from warp_pf import layout
    from warp_pf.reports.hexatic import main as hexatic_main
    from warp_pf.reports.phase_diagram import main as figures_main
    from warp_pf.sweep import main as sweep_main

    cfg = tmp_path / "large.toml"
    cfg.write_text(LARGE.format(out=tmp_path / "res"))
    assert sweep_main([str(cfg), "--dry-run"]) == 0
    dry = capsys.readouterr().out
    dev = layout.replica_device_bytes(10_000, 41, (1600, 1385), "float32")
    assert dev == 243_752_000  # 2 × 10⁴ × 52² × 4 B of φ, 3 × 1600 × 1385 × 4 B of h, 84 B a cell
    assert "box 1600×1385" in dry and f"{dev / 2**20:.1f} MiB on the device" in dry
    assert sweep_main([str(cfg)]) == 0
    res = tmp_path / "res"
    pts = pd.read_csv(res / "points.csv")
    assert len(pts) == 1 and pts["N"].iloc[0] == 10_000 and pts["n_ok"].iloc[0] == 1
    # 18 steps of φ relaxation move no centre by more than a fraction of a site: the lattice's order
    assert pts["psi6_mean"].iloc[0] > 0.95 and pts["defects_mean"].iloc[0] == 0.0
    assert figures_main([str(res)]) == 0
    assert (res / "figures" / "phase_diagram.png").is_file()
    assert hexatic_main([str(res), "--snapshots", "1", "--figures"]) == 0
    t = pd.read_csv(res / "hexatic.csv")
    row = t.iloc[0]
    assert row["N"] == 10_000 and row["snapshots"] == 1 and row["r_max"] > 690
    # a crystal: long-range bond order, algebraic or flat C_G, no defect, nothing wraps
    assert row["g6_kind"] == "constant" and row["CG_kind"] in ("constant", "algebraic")
    assert row["phase"] == row["phase_kthny"] == "solid" and row["defect_fraction"] == 0.0
    assert row["percolation_probability"] == 0 and row["ordered_fraction"] == 1.0
    assert np.isfinite(row["chi6"]) and row["chi6"] >= 0
    assert (res / "figures" / "defect_clusters_N10000_d0.1_Pe2.png").is_file()
