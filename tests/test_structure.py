"""structure_table on a constructed batch file: per-run frame selection, failed replicas, regimes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.structure import local_overlap, shape_index, structure_table
from warp_pf.geometry import paper_box, triangular_lattice
from warp_pf.io import write_h5md

L, RADIUS = 41, 10


def _disks(centres):
    """Fields (N, L, L) of sharp disks φ = 2 of radius 10 centred in their subdomains, and offsets."""
    yy, xx = np.mgrid[0:L, 0:L]
    c = L // 2
    disk = np.where((xx - c) ** 2 + (yy - c) ** 2 < RADIUS**2, 2.0, 0.0).astype(np.float32)
    off = np.rint(centres).astype(np.int32) - c
    return np.repeat(disk[None], len(centres), axis=0), off


def _batch(tmp_path):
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


def test_structure_table_tests_only_intermittent_or_liquid_points(tmp_path):
    _batch(tmp_path)
    pd.DataFrame([{"N": 16, "d": 0.1, "Pe": 2.4, "label_A": "solid"}]).to_csv(tmp_path / "points.csv", index=False)
    r = structure_table(tmp_path).iloc[0]
    assert r["label_A"] == "solid" and np.isnan(r["ks_chi_all_vs_negative_p"])
    assert np.isfinite(r["chi_negative"])  # the class means are still reported
    r = structure_table(tmp_path, any_regime=True).iloc[0]
    assert np.isfinite(r["ks_chi_all_vs_negative_p"])
