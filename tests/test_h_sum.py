"""numerics.h_sum = "fixed": h = Σφ² in 64-bit fixed point, independent of the order cells add.

The tolerances come from the fixed-point grid: each cell's φ² at a site is rounded to a
multiple of H_QUANTUM = 2⁻⁴⁰ (error ≤ 2⁻⁴¹), and a site sums at most N cells.
"""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import ConfigError, Numerics, Simulator
from warp_pf import kernels as K
from warp_pf.params import ModelParams

# fast cells (v0 = 0.024, 0.012) so advection and re-centring act; the d = 2 replica overlaps more
POINTS = [(0.1, 20.0), (2.0, 10.0)]


def _sim(device, precision="float64", h_sum="fixed", **kw):
    nm = Numerics(precision=precision, h_sum=h_sum)
    return Simulator.lattice(POINTS, n=3, seeds=[3, 4], numerics=nm, device=device, **kw)


def _exact_h(sim) -> np.ndarray:
    """Σφ² of the current fields: squares in the working precision (as the kernels form them), summed in float64."""
    phi, off = sim.fields()
    sq = phi * phi
    h = np.zeros((sim.B, sim.box.Ly, sim.box.Lx))
    ar = np.arange(sim.L)
    for b in range(sim.B):
        for n in range(sim.N):
            ys = (off[b, n, 1] + ar) % sim.box.Ly
            xs = (off[b, n, 0] + ar) % sim.box.Lx
            np.add.at(h[b], (ys[:, None], xs[None, :]), sq[b, n].astype(np.float64))
    return h


def test_h_sum_is_validated_and_travels_with_the_numerics():
    with pytest.raises(ConfigError, match=r"numerics\.h_sum = 'int64'.*\['fixed', 'float'\]"):
        Numerics(h_sum="int64")
    nm = Numerics(h_sum="fixed")
    assert Numerics.from_dict(nm.to_dict()) == nm
    assert Numerics().h_sum == "float"


def test_fixed_h_refuses_what_its_range_does_not_cover(monkeypatch):
    nm = Numerics(h_sum="fixed")
    with pytest.raises(ConfigError, match=r"numerics\.h_sum = 'fixed'.*phi0"):
        Simulator.lattice([(0.1, 1.0)], n=3, model=ModelParams(phi0=5.0), numerics=nm, device="cpu")
    monkeypatch.setattr(K, "H_MAX_CELLS", 8)
    with pytest.raises(ConfigError, match=r"at most 8 cells.*N = 9"):
        Simulator.lattice([(0.1, 1.0)], n=3, numerics=nm, device="cpu")


def test_fixed_h_is_the_exact_sum_to_its_quantum_and_tracks_the_float_path(device):
    steps = 300
    fixed, flt = _sim(device), _sim(device, h_sum="float")
    fixed.advance(steps)
    flt.advance(steps)
    assert np.all(fixed.status == "ok") and np.all(flt.status == "ok")
    assert fixed.state_dict()["h"].dtype == np.int64
    # h is the sum of the stored fields' squares, each rounded to the quantum
    N = fixed.N
    assert np.abs(fixed.global_h() - _exact_h(fixed)).max() <= N * K.H_QUANTUM / 2
    # the trajectories differ only through that rounding: each step perturbs φ by at most
    # Δt/γ · 2ε · |φ| · N · 2⁻⁴¹ (|φ| ≤ 3.6, the largest transient), summed over the steps
    nm, m = fixed.numerics, fixed.model
    bound = steps * nm.dt / m.gamma * 2 * m.eps * 3.6 * N * K.H_QUANTUM / 2
    dphi = np.abs(fixed.fields()[0] - flt.fields()[0]).max()
    assert 0 < dphi < bound
    dpos = np.abs(fixed.sample()["position"] - flt.sample()["position"]).max()
    assert dpos < 1e3 * bound


def test_float32_fixed_h_is_rounded_once(device):
    # float32 squares ≥ 2⁻¹⁷ are multiples of 2⁻⁴⁰: the integer sum is exact and h is read with one
    # rounding to float32, so it is within half an ulp (plus the quantum of the tails) of the true sum
    sim = _sim(device, precision="float32")
    sim.advance(100)
    h = sim.global_h()
    err = np.abs(h.astype(np.float64) - _exact_h(sim))
    assert np.all(err <= np.spacing(h) / 2 + sim.N * K.H_QUANTUM / 2)


def test_fixed_h_does_not_depend_on_the_order_cells_add():
    """The same replica with its cells stored in another order: the fixed path gives the same bits.

    On the CPU blocks add in cell order, so permuting the cells permutes the order of every
    site's sum — what the GPU's scheduler does at random.  Pe = 0: the permuted angles and
    noise keys do not act.
    """
    perm = np.array([4, 7, 0, 8, 2, 5, 1, 3, 6])
    inv = np.argsort(perm)
    same = {}
    for h_sum in ("float", "fixed"):
        nm = Numerics(precision="float32", h_sum=h_sum)
        a = Simulator.lattice([(0.5, 0.0)], n=3, seeds=[5], numerics=nm, device="cpu")
        s = a.state_dict()
        b = Simulator(
            s["phi"][:, perm], s["offsets"][:, perm], s["theta"][:, perm], a.d, a.Pe, a.seeds, a.box,
            numerics=nm, device="cpu",
        )  # fmt: skip
        a.advance(200)
        b.advance(200)
        sa, sb = a.state_dict(), b.state_dict()
        same[h_sum] = np.array_equal(sa["phi"], sb["phi"][:, inv]) and np.array_equal(sa["h"], sb["h"])
        if h_sum == "fixed":
            assert np.array_equal(sa["sums"], sb["sums"][:, inv])
    # float atomics see the order (so this test can), integer ones do not
    assert same == {"float": False, "fixed": True}


def test_fixed_runs_repeat_and_resume_bit_for_bit(device, tmp_path):
    ref = _sim(device, precision="float32")
    ref.advance(150)
    ref.save_checkpoint(tmp_path / "ck.npz")
    ref.advance(150)
    again = _sim(device, precision="float32")
    again.advance(300)
    resumed = Simulator.from_checkpoint(tmp_path / "ck.npz", device=device)
    assert resumed.numerics.h_sum == "fixed"
    resumed.advance(150)
    want = ref.state_dict()
    assert want["h"].dtype == np.int64
    for other in (again, resumed):
        got = other.state_dict()
        for k in want:
            assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k


def test_a_float_h_is_converted_for_the_fixed_path(device):
    flt = _sim(device, h_sum="float")
    flt.advance(20)
    s = flt.state_dict()
    nm = Numerics(precision="float64", h_sum="fixed")
    kw = {k: s[k] for k in ("shift", "h", "sums", "com")}
    sim = Simulator.from_state(s["phi"], s["offsets"], s["theta"], flt.d, flt.Pe, flt.seeds, flt.box, numerics=nm,
                               device=device, step=int(s["step"]), **kw)  # fmt: skip
    assert np.abs(sim.global_h() - s["h"]).max() <= K.H_QUANTUM / 2


def test_cuda_fixed_runs_are_bitwise_equal(cuda_device):
    """Two CUDA runs of a confluent batch with h_sum = "fixed": every array the same, bit for bit.

    GPU only: what it tests is the order in which CUDA's float atomics from different blocks land,
    which varies from run to run there and never on the CPU (blocks run in order there, even as
    cooperative fibers).  Independence from the block size is tested on the CPU (test_lanes)."""
    states = []
    for _ in range(2):
        nm = Numerics(h_sum="fixed")
        pts = [(0.1, 2.0), (0.5, 3.0), (2.0, 1.0), (4.0, 3.0)]
        sim = Simulator.lattice(pts, n=6, seeds=[1, 2, 3, 4], numerics=nm, device=cuda_device)
        sim.relax(500)
        sim.advance(1000)
        states.append(sim.state_dict())
    a, b = states
    assert np.all(a["status"] == 0)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
