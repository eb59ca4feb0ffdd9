"""The committed first-look data of issue 29 (docs/hexatic.md §8) are what the code computes from them.

* docs/data/cpu_n36_positions reruns replica 0 of the committed docs/data/cpu_short_n36 points with
  positions kept: same task seeds, so its |Ψ6| series is the committed one's first 100 samples (a replica's
  trajectory does not depend on its batch or on what the run keeps; |Ψ6| agrees to its last bits, 4e-16,
  where another trajectory would differ by > 1e-4);
* in docs/data/cpu_n900_first_look the positions give back the runner's |Ψ6|(t) and ⟨|ΔN_nn|⟩(t), and the
  committed defect_clusters.csv is what ``--cluster-series`` computes from them;
* both committed hexatic.csv are what the report computes now (the structural phase, its exponents and
  their bootstrap errors, seeded): a change of the rule shows here until the reports are regenerated
  (the commands are in docs/hexatic.md §8).
"""

from __future__ import annotations

import io
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from warp_pf.analysis.neighbors import BondOrder
from warp_pf.reports.hexatic import analyse, cluster_series

DATA = Path(__file__).resolve().parents[1] / "docs" / "data"


def _series(path: Path) -> dict:
    out = {}
    for f in sorted(path.glob("**/trajectories/batch_*.h5")):
        with h5py.File(f, "r") as h:
            par = {k: h["parameters"][k][()] for k in ("d", "Pe", "replica")}
            psi = h["observables/psi6/value"][()]
            for b in range(len(par["d"])):
                out[(round(float(par["d"][b]), 6), round(float(par["Pe"][b]), 6), int(par["replica"][b]))] = psi[:, b]
    return out


def test_the_n36_positions_rerun_is_the_committed_short_run():
    rerun = _series(DATA / "cpu_n36_positions")
    short = _series(DATA / "cpu_short_n36")
    assert len(rerun) == 5
    for key, psi in rerun.items():
        assert key[2] == 0 and len(psi) == 100
        assert np.allclose(psi, short[key][:100], rtol=0, atol=1e-12), key  # the same replica


def test_the_n900_positions_give_back_the_runners_observables_and_the_committed_clusters():
    res = DATA / "cpu_n900_first_look"
    f = next((res / "trajectories").glob("batch_*.h5"))
    with h5py.File(f, "r") as h:
        pos = h["particles/cells/position/value"][:, 0]
        psi = h["observables/psi6/value"][:, 0]
        dnn = h["observables/defects/value"][:, 0]
        box = tuple(h["particles/cells/box/edges"][()])
    assert pos.shape == (80, 900, 2)
    bo = BondOrder(box, workers=1).compute(pos)
    assert np.allclose(bo.psi6, psi, rtol=0, atol=1e-12) and np.allclose(bo.defects, dnn, rtol=0, atol=1e-12)
    committed = pd.read_csv(res / "defect_clusters.csv")
    again = cluster_series([res])
    pd.testing.assert_frame_equal(again.reset_index(drop=True), committed, check_dtype=False)
    # each defect has |ΔN_nn| ≥ 1: the defect fraction never exceeds ⟨|ΔN_nn|⟩, and both vanish together
    frac = again["defect_fraction"].to_numpy()
    assert np.all(frac <= dnn + 1e-12) and np.array_equal(frac == 0, dnn == 0)


def test_the_committed_hexatic_reports_are_what_the_report_computes():
    for name in ("cpu_n36_positions", "cpu_n900_first_look"):
        res = DATA / name
        table, _ = analyse([res], snapshots=20, say=lambda *_: None)
        # through CSV, as committed (an empty note reads back as NaN)
        again = pd.read_csv(io.StringIO(table.to_csv(index=False))).drop(columns="analysis_s")
        committed = pd.read_csv(res / "hexatic.csv").drop(columns="analysis_s")
        pd.testing.assert_frame_equal(again, committed, check_dtype=False, rtol=1e-9)
    assert committed["phase"].iloc[0] == "solid" and committed["phase_kthny"].iloc[0] == "hexatic"
