"""Bad input is refused before any compute; a blow-up stops only its own replica."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import Box, ConfigError, ModelParams, Numerics, Simulator, stability


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"dt": -0.1}, r"numerics\.dt = -0\.1 is out of range; allowed \(0, 100\]"),
        ({"precision": "float16"}, r"numerics\.precision = 'float16': allowed values are"),
        ({"laplacian": "13pt"}, r"numerics\.laplacian"),
        ({"L": 5}, r"numerics\.L = 5 is out of range; allowed \[9, 255\]"),
    ],
)
def test_numerics_out_of_range_names_field_and_range(kw, match):
    with pytest.raises(ConfigError, match=match):
        Numerics(**kw)


def test_model_and_point_validation():
    with pytest.raises(ConfigError, match=r"model\.gamma"):
        ModelParams(gamma=0.0)
    with pytest.raises(ConfigError, match=r"^d = -1"):
        Simulator.lattice([(-1.0, 1.0)], n=3, device="cpu")
    with pytest.raises(ConfigError, match=r"^Pe = -2"):
        Simulator.lattice([(1.0, -2.0)], n=3, device="cpu")
    with pytest.raises(ConfigError, match="smaller than the subdomain"):
        Simulator.from_centres(np.array([[10.0, 10.0]]), Box(32, 32), [(1.0, 0.0)], device="cpu")
    with pytest.raises(ConfigError, match="seeds"):
        Simulator.lattice([(1.0, 0.0), (1.0, 1.0)], seeds=[1], n=3, device="cpu")


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: ModelParams(R="12"), r"model\.R = '12': expected a number"),
        (lambda: ModelParams(lam=True), r"model\.lam = True: expected a number"),
        (lambda: Numerics(L="auto"), r"numerics\.L = 'auto': expected a number"),
        (lambda: Numerics(area_range=(0.2,)), r"numerics\.area_range = \(0\.2,\): expected \(low, high\)"),
        (lambda: ModelParams(lam=0.0), r"model\.lam = 0 removes the area constraint"),
        (lambda: ModelParams(eps=0.0), r"model\.eps = 0 makes α = ε/d zero"),
        (lambda: ModelParams(xi=0.5), r"model\.xi = 0\.5: an interface narrower than one lattice site"),
        (
            lambda: Simulator.lattice([(1.0, 1.0)], n=3, model=ModelParams(Dr=0.0), device="cpu"),
            r"model\.Dr = 0 leaves Pe = v0/\(D_r R\) undefined",
        ),
        (
            lambda: Simulator.lattice([(1.0, 1.0)], n=3, numerics=Numerics(border_tol=2.5), device="cpu"),
            r"numerics\.border_tol = 2\.5 is not below model\.phi0 = 2",
        ),
        (
            lambda: Simulator.lattice([(1.0, 1.0)], n=3, numerics=Numerics(L=31), device="cpu"),
            r"numerics\.L = 31 cannot hold a cell of radius model\.R = 12: .* use L ≥ 37",
        ),
        (
            lambda: Simulator.lattice([(1.0, 1.0)], n=3, init_radius=3.0, device="cpu"),
            r"init_radius = 3: the initial area ratio \(r/R\)² = 0\.0625 is outside numerics\.area_range",
        ),
        (
            lambda: Simulator.lattice([(1.0, 1.0)], n=3, init_radius=14.6, numerics=Numerics(L=37), device="cpu"),
            r"init_radius = 14\.6 does not fit numerics\.L = 37",
        ),
    ],
)
def test_the_models_rules_hold_for_the_api_as_for_grid_toml(make, match):
    """The same rules, bounds and messages as a sweep's config (tests/test_sweep.py), before any compute."""
    with pytest.raises(ConfigError, match=match):
        make()


def test_a_subdomain_too_small_for_a_cell_runs_only_when_forced():
    sim = Simulator.lattice([(1.0, 0.0)], n=3, numerics=Numerics(L=33), device="cpu", force=True)
    assert sim.L == 33
    # D_r = 0 freezes the angles: allowed at Pe = 0, the speeds then set directly (the accuracy chart)
    frozen = Simulator.lattice([(1.0, 0.0)], n=3, model=ModelParams(Dr=0.0), device="cpu")
    frozen.set_speeds([1e-3])


def test_stability_bound_refuses_and_force_overrides():
    m = ModelParams()
    # d = 0.031: local number 0.05·(K·16/3 + 2α + 1.6) = 2.12 > 2
    rep = stability(m, Numerics(), 0.031)
    assert rep.diffusion == pytest.approx(0.5 * m.K(0.031) / 10 * 16 / 3)
    assert rep.local == pytest.approx(0.05 * (m.K(0.031) * 16 / 3 + 2 * m.alpha(0.031) + 1.6))
    assert not rep.stable
    msg = r"numerics\.dt = 0\.5 is past the forward-Euler stability bound at d = 0\.031"
    with pytest.raises(ConfigError, match=msg):
        Simulator.lattice([(0.031, 0.0)], n=3, device="cpu")
    # area mode alone: Δt·8λ/(γπR²φ0²) = 1.33 at the paper's values, 2.65 at Δt = 1
    assert stability(m, Numerics(dt=1.0), 1.0).area == pytest.approx(8 * 6000 / (10 * m.area0))
    assert not stability(m, Numerics(dt=1.0), 1.0).stable


@pytest.mark.parametrize("d,healthy", [(0.034, True), (0.031, False)])
def test_bound_is_sharp_inside_stays_finite_outside_blows_up(device, d, healthy):
    # local number 1.94 (inside) and 2.12 (outside): forward Euler's bound is sharp here
    sim = Simulator.lattice([(d, 0.0)], n=3, device=device, force=not healthy)
    sim.relax(1000)
    assert (sim.status[0] == "ok") == healthy
    if healthy:
        assert np.all(np.isfinite(sim.fields()[0]))


def test_forced_blow_up_is_reported_for_that_replica_only(device):
    pts = [(0.5, 1.0), (0.005, 1.0), (0.5, 1.0)]
    sim = Simulator.lattice(pts, n=3, seeds=[1, 2, 3], device=device, force=True)
    sim.relax(300)
    st = sim.status
    assert st[0] == "ok" and st[2] == "ok"
    assert st[1] in ("non_finite", "left_subdomain", "area_runaway")
    assert 0 <= sim.fail_step[1] < 300
    assert sim.fail_step[0] == -1
    lines = sim.health_report()
    assert len(lines) == 1 and lines[0].startswith("replica 1 (d=0.005")
    # the healthy replicas are untouched by their neighbour's failure
    alone = Simulator.lattice([pts[2]], n=3, seeds=[3], device=device)
    alone.relax(300)
    tol = 0 if device == "cpu" else 1e-3
    np.testing.assert_allclose(alone.sample()["position"][0], sim.sample()["position"][2], atol=tol)
    # the stopped replica is frozen, not advanced further
    frozen = sim.fields()[0][1].copy()
    sim.advance(10)
    np.testing.assert_array_equal(frozen, sim.fields()[0][1])


def test_nonfinite_input_is_refused():
    sim = Simulator.lattice([(1.0, 0.0)], n=3, device="cpu")
    phi, off = sim.fields()
    phi[0, 0, 20, 20] = np.nan
    with pytest.raises(ConfigError, match="non-finite"):
        Simulator(phi, off, np.zeros((1, 9)), [1.0], [0.0], [0], sim.box, device="cpu")


def test_area_implicit_lifts_the_area_bound(device):
    m = ModelParams()
    # Δt = 1.2: the area number is 3.18 (forward Euler refused) but the local number at d = 1 is 0.34
    with pytest.raises(ConfigError, match="area number 3.18"):
        Simulator.lattice([(1.0, 1.0)], n=3, numerics=Numerics(dt=1.2), device=device)
    nm = Numerics(dt=1.2, integrator="area_implicit")
    assert stability(m, nm, 1.0).stable and not stability(m, nm, 0.05).stable  # local modes still bound it
    sim = Simulator.lattice([(1.0, 1.0), (0.2, 1.0)], n=3, numerics=nm, device=device)
    sim.relax(1500)
    assert np.all(sim.status == "ok")
    assert np.all(np.abs(sim.sample()["area"] - 0.95) < 0.06)  # confluent, areas near target
    # same relaxation with forward Euler forced at Δt = 1.2: the area mode runs away
    bad = Simulator.lattice([(1.0, 1.0)], n=3, numerics=Numerics(dt=1.2), device=device, force=True)
    bad.relax(1500)
    assert bad.status[0] == "area_runaway"
