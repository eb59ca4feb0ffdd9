"""analysis.reproduction: the report compares what the committed pieces say with the paper's claims."""

from __future__ import annotations

import pandas as pd

from analysis.reproduction import NAMED, _v, report
from warp_pf.sweep import main

BODY = """
[system]
n = 3
[grid]
points = [[0.1, 1.6], [0.1, 2.4], [0.1, 3.0], [2.0, 0.6]]
replicas = 1
seed = 3
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = 400
sample_every = 50
checkpoint_every = 200
[numerics]
L = 41
[run]
device = "cpu"
keep = "series"
output = "unused"
[analysis]
figure = false
psi6_sem_threshold = 5e-3
"""


def test_report_lists_each_named_point_with_its_labels_and_what_is_missing(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text(BODY)
    data = tmp_path / "data"
    # one of two shards of the "CPU short run" landed, the other not yet
    assert main([str(cfg), "--shard", "0/2", "--out", str(data / "cpu_short_n36" / "shard_0of2")]) == 0
    text = report(data, tmp_path / "figures")
    pts = pd.read_csv(data / "cpu_short_n36" / "shard_0of2" / "points.csv")
    assert "2 of 4 points (2 replicas) from 1 piece(s) [0/2]; missing shards 1/2" in text
    assert "N = 36 phase diagram (GPU; paper grid, 3 replicas, D_r t = 100)**: nothing finished yet" in text
    rows = {ln.split(" | ")[0].strip("| "): ln for ln in text.splitlines() if ln.startswith("| (")}
    for d, pe, want, _ in NAMED:
        line = rows[f"({_v(d)}, {_v(pe)})"]
        p = pts[(pts["d"] == d) & (pts["Pe"] == pe)]
        if p.empty:
            assert "not run yet" in line
            continue
        p = p.iloc[0]
        assert f"{p['label_dynamical']} / {p['label_A']} / {p['label_B']}" in line
        if want == "SL":
            assert line.endswith(
                f"A {'yes' if p['label_A'] == 'SL' else 'no'}, B {'yes' if p['label_B'] == 'SL' else 'no'} |"
            )
        else:
            assert f"dyn. {'yes' if p['label_dynamical'] == want else 'no'}" in line
    assert "(scaled for the short run: 1/√samples)" in text
    assert "- N = 36 diagram: all 6 shards" in text


def test_the_short_run_check_sets_the_cut_runs_labels_beside_the_full_ones(tmp_path):
    """With the N = 100 piece landed (here a tiny stand-in that kept a production prefix), the report reads
    it as a short run and compares the labels point by point; the check leaves the missing list."""
    from warp_pf import config as C
    from warp_pf.plan import stored_plan
    from warp_pf.tables import short_run

    cfg = tmp_path / "long.toml"
    cfg.write_text(BODY.replace("production_steps = 400", "production_steps = 800\nmsd_prefix = 400"))
    data = tmp_path / "data"
    out = data / "repro_n100_points"
    assert main([str(cfg), "--out", str(out)]) == 0
    text = report(data, tmp_path / "figures")
    assert "## The short-run check" in text and "The short-run check (N = 100 truncated" not in text
    sw = C.resolve(C.load_toml(cfg), [("run.output", str(out))])
    _, short_pts, _ = short_run(sw, out, stored_plan(out / "plan.json", sw))
    full = pd.read_csv(out / "points.csv")
    section = text.split("## The short-run check")[1].split("## Still missing")[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| (") and not ln.startswith("| (d, Pe)")]
    assert len(rows) == len(short_pts) == 4
    for (_, s), (_, f), ln in zip(short_pts.iterrows(), full.iterrows(), rows, strict=True):
        cols = ("label_dynamical", "label_A", "label_B")
        assert " / ".join(str(s[c]) for c in cols) in ln and " / ".join(str(f[c]) for c in cols) in ln
        assert ln.endswith("| yes |" if all(s[c] == f[c] for c in cols) else "| no |")
