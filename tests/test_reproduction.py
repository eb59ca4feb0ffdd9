"""analysis.reproduction: the report compares what the committed pieces say with the paper's claims."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from analysis.reproduction import NAMED, _v, paper_at, report, verdicts
from warp_pf.config import resolve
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
    # a piece not run yet is described by its ensemble: N = 36, 3 replicas, 2e6 steps × 0.5 × 1e-4
    assert "N = 36, 3 replicas, D_r t = 100 of production (2e6 steps × Δt 0.5 × D_r 0.0001" in text
    named = text.split("Its replicas one by one")[0]
    rows = {ln.split(" | ")[0].strip("| "): ln for ln in named.splitlines() if ln.startswith("| (")}
    for d, pe, _, _ in NAMED:
        line = rows[f"({_v(d)}, {_v(pe)})"]
        p = pts[(pts["d"] == d) & (pts["Pe"] == pe)]
        if p.empty:
            assert "not run yet" in line
            continue
        p = p.iloc[0]
        # N = 9 and one replica: nothing the paper says at N = 100 compares, and nothing is decided
        assert f"{p['label_dynamical']} / {p['label_A']} / (cannot reach SL)" in line
        assert "N = 100 label, not comparable at N = 9" in line and "**undecided**" in line
        assert line.endswith("not comparable |")
    assert "(scaled for the run's samples: 1/√samples)" in text
    assert "- N = 36 diagram: all 6 shards" in text


@pytest.mark.slow  # a long and a short sweep: the full suite
def test_the_short_run_check_sets_the_cut_runs_labels_beside_the_full_ones(tmp_path):
    """With the N = 100 piece landed (here a tiny stand-in that kept a production prefix), the report reads
    it as a short run and compares the labels point by point; the check leaves the missing list."""
    from warp_pf import config as C
    from warp_pf.plan import stored_plan
    from warp_pf.tables import short_run

    cfg = tmp_path / "long.toml"
    longer = "production_steps = 800\nmsd_prefix = 400\nfields_every = 100"  # a prefix, and structure rows
    cfg.write_text(BODY.replace("production_steps = 400", longer))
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
    # the stand-in kept structure rows at its 8 snapshots: the KS table has every comparison of every point,
    # p no smaller than the permutations allow
    ks = text.split("## Overlap and defects")[1].split("## ")[0]
    rows = [ln for ln in ks.splitlines() if ln.startswith("| (") and not ln.startswith("| (d, Pe)")]
    assert len(rows) == 4 * 5 and "six vs negative" in ks and "p from 999 permutations" in ks
    ps = [float(ln.split(" | ")[6]) for ln in rows if ln.split(" | ")[6] != "nan"]
    assert ps and min(ps) >= 1 / 1000


# another Δt, D_r and sample_every than the paper's: every time in the report must follow them
OTHER = """
[system]
n = 3
[model]
Dr = 2e-4
[grid]
points = [[0.1, 1.6], [2.0, 0.6]]
replicas = 2
seed = 5
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = 400
sample_every = 20
checkpoint_every = 200
[numerics]
L = 41
dt = 0.25
[run]
device = "cpu"
keep = "series"
output = "unused"
[analysis]
figure = false
min_duration = {min_duration}
"""


def test_every_time_in_the_report_is_computed_from_the_config(tmp_path):
    """Runs at Δt = 0.25, D_r = 2e-4, a sample every 20 steps (the paper: 0.5, 1e-4, 1000): 400
    production steps are D_r t = 400 · 0.25 · 2e-4 = 0.02 in 20 samples, 1000 per 1/D_r; the fit
    window is 1/4 to 3/4 of the longest lag, 19 · 20 · 0.25 δt = D_r t 0.019: [0.00475, 0.01425].
    Method B's min_duration of 0.005/D_r is 25 δt = 5 samples: 4 dwells fit, method B can return SL; at
    0.01/D_r (10 samples) only 2 fit and the report must say it cannot.  A piece not yet run is
    described by its ensemble file: 1e6 steps of Δt 0.25 at D_r 2e-4 are D_r t = 50."""
    data, ens = tmp_path / "data", tmp_path / "ensembles"
    for name, md in (("cpu_short_n36", 0.005), ("cpu_long_n36_sl", 0.01)):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(OTHER.format(min_duration=md))
        out = data / name / "shard_0of1" if name == "cpu_short_n36" else data / name
        assert main([str(cfg), "--out", str(out)]) == 0
    ens.mkdir()
    (ens / "repro_n36.toml").write_text(
        OTHER.format(min_duration=5.0).replace("production_steps = 400", "production_steps = 1_000_000")
    )
    text = report(data, tmp_path / "figures", ens)
    short = text.split("## Named points, N = 9, CPU short run")[1].split("## Named points")[0]
    long = text.split("## Named points, N = 9, CPU run of (0.1, 2.4)")[1].split("## ")[0]
    assert short.startswith(" (D_r t = 0.02)") and long.startswith(" (D_r t = 0.02)")
    for part in (short, long):
        assert "production D_r t = 0.02, 20 samples a replica, 1000 per 1/D_r" in part
        # printed to 3 significant digits: half a unit of the third, at most 5e-3 relative
        a, b = re.search(r"fit window is D_r t ∈ \[([0-9.e-]+), ([0-9.e-]+)\]", part).groups()
        assert float(a) == pytest.approx(0.00475, rel=5e-3) and float(b) == pytest.approx(0.01425, rel=5e-3)
    # the report labels under the default rule set, the authors': a change stands once it has lasted
    # min_duration (the frame of the change and 5, resp. 10 more), the look-ahead cut at the ends
    assert "lasted 0.005/D_r ≈ 5 samples, the look-ahead cut at the ends, so a replica holds at most 4 jumps" in short
    assert "enough for method B's 2 jumps" in short
    assert "lasted 0.01/D_r ≈ 10 samples, the look-ahead cut at the ends, so a replica holds at most 2 jumps" in long
    assert "only through a short first or last excursion (with every dwell 0.01/D_r long: 0 jumps)" in long
    assert "cannot return SL" not in short
    assert "N = 9, 2 replicas, D_r t = 50 of production (1e6 steps × Δt 0.25 × D_r 0.0002" in text


def test_like_with_like_and_undecided_count_as_neither_agreement_nor_disagreement():
    import pandas as pd

    sw = resolve({"grid": {"d": [0.1], "Pe": [1.6]}})
    assert sw.method_b_reachable and sw.production_drt == pytest.approx(1000)
    solid = pd.Series(dict(D_eff=1e-5, D_eff_se=1e-6, psi6_sem=1e-4, psi6_sem_se=1e-5, label_dynamical="solid"))
    solid = pd.concat([solid, pd.Series(dict(label_A="solid", label_B="solid"))])
    assert verdicts(solid, sw, "solid") == {"dyn.": "yes", "A": "yes", "B": "yes"}
    assert verdicts(solid, sw, "liquid") == {"dyn.": "no", "A": "no", "B": "no"}
    near = solid.copy()
    near["D_eff"] = 4.5e-4  # 0.4 errors of 1.2e-4 below 5e-4
    near["D_eff_se"] = 1.2e-4
    assert verdicts(near, sw, "solid") == dict.fromkeys(("dyn.", "A", "B"), "undecided")
    assert verdicts(solid, sw, None) == dict.fromkeys(("dyn.", "A", "B"), "not comparable")
    # an SL is A's and B's to find; in a run too short for B, B compares nothing: 200 samples hold one jump
    # under our smoothing, two under the authors' hold (a short first or last excursion stands)
    short = {"grid": {"d": [0.1], "Pe": [1.6]}, "protocol": {"production_steps": 200_000}}
    ours = resolve({**short, "analysis": {"rule_set": "ours"}})
    assert verdicts(solid, ours, "SL") == {"A": "no", "B": "cannot reach SL"}
    assert verdicts(solid, resolve(short), "SL") == {"A": "no", "B": "no"}
    # a label the run cannot decide counts as neither, whatever its errors
    told = solid.copy()
    told["label_A"] = "undecided"
    assert verdicts(told, sw, "solid") == {"dyn.": "yes", "A": "undecided", "B": "yes"}
    # the paper's labels are for N = 100; at N = 36 the SM's text carries d > 1, and a solid at d < 1
    assert paper_at(100, 0.1, "SL")[0] == "SL" and paper_at(36, 2.0, "liquid")[0] == "liquid"
    assert paper_at(36, 0.1, "solid")[0] == "solid"
    assert paper_at(36, 0.1, "SL")[0] is None and paper_at(36, 0.1, "liquid")[0] is None
    assert paper_at(400, 2.0, "liquid") == (None, "N = 100 label, not comparable at N = 400")
    assert np.isfinite(sw.deff_window_drt).all() and sw.deff_window_drt == pytest.approx((250, 750), abs=0.05)


def test_the_times_the_ensembles_comments_quote_are_their_configs():
    """Every "D_r t = X" in an ensemble's comments is an interval its own config makes (production,
    equilibration, relaxation, MSD prefix, snapshot, MSD, sample or checkpoint spacing: steps · Δt · D_r)
    or another ensemble's production, and every "D_r t ∈ [a, b]" is a D̄_eff fit window of an ensemble
    (the paper's [250, 750] among them) — to 1 %, the comments' rounding.  The CPU short run's comments
    said D_r t = 20 for its 2e5 steps (twice the truth), the long run's 50 for 25: neither passes."""
    from pathlib import Path

    from warp_pf.config import load_toml

    root = Path(__file__).resolve().parents[1] / "ensembles"
    sweeps = {p.name: resolve(load_toml(p)) for p in sorted(root.glob("*.toml"))}
    productions = [sw.production_drt for sw in sweeps.values()]
    windows = [sw.deff_window_drt for sw in sweeps.values()]
    checked = 0
    for name, sw in sweeps.items():
        pr = sw.protocol
        own = [
            sw.drt(s)
            for s in (pr.production_steps, pr.equilibrate_steps, pr.relax_steps, pr.msd_prefix, pr.fields_every)
            + (pr.msd_every, pr.sample_every, pr.checkpoint_every)
            if s
        ]
        comments = "\n".join(ln for ln in (root / name).read_text().splitlines() if ln.lstrip().startswith("#"))
        for x in re.findall(r"D_r t = ([0-9][0-9.]*)", comments):
            assert any(float(x) == pytest.approx(v, rel=0.01) for v in own + productions), (name, x)
            checked += 1
        for a, b in re.findall(r"D_r t ∈ \[([0-9.]+), ([0-9.]+)\]", comments):
            assert any((float(a), float(b)) == pytest.approx(w, rel=0.01) for w in windows), (name, a, b)
            checked += 1
    assert checked >= 15
    # the two CPU runs of docs/data: 2e5 and 5e5 steps of 5e-5 each; 5/D_r = 100 samples of 1e3 steps
    short, long = sweeps["cpu_short_n36.toml"], sweeps["cpu_long_n36_sl.toml"]
    assert short.production_drt == pytest.approx(10) and long.production_drt == pytest.approx(25)
    assert short.min_duration_samples == long.min_duration_samples == 100
    # under the authors' hold (the default) a short first or last dwell stands: 200 samples hold 2 jumps,
    # none with every dwell 101 frames long; under our smoothing 2 dwells of 100, one jump
    assert (short.method_b_dwells, short.method_b_jumps, short.method_b_reachable) == (2, (2, 0), True)
    assert (long.method_b_dwells, long.method_b_jumps, long.method_b_reachable) == (5, (5, 3), True)
    ours = [sw.with_overrides([("analysis.rule_set", "ours")]) for sw in (short, long)]
    assert [(sw.method_b_jumps, sw.method_b_reachable) for sw in ours] == [((1, 1), False), ((4, 4), True)]
