"""The accuracy chart's refined-grid reference describes the same physical scene."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from analysis.accuracy_speed import refine
from warp_pf import Box, ModelParams, Numerics, Simulator


def _relaxed_cell():
    nm = Numerics(precision="float64")
    box = Box(64, 64)
    sim = Simulator.from_centres(
        np.array([[32.0, 32.0]]), box, [(1.0, 0.0)], seeds=[3], numerics=nm, device="cpu", jitter=0.0
    )
    sim.relax(3000)
    s = sim.state_dict()
    return sim, (s["phi"], s["offsets"] - s["shift"], np.zeros((1, 1)), box, ModelParams(), 1)


def test_refined_grid_holds_the_same_cell_and_moves_it_at_the_same_physical_speed():
    coarse, init = _relaxed_cell()
    phi, off, theta, box, model, scale = refine(init)
    assert scale == 2 and phi.shape[-1] == 81 and (box.Lx, box.Ly) == (128, 128)
    assert (model.R, model.xi, model.lam) == (24.0, 4.0, 24000.0)
    # the spline interpolates: coarse sites keep their values (to round-off)
    np.testing.assert_allclose(phi[..., ::2, ::2], init[0], rtol=0, atol=1e-12)
    frozen = replace(model, Dr=0.0)
    fine = Simulator(
        phi,
        off,
        theta,
        [1.0],
        [0.0],
        [3],
        box,
        model=frozen,
        numerics=Numerics(precision="float64", L=81, dt=0.125),
        device="cpu",
    )
    a, b = coarse.sample(), fine.sample()
    # same centre (in coarse units) and the same area ratio ∫φ²/(πR²φ0²): the interpolation
    # only smooths the discrete tanh profile (relative area change O(δx²/ξ²) ≈ 1e-3)
    np.testing.assert_allclose(b["position"] / 2, a["position"], atol=1e-6)
    np.testing.assert_allclose(b["area"], a["area"], rtol=3e-3)
    # a motile cell at the same physical speed v0 = 0.0036 δx/δt (Pe = 3) for 400 δt
    coarse = Simulator(
        *init[:3],
        [1.0],
        [0.0],
        [3],
        init[3],
        model=replace(ModelParams(), Dr=0.0),
        numerics=Numerics(precision="float64"),
        device="cpu",
    )
    v0 = 3.0 * 1e-4 * 12.0
    coarse.set_speeds(v0)
    fine.set_speeds(2 * v0)  # lattice units of the fine grid
    coarse.advance(800)
    fine.advance(3200)
    dc = coarse.sample()["position"] - a["position"]
    df = (fine.sample()["position"] - b["position"]) / 2
    assert abs(dc[0, 0, 0] / (v0 * 400) - 1) < 0.03
    np.testing.assert_allclose(df[0, 0, 0], dc[0, 0, 0], rtol=0.02)
    assert np.abs(df[..., 1]).max() < 1e-6 and np.abs(dc[..., 1]).max() < 1e-6
