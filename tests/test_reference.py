"""The fused Warp step against an independent NumPy reference (float64)."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import Numerics, Simulator
from warp_pf import kernels as K
from warp_pf.params import param_table

from .numpy_reference import gauss, reference_step


def _state(sim):
    s = sim.state_dict()
    return {
        "phi": s["phi"],
        "h": s["h"],
        "area": s["sums"][:, :, K.S_AREA],
        "offsets": s["offsets"].astype(np.int64),
        "shift": s["shift"].astype(np.int64),
        "theta": s["theta"],
        "step": int(s["step"]),
    }


@pytest.mark.parametrize(
    "laplacian,advection,integrator",
    [
        ("9pt", "upwind3", "euler"),
        ("5pt", "central", "euler"),
        ("9pt", "central", "euler"),
        ("9pt", "upwind3", "area_implicit"),
    ],
)
def test_kernel_step_matches_numpy_reference(device, laplacian, advection, integrator):
    nm = Numerics(precision="float64", laplacian=laplacian, advection=advection, integrator=integrator)
    # fast cells (Pe = 20 → v0 = 0.024) so advection matters; overlapping after 150 steps
    base = Simulator.lattice([(0.3, 20.0), (2.0, 15.0)], n=3, seeds=[8, 9], numerics=nm, device=device)
    base.advance(150)
    s = base.state_dict()
    # push cell 0 of replica 0 three sites off-centre so the next step must re-centre it
    phi, off = s["phi"].copy(), s["offsets"].copy()
    phi[0, 0] = np.roll(phi[0, 0], 3, axis=1)
    off[0, 0, 0] -= 3
    sim = Simulator(
        phi, off, s["theta"], base.d, base.Pe, base.seeds, base.box, numerics=nm, device=device, step=int(s["step"])
    )
    st = _state(sim)
    assert st["shift"][0, 0, 0] == 3
    table = param_table(sim.model, nm, sim.d, sim.Pe)
    seeds = sim.cell_seed.numpy()
    for _ in range(3):
        ref = reference_step(st, table, seeds, sim.box, nm)
        sim.advance(1)
        got = _state(sim)
        np.testing.assert_allclose(got["phi"], ref["phi"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["h"], ref["h"], rtol=0, atol=1e-11)
        np.testing.assert_allclose(got["area"], ref["area"], rtol=1e-12)
        np.testing.assert_array_equal(got["offsets"], ref["offsets"])
        np.testing.assert_array_equal(got["shift"], ref["shift"])
        np.testing.assert_allclose(sim.com.numpy(), ref["com"], rtol=0, atol=1e-10)
        # the noise mirror reproduces the kernel's generator (float64 log/cos on both sides)
        np.testing.assert_allclose(got["theta"], ref["theta"], rtol=0, atol=1e-12)
        st = ref
        st["phi"] = got["phi"]  # continue from the kernel's state to keep rounding aligned
        st["h"] = got["h"]
        st["area"] = got["area"]


def test_noise_is_standard_normal_and_keyed_by_seed_and_step():
    z = np.concatenate([gauss(np.arange(2000), step) for step in range(50)])
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert z.var() == pytest.approx(1.0, rel=5 * np.sqrt(2 / z.size))
    assert not np.array_equal(gauss(np.arange(10), 1), gauss(np.arange(10), 2))
