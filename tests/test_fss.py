"""Finite-size scaling on synthetic data laid on the FSS ensemble's own Pe grid.

Data: |Ψ6| = N^ζ f(p N^ν) with a solid plateau, a drop near x = p N^ν ≈ 7 (where the
paper's intermittent points sit, see ensembles/fss_d0.1.toml) and a liquid plateau;
three replicas per (N, Pe) with Gaussian scatter of the replica means σ = 0.02 away from
the transition, rising to 0.05 at it (what a short run gives).  The fit must find the
(Pe*, ν, ζ) the data were made with, within twice its bootstrap errors, and must not be
consistent with a ν the data were not made with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.fss import ensemble_pe_grid, fit_fss, fit_fss_replicas

ENSEMBLE = Path(__file__).resolve().parents[1] / "ensembles" / "fss_d0.1.toml"
PAPER = (1.967, 0.75, -0.044)  # SM: Pe* = 1.967(7), ν = 0.75(2), ζ = −0.044(3)


def master(x):
    """Scaling function f(x): 0.9 in the solid, 0.25 in the liquid, drop of width ~3 at x = 7."""
    return 0.25 + 0.65 / (1.0 + np.exp((x - 7.0) / 1.5))


def sigma(x):
    """Scatter of a replica's time-averaged |Ψ6|: 0.02, up to 0.05 across the transition."""
    return 0.02 + 0.03 * np.exp(-(((x - 7.0) / 2.0) ** 2))


def synthetic(params, rng=None, replicas=3):
    """(sizes, Pe sets, replica sets (P, R)) on the ensemble's grid; noiseless if ``rng`` is None."""
    pe_star, nu, zeta = params
    grid = ensemble_pe_grid(ENSEMBLE)
    sizes, pes, reps = [], [], []
    for n, pe in sorted(grid.items()):
        N = n * n
        x = (pe / pe_star - 1.0) * N**nu
        mean = N**zeta * master(x)
        if rng is None:
            r = np.repeat(mean[:, None], replicas, axis=1)
        else:
            r = mean[:, None] + sigma(x)[:, None] * rng.normal(size=(len(pe), replicas))
        sizes.append(N)
        pes.append(pe)
        reps.append(np.clip(r, 1e-3, None))
    return sizes, pes, reps


def consistent(fit, truth, k=2.0):
    """Each of (Pe*, ν, ζ) within k bootstrap standard errors of ``truth``."""
    err = np.asarray(fit.errors_bootstrap)
    return np.abs(fit.params - np.asarray(truth)) <= k * err


def test_ensemble_grid_covers_a_common_window_of_the_scaling_variable():
    grid = ensemble_pe_grid(ENSEMBLE)
    assert sorted(grid) == [6, 10, 16, 20, 30]
    pe_star, nu, _ = PAPER
    for n, pe in grid.items():
        x = (pe / pe_star - 1.0) * (n * n) ** nu
        assert x[0] <= 1.5 and x[-1] >= 12.5  # every N spans x ∈ [1.5, 12.5] …
        assert np.max(np.diff(x)) < 0.9  # … in steps fine enough for 4-point Lagrange
        assert np.all(np.diff(pe) > 0)


def test_noiseless_data_on_the_ensemble_grid_give_the_exponents():
    sizes, pes, reps = synthetic(PAPER)
    fit = fit_fss(sizes, pes, [r.mean(axis=1) for r in reps])
    assert fit.pe_star == pytest.approx(PAPER[0], abs=1e-3)
    assert fit.nu == pytest.approx(PAPER[1], abs=2e-3)
    assert fit.zeta == pytest.approx(PAPER[2], abs=1e-3)


@pytest.mark.slow
def test_noisy_replicas_recover_the_parameters_within_bootstrap_errors():
    rng = np.random.default_rng(2020)
    sizes, pes, reps = synthetic(PAPER, rng)
    fit = fit_fss_replicas(sizes, pes, reps, n_boot=80, seed=1)
    eb = fit.errors_bootstrap
    print(
        f"\nPe* = {fit.pe_star:.4f} ± {eb[0]:.4f}, ν = {fit.nu:.3f} ± {eb[1]:.3f}, ζ = {fit.zeta:.4f} ± {eb[2]:.4f}"
        f"  (1 % rise: {fit.errors[0]:.4f}, {fit.errors[1]:.3f}, {fit.errors[2]:.4f})"
    )
    assert np.all(consistent(fit, PAPER)), (fit.params, eb)
    # errors of the size the paper quotes for its data: informative, not inflated
    assert eb[0] < 0.015 and eb[1] < 0.04 and eb[2] < 0.008
    # a ν the data were not made with is rejected
    assert not consistent(fit, (PAPER[0], 0.70, PAPER[2]))[1]
    assert not consistent(fit, (PAPER[0], 0.80, PAPER[2]))[1]


@pytest.mark.slow
def test_data_made_with_another_nu_give_that_nu_not_the_papers():
    truth = (1.967, 0.70, -0.044)
    rng = np.random.default_rng(7)
    sizes, pes, reps = synthetic(truth, rng)
    fit = fit_fss_replicas(sizes, pes, reps, n_boot=80, seed=2)
    assert np.all(consistent(fit, truth)), (fit.params, fit.errors_bootstrap)
    assert not consistent(fit, PAPER)[1]
