"""CUDA's lanes on the CPU: the step kernels at the block sizes the CUDA path launches them with.

Every other CPU test runs the kernels with one thread per cell block (Warp's historical CPU
model), where one lane walks all of a cell's sites, so the part of the kernels that only CUDA
exercises — the split of a cell's sites over lanes, the barriers of the shared-memory staging
and of the block reductions, the lane-0 finish that overwrites the cell's state the other lanes
read — would go untested.  With ``wp.config.enable_cpu_blocks`` (Warp ≥ 1.18) a CPU launch of
``block_dim`` 2…1024 runs each block as cooperative fibers with CUDA's block semantics: the lanes
run one after another on one OS thread and switch at every barrier.  This file runs the kernel
checks there at the CUDA path's block sizes (128, the default, and 32 / 64 / 256 that
``bench --block-dim`` offers), and proves that it can fail: three planted lane bugs, each a no-op
at one lane, pass at ``block_dim = 1`` bit for bit and are caught here.

What a pass shows and what it cannot: docs/testing.md and docs/performance.md (CUDA's lanes on the CPU).

Tolerances.  Float h: a block reduces its lanes' partial sums in an order that depends on the
block size, so runs at different sizes differ by reduction rounding.  A step rounds each field
value once more or less, |δφ| ≲ ε φ0 per step (ε the precision's machine epsilon), and over the
non-chaotic horizon of these runs the differences add at most linearly, so after s steps
|Δφ| ≤ s ε φ0 (float32, 300 steps: 7e-5; measured 3e-6.  float64: 1.3e-13; measured 7e-15; the tier
runs 150).  A
wrong lane split is many orders larger (the planted bugs below: 9e-4 … 3 in φ).  Fixed-point h
(``numerics.h_sum = "fixed"``): h and every block sum are int64 counts, whose sum does not depend
on order, so the runs are equal bit for bit at every block size.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import warp as wp

from warp_pf import Numerics, Simulator
from warp_pf import kernels as K
from warp_pf import simulator as S
from warp_pf.warp_runtime import CPU_BLOCKS_ENV, init_warp, resolve_block_dim

from .lane_faults import FAULT_SUMS, LANE_FAULTS, faulty_step_kernels
from .numpy_reference import assert_steps_match_reference

#: the block sizes the CUDA path uses: the simulator's default and the others bench --block-dim offers
BLOCK_DIMS = (32, 64, 128, 256)
POINTS = [(0.3, 20.0), (2.0, 15.0)]  # fast cells: advection and re-centring act within the run
STEPS = 150  # advection and re-centring act within it; each block size a few seconds of CI


@pytest.fixture
def lanes(monkeypatch):
    """Cooperative CPU blocks for one test (Warp reads the switch at each launch)."""
    init_warp()
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)


@pytest.fixture
def fault(monkeypatch):
    """Build the simulator's kernels with one planted lane bug (tests/lane_faults.py), or none."""

    def plant(name: str | None) -> None:
        monkeypatch.setattr(K, "step_kernels", _correct_kernels if name is None else faulty_step_kernels(name))
        # the barrier fault sums through per-cell scratch columns of ``sums``, allocated from N_SUMS
        monkeypatch.setattr(K, "N_SUMS", FAULT_SUMS if name == "barrier" else 1)

    return plant


_correct_kernels = K.step_kernels


def _run(block_dim, precision="float64", integrator="euler", h_sum="float", steps=STEPS, points=POINTS, **kw):
    nm = Numerics(precision=precision, integrator=integrator, h_sum=h_sum)
    seeds = list(range(8, 8 + len(points)))
    sim = Simulator.lattice(points, n=3, seeds=seeds, numerics=nm, device="cpu", block_dim=block_dim, **kw)
    assert sim.block_dim == block_dim  # the lanes asked for are the lanes that ran
    sim.advance(steps)
    return sim


def _state(sim) -> dict:
    s = sim.state_dict()
    s["com"] = sim.com.numpy()
    s["status_code"] = sim.status_arr.numpy()
    s["fail"] = sim.fail_step_arr.numpy()
    return {k: v for k, v in s.items() if isinstance(v, np.ndarray) and v.dtype != object and k != "meta"}


def assert_lanes_agree(lanes_sim, one_lane, steps=STEPS) -> None:
    """A run with several lanes per block against the one-lane run: floats to reduction rounding
    (s ε φ0, module docstring), every integer (offsets, shifts, status) and θ exactly."""
    a, b = _state(lanes_sim), _state(one_lane)
    eps = float(np.finfo(lanes_sim.numerics.np_dtype).eps)
    tol = steps * eps * lanes_sim.model.phi0
    for k in ("offsets", "shift", "status_code", "fail"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the angle noise is keyed by (cell, step) and its update reads no block sum: the same bits
    np.testing.assert_array_equal(a["theta"], b["theta"])
    np.testing.assert_allclose(a["phi"], b["phi"], rtol=0, atol=tol, err_msg="phi")
    # h sums ≤ 3 overlapping cells' φ² ≈ φ0² at a site; the area sums ≈ 1300 of them (relative)
    np.testing.assert_allclose(a["h"], b["h"], rtol=0, atol=3 * 2 * lanes_sim.model.phi0 * tol, err_msg="h")
    np.testing.assert_allclose(a["sums"], b["sums"], rtol=4 * tol / lanes_sim.model.phi0, err_msg="area")
    np.testing.assert_allclose(a["com"], b["com"], rtol=0, atol=1e3 * tol, err_msg="com")


def test_the_switch_and_the_block_size_rules(monkeypatch):
    init_warp()
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", False)
    assert resolve_block_dim("cpu", 128) == 1 and resolve_block_dim("cpu") == 1  # CPU default: one lane
    assert resolve_block_dim("cuda:0") == 128 and resolve_block_dim("cuda:0", 64) == 64
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    assert resolve_block_dim("cpu") == 128 and resolve_block_dim("cpu", 32) == 32 and resolve_block_dim("cpu", 1) == 1
    from warp_pf import ConfigError

    with pytest.raises(ConfigError, match=r"block_dim = 2048: allowed 1 … 1024"):
        resolve_block_dim("cpu", 2048)


def test_the_environment_switch_turns_cooperative_blocks_on_before_warp_starts():
    code = (
        "from warp_pf.warp_runtime import init_warp, cpu_blocks; from warp_pf import Simulator;"
        "init_warp(); s = Simulator.lattice([(1.0, 0.0)], n=3, device='cpu'); print(cpu_blocks(), s.block_dim)"
    )

    def run(flag):
        env = {**os.environ, CPU_BLOCKS_ENV: flag}
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)

    for flag, want in (("1", "True 128"), ("0", "False 1")):
        r = run(flag)
        assert r.stdout.split()[-2:] == want.split(), r.stderr
    r = run("yes")
    assert r.returncode != 0 and "WARP_PF_CPU_BLOCKS = 'yes': allowed 0 or 1" in r.stderr


@pytest.mark.slow  # the tier at every block size: the full suite; the planted bugs stay in the fast subset
@pytest.mark.parametrize("block_dim", BLOCK_DIMS)
@pytest.mark.parametrize(
    "laplacian,advection,integrator",
    [("9pt", "upwind3", "euler"), ("5pt", "central", "euler"), ("9pt", "upwind3", "area_implicit")],
)
def test_step_matches_numpy_reference_with_lanes(lanes, block_dim, laplacian, advection, integrator):
    nm = Numerics(precision="float64", laplacian=laplacian, advection=advection, integrator=integrator)
    assert_steps_match_reference("cpu", nm, block_dim=block_dim)


@pytest.mark.slow  # the tier at every block size: the full suite; the planted bugs stay in the fast subset
@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("integrator", ["euler", "area_implicit"])
def test_lanes_agree_with_one_lane_to_reduction_rounding(lanes, precision, integrator):
    one = _run(1, precision, integrator)
    for bd in BLOCK_DIMS:
        assert_lanes_agree(_run(bd, precision, integrator), one)


@pytest.mark.slow  # the tier at every block size: the full suite; the planted bugs stay in the fast subset
@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("integrator", ["euler", "area_implicit"])
def test_fixed_h_runs_are_bitwise_equal_at_every_block_size(lanes, precision, integrator):
    one = _state(_run(1, precision, integrator, h_sum="fixed"))
    for bd in BLOCK_DIMS:
        got = _state(_run(bd, precision, integrator, h_sum="fixed"))
        for k in one:
            assert np.array_equal(got[k], one[k]), (bd, k)


@pytest.mark.slow  # the tier at every block size: the full suite; the planted bugs stay in the fast subset
def test_resume_with_lanes_is_bitwise(lanes, tmp_path):
    ref = _run(128, "float32", steps=150)
    ref.save_checkpoint(tmp_path / "c.npz")
    full = ref.run(150, sample_every=50)
    res = Simulator.from_checkpoint(tmp_path / "c.npz", device="cpu", block_dim=128)
    assert res.block_dim == 128 and res.step == 150
    part = res.run(150, sample_every=50)
    for k in ("position", "theta", "area"):
        assert np.array_equal(full[k], part[k]), k
    assert np.array_equal(ref.fields()[0], res.fields()[0])


@pytest.mark.slow  # the tier at every block size: the full suite; the planted bugs stay in the fast subset
def test_a_blow_up_is_flagged_at_the_same_step_with_lanes_and_stays_in_its_replica(lanes):
    # d = 0.005 is past forward Euler's local bound (forced): that replica fails, its neighbours not
    pts = [(0.5, 1.0), (0.005, 1.0), (0.5, 1.0)]
    one = _run(1, "float32", steps=300, points=pts, force=True)
    many = _run(128, "float32", steps=300, points=pts, force=True)
    assert list(many.status) == list(one.status) and many.status[1] != "ok" and many.status[0] == "ok"
    assert list(many.fail_step) == list(one.fail_step)
    ok = [0, 2]
    np.testing.assert_allclose(many.fields()[0][ok], one.fields()[0][ok], rtol=0, atol=300 * 1.2e-7 * 2)
    frozen = many.fields()[0][1].copy()
    many.advance(10)
    np.testing.assert_array_equal(frozen, many.fields()[0][1])  # a stopped replica stays frozen with lanes too


@pytest.mark.parametrize("name", LANE_FAULTS)
def test_a_planted_lane_bug_passes_one_lane_and_is_caught_with_lanes(lanes, fault, name, monkeypatch):
    """The tier can fail: each fault leaves a one-lane run of the CUDA kernels bit for bit as it was (so no
    test at ``block_dim = 1`` can see it) and breaks both checks of this file at CUDA's block size."""
    with monkeypatch.context() as m:
        m.setattr(S, "CPU_KERNELS", False)  # the CUDA kernels at one lane, where the faults are planted
        fault(None)
        good = _state(_run(1))
        fault(name)
        bad_one = _state(_run(1))
        bad_one["sums"] = bad_one["sums"][..., : K.S_AREA + 1]  # the barrier fault's scratch columns left out
        for k in good:
            assert np.array_equal(bad_one[k], good[k]), (name, k)
        assert_steps_match_reference("cpu", Numerics(precision="float64"), block_dim=1)  # passes at one lane
    with pytest.raises(AssertionError):
        assert_steps_match_reference("cpu", Numerics(precision="float64"), block_dim=128)
    fault(None)
    one = _run(1, steps=100)
    fault(name)
    with pytest.raises(AssertionError):
        assert_lanes_agree(_run(128, steps=100), one, steps=100)
