"""An isolated cell: equilibrium profile and area, self-propulsion, rotational noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import curve_fit

from warp_pf import Box, ModelParams, Numerics, Simulator


def _isolated(device, d=1.0, Pe=0.0, model=None, box=None, centre=(32.0, 32.0), theta=None, **kw):
    box = box or Box(64, 64)
    sim = Simulator.from_centres(
        np.array([centre]),
        box,
        [(d, Pe)],
        seeds=[3],
        model=model,
        init_radius=11.0,
        jitter=0.0,
        numerics=Numerics(precision="float64"),
        device=device,
        **kw,
    )
    if theta is not None:
        sim.theta.assign(np.full((1, 1), theta))
    return sim


@pytest.mark.parametrize("d", [0.1, 1.0])
def test_passive_cell_relaxes_to_tanh_profile_and_target_area(device, d):
    m = ModelParams()
    sim = _isolated(device, d)
    sim.advance(4000)
    s = sim.sample()
    phi, off = sim.fields()
    p = phi[0, 0]
    c = s["position"][0, 0] - off[0, 0]
    yy, xx = np.mgrid[0 : p.shape[0], 0 : p.shape[1]]
    r = np.hypot(xx - c[0], yy - c[1]).ravel()

    def tanh_profile(r, A, R, w):
        return A / 2 * (1 - np.tanh((r - R) / w))

    (A, R, w), _ = curve_fit(tanh_profile, r, p.ravel(), p0=[2, 12, 2])
    resid = p.ravel() - tanh_profile(r, A, R, w)
    # Sharp-interface theory: line tension σ = 2K/3 (tanh kink of width ξ) balances the
    # area term, δV = π σ R / (2λ); the same pressure lifts the bulk by
    # δφ = (4λ δV/A0) φ0 / f''(φ0) with f''(φ0) = 2α.  Both are measured to well under
    # their size, so these are tests of the free energy's discretisation, not loose bounds.
    K, alpha = m.K(d), m.alpha(d)
    dV = np.pi * (2 * K / 3) * m.R / (2 * m.lam)
    assert s["area"][0, 0] == pytest.approx(1 - dV, abs=2e-4)
    dphi = 4 * m.lam * dV / m.area0 * m.phi0 / (2 * alpha)
    assert A == pytest.approx(m.phi0 + dphi, abs=0.01)
    # Width: ξ = 2 within 6 % (the 2.8 % bulk lift narrows the kink, plus curvature ξ/R);
    # the profile really is a tanh: rms residual < 0.2 % of φ0.
    assert w == pytest.approx(m.xi, rel=0.06)
    assert np.sqrt(np.mean(resid**2)) < 0.002 * m.phi0
    assert R == pytest.approx(m.R, abs=1.0)
    assert sim.status[0] == "ok"


def test_motile_cell_moves_at_v0_across_the_periodic_edge(device):
    # D_r = 0: the direction stays put (frozen angles), the speed set directly (Pe = v0/(D_r R) is undefined)
    v0, th = 0.01, 0.3
    sim = _isolated(device, 1.0, model=ModelParams(Dr=0.0), box=Box(48, 48), centre=(30.0, 30.0), theta=th)
    sim.set_speeds(v0)
    sim.set_motility(True)
    sim.advance(400)  # let the interface settle into its moving profile
    tr = sim.run(4000, sample_every=200)
    x = tr["position"][:, 0, 0]
    t = tr["time"]
    vel = np.polyfit(t, x, 1)[0]
    speed = np.hypot(*vel)
    # Isolated cell: v_cm = v0 exactly in the continuum (SM, "Single cell"); third-order
    # upwind leaves a sub-per-cent error at these speeds.
    assert speed == pytest.approx(v0, rel=0.02)
    assert np.arctan2(vel[1], vel[0]) == pytest.approx(th, abs=0.02)
    # The cell crossed the box edge (x from 30 to > 48) without a jump in the unwrapped track.
    assert x[-1, 0] > 48.0
    steps = np.linalg.norm(np.diff(x, axis=0), axis=1)
    assert np.allclose(steps, v0 * 200 * 0.5, rtol=0.05)
    # ... and its field is where the wrapped position says, in the global h.
    h = sim.global_h()[0]
    wrapped = np.mod(x[-1], [48, 48])
    peak = np.unravel_index(np.argmax(h), h.shape)
    dy = (peak[0] - wrapped[1] + 24) % 48 - 24
    dx = (peak[1] - wrapped[0] + 24) % 48 - 24
    assert abs(dx) < 12 and abs(dy) < 12


def test_rotational_noise_is_gaussian_with_variance_2_Dr_dt(device):
    m = ModelParams(Dr=1e-3)
    centres = np.array([[24.0, 24.0], [72.0, 24.0], [24.0, 72.0], [72.0, 72.0]])
    B = 8
    sim = Simulator.from_centres(
        centres,
        Box(96, 96),
        [(1.0, 0.0)] * B,
        seeds=np.arange(B) + 11,
        model=m,
        init_radius=10.0,
        jitter=0.0,
        device=device,
    )
    tr = sim.run(3000, sample_every=10)
    th = tr["theta"].reshape(len(tr["step"]), -1)  # (S, 32 cells)
    inc = np.diff(th, axis=0).ravel()
    n = inc.size
    var_expected = 2 * m.Dr * 0.5 * 10
    # variance of a Gaussian sample: relative standard error sqrt(2/n) ≈ 1.5 %; allow 5σ
    assert inc.var() == pytest.approx(var_expected, rel=5 * np.sqrt(2 / n))
    assert abs(inc.mean()) < 5 * np.sqrt(var_expected / n)
    # Independent increments: lag-1 correlation within 5/√n of 0.
    a = np.diff(th, axis=0)
    rho = np.corrcoef(a[:-1].ravel(), a[1:].ravel())[0, 1]
    assert abs(rho) < 5 / np.sqrt(n)
    # <cos Δθ(τ)> = exp(-D_r τ), averaged over time origins, at D_r τ = 0.5
    lag = 100
    c = np.cos(th[lag:] - th[:-lag]).mean()
    # std of cos Δθ ≈ 0.45; about 32 cells × 3 independent windows → σ ≈ 0.045
    assert c == pytest.approx(np.exp(-m.Dr * lag * 10 * 0.5), abs=0.15)
