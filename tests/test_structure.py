"""structure_table on a constructed batch file: per-run frame selection, failed replicas, labels, runs, no positions."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from warp_pf.analysis.structure import field_centres, local_overlap, shape_index
from warp_pf.geometry import paper_box, triangular_lattice
from warp_pf.h5md import write_h5md
from warp_pf.reports.structure import main, structure_table

L, RADIUS = 41, 10


def _disks(centres):
    """Fields (N, L, L) of sharp disks φ = 2 of radius 10 centred in their subdomains, and offsets."""
    yy, xx = np.mgrid[0:L, 0:L]
    c = L // 2
    disk = np.where((xx - c) ** 2 + (yy - c) ** 2 < RADIUS**2, 2.0, 0.0).astype(np.float32)
    off = np.rint(centres).astype(np.int32) - c
    return np.repeat(disk[None], len(centres), axis=0), off


def _batch(tmp_path, positions=True):
    """3 replicas × 3 frames of 16 cells: 0 a perfect lattice, 1 random points (defects), 2 failed."""
    box = paper_box(4)
    lat = triangular_lattice(4, box)
    rng = np.random.default_rng(0)
    F, B, N = 3, 3, len(lat)
    pos = np.empty((F, B, N, 2))
    pos[:, 0] = lat
    pos[:, 1] = rng.uniform(0, [box.Lx, box.Ly], size=(F, N, 2))
    pos[:, 2] = lat
    fields = np.empty((F, B, N, L, L), np.float32)
    offs = np.empty((F, B, N, 2), np.int32)
    for k in range(F):
        for b in range(B):
            fields[k, b], offs[k, b] = _disks(pos[k, b])
    step = np.arange(F) * 1000
    samples = dict(step=step, time=step * 0.5, position=pos, theta=np.zeros((F, B, N)), area=np.ones((F, B, N)))
    if not positions:  # fields kept, positions not: the centres come from the fields
        samples = dict(step=step, time=step * 0.5)
    params = dict(
        d=np.full(B, 0.1),
        Pe=np.full(B, 2.4),
        replica=np.arange(B),
        status=np.array(["ok", "ok", "non_finite"]),
    )
    obs = dict(psi6=np.zeros((F, B)), defects=np.zeros((F, B)))
    blocks = [(step, fields, offs)]  # one block of snapshots (a batch writes them segment by segment)
    write_h5md(tmp_path / "trajectories" / "batch_000.h5", (box.Lx, box.Ly), samples, params, obs, {}, blocks)
    return box, pos, fields, offs


def test_structure_table_pools_healthy_replicas_and_selects_frames_per_run(tmp_path):
    box, pos, fields, offs = _batch(tmp_path)
    df = structure_table(tmp_path)
    assert len(df) == 1
    r = df.iloc[0]
    assert r["replicas"] == 2  # the failed replica is left out
    assert r["frames"] == 6
    # the perfect lattice of replica 0 has no defect: only replica 1's frames enter the classes
    assert r["defect_frames"] == 3
    chi1 = np.stack([local_overlap(fields[k, 1], offs[k, 1], (box.Lx, box.Ly)) for k in range(3)])
    assert r["chi_all"] == pytest.approx(chi1.mean(), rel=1e-12)
    # every cell is the same digital disk: the class mean of A is its φ = 1 contour area
    assert r["area_all"] == pytest.approx(shape_index(fields[0, 0, 0]).area, rel=1e-12)
    assert r["area_all"] == pytest.approx(np.pi * RADIUS**2, rel=0.05)
    assert r["label_A"] == "unknown" and np.isfinite(r["ks_chi_all_vs_negative_D"])


def test_ks_tests_run_at_every_point_with_the_label_beside_them(tmp_path):
    _batch(tmp_path)
    pd.DataFrame([{"N": 16, "d": 0.1, "Pe": 2.4, "label_A": "solid", "label_B": "solid"}]).to_csv(
        tmp_path / "points.csv", index=False
    )
    r = structure_table(tmp_path).iloc[0]
    # a point labelled solid is tested all the same (the SM's named points, whatever our label)
    assert r["label_A"] == "solid" and r["label_B"] == "solid"
    assert np.isfinite(r["ks_chi_all_vs_negative_p"]) and np.isfinite(r["ks_chi_all_vs_negative_D"])
    assert np.isfinite(r["chi_negative"])


def test_runs_keeps_the_first_healthy_replicas(tmp_path):
    _batch(tmp_path)
    # replica 0 alone: the perfect lattice, no frame with a defect, so nothing to test
    r = structure_table(tmp_path, runs=1).iloc[0]
    assert r["replicas"] == 1 and r["frames"] == 3 and r["defect_frames"] == 0
    assert np.isnan(r["ks_chi_all_vs_negative_p"])
    # two runs (the SM's KS table) are both healthy replicas here: the same as all
    both = structure_table(tmp_path, runs=2).iloc[0]
    assert both.equals(structure_table(tmp_path).iloc[0])


def test_centres_from_the_fields_where_positions_are_not_kept(tmp_path):
    box, pos, fields, offs = _batch(tmp_path / "full")
    _batch(tmp_path / "fields_only", positions=False)
    # a digital disk centred on a site: its centre of mass is that site, wrapped into the box
    c = field_centres(fields, offs, (box.Lx, box.Ly))
    assert np.allclose(c, np.mod(np.rint(pos), [box.Lx, box.Ly]), atol=1e-9)
    a, b = structure_table(tmp_path / "full").iloc[0], structure_table(tmp_path / "fields_only").iloc[0]
    # without positions the table is still made: the same frames selected (replica 0's lattice has
    # no defect, replica 1's random points have defects in every frame) and the same χ (fields only)
    assert b["replicas"] == 2 and b["defect_frames"] == a["defect_frames"] == 3
    assert b["chi_all"] == pytest.approx(a["chi_all"], rel=1e-12)


def test_no_field_snapshots_is_said_clearly(tmp_path, capsys):
    (tmp_path / "trajectories").mkdir()
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "fields_every = 0" in err and "run.keep = 'series'" in err


# ------------------------------------------------------------------ KS p-values that hold under the null
def overlap_tracks(rng, effect=0.0, F=30, N=25, R=2, dwell=15.0, p_defect=0.2, offset=0.05, noise=0.05):
    """(χ, ΔN_nn class, replica) of R replicas × F frames × N cells, the correlations of a monolayer's
    overlap made worse: every cell keeps a static χ offset (σ = ``offset``) for the whole run plus AR(1)
    noise (τ_int = 9 frames), and its defect class (−1, 0, +1) is a telegraph process that stays a defect
    for ``dwell`` frames on average (``p_defect`` of the time).  χ is independent of the class unless
    ``effect`` ≠ 0: negative defects then have χ + effect, positive ones χ − effect (the SM's sign)."""
    a = 0.8
    vals, cls, grp = [], [], []
    leave = 1.0 / dwell
    enter = leave * p_defect / (1.0 - p_defect)
    for r in range(R):
        x = np.empty((F, N))
        x[0] = rng.normal(size=N)
        for t in range(1, F):
            x[t] = a * x[t - 1] + np.sqrt(1 - a * a) * rng.normal(size=N)
        c = np.empty((F, N), dtype=int)
        cur = np.where(rng.random(N) < p_defect, rng.choice([-1, 1], N), 0)
        for t in range(F):
            if t:
                u = rng.random(N)
                sign = rng.choice([-1, 1], N)
                cur = np.where((cur != 0) & (u < leave), 0, np.where((cur == 0) & (u < enter), sign, cur))
            c[t] = cur
        vals.append(0.3 + rng.normal(0, offset, N) + noise * x - effect * c)
        cls.append(c)
        grp.append(np.full(F, r))
    return np.concatenate(vals), np.concatenate(cls), np.concatenate(grp)


def test_ks_permutation_null_rejects_at_its_nominal_rate_where_the_iid_test_does_not():
    """χ independent of the defect class, but with static per-cell offsets and long-lived defects: a
    KS test that takes every (cell, frame) as independent (scipy's ks_2samp) rejects at p < 0.05 in
    well over half the trials; permuting defect labels among the cells of each frame does no better (a
    persistent defect's samples get spread over many cells).  Permuting whole class tracks among the
    cells of a replica (the default) rejects at the nominal 5 %: 200 trials give 10 ± 3 rejections,
    so 2–20 is the binomial 99.9 % range."""
    from warp_pf.analysis.stats import class_ks
    from warp_pf.analysis.structure import KS_PAIRS

    rng = np.random.default_rng(2020)
    trials, pair = 200, "six_vs_negative"
    one = [q for q in KS_PAIRS if q[0] == pair]  # the other comparisons behave alike (measured)
    p = {"tracks": [], "frames": [], "iid": []}
    for k in range(trials):
        v, c, g = overlap_tracks(rng)
        r = class_ks(v, c, one, g, permutations=99, boot=0, seed=k)
        p["tracks"].append(r[pair].pvalue)
        p["iid"].append(r[pair].pvalue_iid)
        if k < 40:  # a few suffice to show the per-frame permutation fails
            p["frames"].append(class_ks(v, c, one, g, permutations=99, boot=0, seed=k, block=1)[pair].pvalue)
    rate = {k: float(np.mean(np.array(x) < 0.05)) for k, x in p.items()}
    print(f"\nrejection rate at p < 0.05: {rate}; iid p < 1e-4: {np.mean(np.array(p['iid']) < 1e-4):.2f}")
    assert 2 / trials <= rate["tracks"] <= 20 / trials
    assert rate["iid"] > 0.4 and rate["frames"] > 0.4
    assert np.mean(np.array(p["iid"]) < 1e-4) > 0.1  # "p < 1e-4" from noise alone


def test_ks_finds_a_planted_effect_and_its_interval_holds_the_true_distance():
    """Negative defects overlap more and positive ones less by 0.04 (0.6 of χ's spread): the true D,
    measured on 100 times as many cell tracks, is ≈ 0.22 for a defect class against all or the six-fold
    cells.  At the size of the N = 100 runs' KS table (100 cells, 2 replicas; here 50 snapshots each)
    every trial finds it (no permutation of 19 comes near: p = 0.05, the floor), and the bootstrap
    interval over cell tracks holds its own D always and the true D in most trials (measured: 93 % of
    150 intervals for a nominal 95 %; 75–80 % with a quarter of the cells, docs/model.md §5)."""
    from warp_pf.analysis.stats import class_ks
    from warp_pf.analysis.structure import KS_PAIRS

    rng = np.random.default_rng(7)
    v, c, g = overlap_tracks(rng, effect=0.04, F=100, N=5000, R=1)
    truth = {k: r.statistic for k, r in class_ks(v, c, KS_PAIRS, g, permutations=0, boot=0).items()}
    assert 0.18 < truth["six_vs_negative"] < 0.27 and truth["positive_vs_negative"] > 0.35
    covered = []
    for k in range(8):
        v, c, g = overlap_tracks(rng, effect=0.04, F=50, N=100)
        res = class_ks(v, c, KS_PAIRS, g, permutations=19, boot=200, seed=k)
        for name, r in res.items():
            assert r.pvalue == pytest.approx(1 / 20), name
            assert r.ci[0] <= r.statistic <= r.ci[1] and r.null_median < r.ci[0]
            covered.append(r.ci[0] <= truth[name] <= r.ci[1])
    print(f"\ntrue D {truth}; intervals holding it: {np.mean(covered):.2f}")
    assert np.mean(covered) >= 0.8
