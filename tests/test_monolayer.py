"""Interacting cells: energy decrease, repulsion, batch independence, precision, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import Box, Numerics, Simulator
from warp_pf.energy import free_energy


def _lattice(device, points, precision="float32", n=3, seeds=None, **kw):
    return Simulator.lattice(points, n=n, seeds=seeds, numerics=Numerics(precision=precision), device=device, **kw)


def test_passive_relaxation_lowers_free_energy_monotonically(device):
    sim = _lattice(device, [(0.1, 0.0), (2.0, 0.0)], precision="float64")
    F = []
    for _ in range(30):
        phi, off = sim.fields()
        F.append(free_energy(phi, off, sim.box, sim.d))
        sim.advance(40)
    F = np.array(F)
    dF = np.diff(F, axis=0)
    # forward Euler on a gradient flow inside its stability bound: F must fall at every sample
    assert np.all(dF < 0), dF.max()
    assert np.all(F[-1] < F[0])


def test_two_overlapping_cells_repel(device):
    box = Box(96, 64)
    sim = Simulator.from_centres(
        np.array([[40.0, 32.0], [56.0, 32.0]]),
        box,
        [(0.5, 0.0)],
        init_radius=11.0,
        jitter=0.0,
        numerics=Numerics(precision="float64"),
        device=device,
    )
    x0 = sim.sample()["position"][0]
    tr = sim.run(3000, sample_every=300)
    sep = np.linalg.norm(tr["position"][:, 0, 1] - tr["position"][:, 0, 0], axis=1)
    assert np.linalg.norm(x0[1] - x0[0]) == pytest.approx(16.0, abs=1e-6)
    # overlap costs ε∫φ1²φ2²: the pair separates steadily, symmetrically, along x
    assert np.all(np.diff(sep) > 0)
    assert sep[-1] > 18.0
    mid = tr["position"][:, 0].mean(axis=1)
    assert np.allclose(mid, [48.0, 32.0], atol=1e-6)


def test_replica_alone_equals_replica_in_batch(device):
    pts = [(0.1, 2.0), (1.0, 1.0), (2.0, 3.0)]
    seeds = [5, 6, 7]
    big = _lattice(device, pts, seeds=seeds)
    big.relax(100)
    a = big.run(200, sample_every=100)
    alone = _lattice(device, [pts[1]], seeds=[seeds[1]])
    alone.relax(100)
    b = alone.run(200, sample_every=100)
    if device == "cpu":
        # CPU atomics run in a fixed order: bitwise identical
        assert np.array_equal(a["position"][:, 1], b["position"][:, 0])
        assert np.array_equal(a["theta"][:, 1], b["theta"][:, 0])
        assert np.array_equal(big.fields()[0][1], alone.fields()[0][0])
    else:
        # CUDA float atomics (h) sum in varying order: equal to float32 round-off growth
        assert np.allclose(a["position"][:, 1], b["position"][:, 0], atol=1e-3)
        assert np.allclose(a["theta"][:, 1], b["theta"][:, 0], atol=1e-6)


def test_float32_agrees_with_float64_over_a_short_run(device):
    pts = [(0.1, 2.0), (2.0, 2.0)]
    r = {}
    for prec in ("float32", "float64"):
        sim = _lattice(device, pts, precision=prec, seeds=[1, 2])
        sim.relax(200)
        r[prec] = sim.run(400, sample_every=100)
    dx = np.abs(r["float32"]["position"] - r["float64"]["position"]).max()
    da = np.abs(r["float32"]["area"] - r["float64"]["area"]).max()
    # float32 (ε ≈ 6e-8) over 600 steps of a non-chaotic horizon: centres within 1e-3 δx,
    # areas within 1e-4; measured ≈ 1e-5 and ≈ 1e-6 on CPU.
    assert dx < 1e-3
    assert da < 1e-4
    assert np.abs(r["float32"]["theta"] - r["float64"]["theta"]).max() < 1e-5


def test_checkpoint_resume_is_exact(device, tmp_path):
    pts = [(0.1, 2.5), (2.0, 1.0)]
    ref = _lattice(device, pts, seeds=[3, 4])
    ref.relax(50)
    ref.advance(150)
    ref.save_checkpoint(tmp_path / "c.npz")
    full = ref.run(300, sample_every=50)
    res = Simulator.from_checkpoint(tmp_path / "c.npz", device=device)
    assert res.step == 200
    part = res.run(300, sample_every=50)
    if device == "cpu":
        assert np.array_equal(full["position"], part["position"])
        assert np.array_equal(full["theta"], part["theta"])
        assert np.array_equal(ref.fields()[0], res.fields()[0])
    else:
        assert np.allclose(full["position"], part["position"], atol=1e-3)


def test_uncaptured_steps_equal_graph_replays(device):
    # the profiling path issues the launches a graph replays; an odd count checks the buffer parity
    pts = [(0.1, 2.5), (2.0, 1.0)]
    graph, plain = (_lattice(device, pts, seeds=[5, 6]) for _ in range(2))
    for sim in (graph, plain):
        sim.relax(20)
    graph.advance(37, chunk=10)
    plain.advance(37, capture=False)
    assert graph.step == plain.step == 57
    if device == "cpu":
        assert np.array_equal(graph.fields()[0], plain.fields()[0])
        assert np.array_equal(graph.sample()["theta"], plain.sample()["theta"])
    else:
        assert np.allclose(graph.fields()[0], plain.fields()[0], atol=1e-5)


def test_relaxation_reaches_confluence(device):
    # docs/model.md §3: target area πR² ≈ 452 is twice the area per cell, so after relaxation the
    # cells cover the box with overlap; areas near target, h > 0 almost everywhere.
    sim = _lattice(device, [(1.0, 0.0)], n=4)
    sim.relax(3000)
    s = sim.sample()
    assert np.all(s["area"] > 0.9) and np.all(s["area"] < 1.01)
    h = sim.global_h()[0]
    assert np.mean(h > 0.5) > 0.97
    assert sim.status[0] == "ok"


@pytest.mark.parametrize("precision,tol", [("float64", 1e-8), ("float32", 1e-3)])
def test_cpu_and_cuda_agree(cuda_device, precision, tol):
    """GPU only: CUDA's own compiler, FMA contraction, transcendentals and unordered atomics against
    the CPU's; the CUDA lane split itself is checked on the CPU (tests/test_lanes.py)."""
    # CUDA fuses multiply-adds and sums h with unordered atomics: agreement to round-off
    # growth over a short, non-chaotic horizon (d = 0.1 and 0.5, 600 steps)
    runs = {}
    for dev in ("cpu", cuda_device):
        sim = _lattice(dev, [(0.1, 2.0), (0.5, 1.0)], precision=precision, seeds=[21, 22])
        sim.relax(200)
        runs[dev] = sim.run(400, sample_every=100)
    a, b = runs["cpu"], runs[cuda_device]
    assert np.abs(a["position"] - b["position"]).max() < tol
    assert np.abs(a["area"] - b["area"]).max() < tol
    assert np.abs(a["theta"] - b["theta"]).max() < 1e-5
