"""Finite-size scaling on synthetic data laid on the FSS ensemble's own Pe grid.

Data that obey the ansatz: |Ψ6| = N^ζ f(p N^ν) with a solid plateau, a drop near
x = p N^ν ≈ 7 (where the paper's intermittent points sit, see ensembles/fss_d0.1.toml) and a
liquid plateau; three replicas per (N, Pe) with Gaussian scatter of the replica means
σ = 0.02 away from the transition, rising to 0.05 at it (what a short run gives).  The fit
must find the (Pe*, ν, ζ) the data were made with, within twice its bootstrap errors, and
must not be consistent with a ν the data were not made with.

Data that do not (:func:`realistic`): the same solid side and drop, but a liquid whose |Ψ6|
falls like N^−1/2 (a sum of N bond-order phases that have lost their correlation), as a
real liquid's does; there no (Pe*, ν, ζ) collapses the sets, and the tests measure how far
each residual is pulled from the solid side's truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from warp_pf.analysis.fss import (
    RESIDUALS,
    fit_fss,
    fit_fss_replicas,
    liquid_level,
    pilot_drop,
    pilot_grids,
    residual,
    toy_psi6,
)
from warp_pf.config import expand_axis, load_toml, resolve

ENSEMBLE = Path(__file__).resolve().parents[1] / "ensembles" / "fss_d0.1.toml"
PILOT = ENSEMBLE.with_name("fss_d0.1_pilot.toml")
PAPER = (1.967, 0.75, -0.044)


def ensemble_pe_grid(path: Path) -> dict[int, np.ndarray]:
    """{n: Pe values} of an ensemble's grid (N = n²), as the sweep expands it."""
    sweep = resolve(load_toml(path))
    return {n: np.asarray(sweep.pe_axis(n)) for n in sweep.sizes}


def expand_range(g: dict) -> np.ndarray:
    """A {start, stop, step} table of Pe values as the sweep expands it."""
    return np.asarray(expand_axis("grid.Pe", g, None, None))  # SM: Pe* = 1.967(7), ν = 0.75(2), ζ = −0.044(3)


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
        assert x[0] <= -1.5 and x[-1] >= 12.5  # every N spans x ∈ [−1.5, 12.5], p < 0 included …
        assert np.max(np.diff(x)) < 0.9  # … in steps fine enough for 4-point Lagrange
        assert np.all(np.diff(pe) > 0)


@pytest.mark.parametrize("kind", RESIDUALS)
def test_noiseless_data_on_the_ensemble_grid_give_the_exponents(kind):
    sizes, pes, reps = synthetic(PAPER)
    fit = fit_fss(sizes, pes, [r.mean(axis=1) for r in reps], residual=kind)
    assert fit.kind == kind and not fit.at_bound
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
    # a ν the data were not made with is rejected: 0.1 away is ≈ 5 bootstrap errors, so this
    # fails only for a fit more than ≈ 3 errors off (0.05 away would fail for one fit in four)
    assert not consistent(fit, (PAPER[0], 0.65, PAPER[2]))[1]
    assert not consistent(fit, (PAPER[0], 0.85, PAPER[2]))[1]


@pytest.mark.slow
def test_data_made_with_another_nu_give_that_nu_not_the_papers():
    truth = (1.967, 0.70, -0.044)
    rng = np.random.default_rng(7)
    sizes, pes, reps = synthetic(truth, rng)
    fit = fit_fss_replicas(sizes, pes, reps, n_boot=80, seed=2)
    assert np.all(consistent(fit, truth)), (fit.params, fit.errors_bootstrap)
    assert not consistent(fit, PAPER)[1]


# ------------------------------------------------------------ a liquid side that breaks the ansatz
LIQUID = 1.5  # liquid |Ψ6| = 1.5/√N: 0.25 at N = 36, 0.15 at 100, 0.05 at 900


def realistic(params, grid=None, liquid=LIQUID):
    """(sizes, Pe sets, |Ψ6| sets): N^ζ · 0.9 on the solid side, liquid/√N on the liquid side.

    The two are mixed by the drop s(x) = 1/(1 + exp((x − 7)/1.5)) of the other tests
    (:func:`warp_pf.analysis.fss.toy_psi6`): |Ψ6| = s · 0.9 N^ζ + (1 − s) · liquid N^−1/2.  Only the
    solid side and the position of the drop scale with (Pe*, ν, ζ); the liquid level does not, as in a
    real finite liquid.
    """
    return toy_psi6(params, ensemble_pe_grid(ENSEMBLE) if grid is None else grid, liquid)


def test_normalised_residual_ignores_a_common_scale_and_the_linear_one_is_bounded_in_zeta():
    sizes, pes, psi = realistic(PAPER)
    scaled = [0.5 * p for p in psi]
    # a common factor of all |Ψ6| is what ζ → +∞ produces; only the normalised residual is blind to it
    for p in [PAPER, (2.0, 0.9, 0.1)]:
        assert residual(p, sizes, pes, scaled) == pytest.approx(residual(p, sizes, pes, psi), rel=1e-12)
        assert residual(p, sizes, pes, scaled, kind="linear") == pytest.approx(
            0.5 * residual(p, sizes, pes, psi, kind="linear"), rel=1e-12
        )
    # … so, past ζ ≈ 0.1, the SM's linear residual only falls as ζ grows (every rescaled value
    # shrinks like N^−ζ), while the normalised one rises away from the collapse; hence |ζ| ≤ 0.5
    zs = (0.1, 0.2, 0.3, 0.4, 0.5)
    lin = [residual((PAPER[0], PAPER[1], z), sizes, pes, psi, kind="linear") for z in zs]
    norm = [residual((PAPER[0], PAPER[1], z), sizes, pes, psi) for z in zs]
    assert np.all(np.diff(lin) < 0) and np.all(np.diff(norm) > 0)
    assert residual((PAPER[0], PAPER[1], 0.51), sizes, pes, psi, kind="linear") == np.inf


def test_estimators_on_a_liquid_that_falls_like_inverse_sqrt_n():
    """Measured on the ensemble's grid (Pe*, ν, ζ; truth 1.967, 0.75, −0.044):

        log                                   1.985  0.906  −0.047
        linear (the SM's), default starts     1.348  0.562  +0.500   on the ζ bound
        linear, started at the paper's values 1.979  0.857  −0.046
        normalised (the default)              1.979  0.857  −0.047

    The SM's linear residual is lowest on the ζ bound, at a Pe* a third below the truth (every
    rescaled value shrunk by N^−0.5); its interior minimum, which Nelder–Mead finds from a good
    start, is the normalised residual's, found from any start.  Every interior estimate is pulled
    to a larger ν by the liquid side, the log residual (which weights relative differences, i.e.
    the small liquid |Ψ6|) about 1.5 times as far as the linear ones.  The bias, ≈ 0.1 in ν, is
    five times the paper's quoted error (0.02) and fifty times this fit's own 1 %-rise error:
    the SM's error bars do not cover it.  That size holds for this liquid level only
    (test_the_bias_of_nu_grows_with_the_liquid_level).
    """
    sizes, pes, psi = realistic(PAPER)
    fits = {k: fit_fss(sizes, pes, psi, residual=k) for k in RESIDUALS}
    local = fit_fss(sizes, pes, psi, residual="linear", starts=[PAPER])
    for k, f in [*fits.items(), ("linear@paper", local)]:
        print(
            f"\n{k:>12}: {f.pe_star:.4f} {f.nu:.4f} {f.zeta:.4f} at bound {f.at_bound} (1 %: {np.round(f.errors, 4)})"
        )
    assert fits["linear"].at_bound and fits["linear"].pe_star < 0.8 * PAPER[0]
    assert not local.at_bound and not fits["normalised"].at_bound and not fits["log"].at_bound
    # the normalised residual has the linear one's interior minimum
    assert np.allclose(fits["normalised"].params, local.params, atol=2e-3)
    bias = {"log": abs(fits["log"].nu - PAPER[1]), "normalised": abs(fits["normalised"].nu - PAPER[1])}
    assert bias["log"] > 1.4 * bias["normalised"]  # the log residual is biased most
    f = fits["normalised"]
    # what it still gets right: Pe* within 1 %, ζ within 0.005; ν biased high by ≈ 0.1 (see the table)
    assert abs(f.pe_star - PAPER[0]) < 0.01 * PAPER[0] and abs(f.zeta - PAPER[2]) < 0.005
    assert 0.05 < f.nu - PAPER[1] < 0.15
    assert f.errors[1] < 0.2 * bias["normalised"]  # the 1 %-rise error does not cover the bias


@pytest.mark.parametrize("liquid,lo,hi", [(0.5, 0.01, 0.04), (2.6, 0.18, 0.27)])
def test_the_bias_of_nu_grows_with_the_liquid_level(liquid, lo, hi):
    """The normalised residual's ν on the toy, liquid |Ψ6| = liquid/√N (measured, Pe* and ζ beside):

        liquid  0.5    0.8    1.0    1.5    2.0    2.6    3.0
        ν       0.773  0.790  0.815  0.857  0.891  0.974  1.016     (truth 0.75)
        Pe*     1.970  1.971  1.975  1.979  1.982  1.990  1.992     (truth 1.967)

    From +0.02 to +0.27 in ν, Pe* at most 1.3 % high, ζ within 0.006 (the linear residual from the
    paper's values agrees; from the default starts it ends on the ζ bound from 1.5 to 2.6).  2.6 is the
    level our runs show: the liquid samples of d = 0.1 at N = 36 have ⟨|Ψ6|⟩ ≈ 0.43
    (docs/reproduction.md, python -m analysis.reproduction measures it).
    """
    f = fit_fss(*realistic(PAPER, liquid=liquid))
    assert lo < f.nu - PAPER[1] < hi
    assert 0 < f.pe_star - PAPER[0] < 0.014 * PAPER[0] and abs(f.zeta - PAPER[2]) < 0.007


def test_liquid_level_is_the_mean_order_of_the_liquid_samples():
    psi6 = [np.array([0.9, 0.8, 0.4, 0.3]), np.array([0.5, 0.95])]
    defects = [np.array([0.0, 0.05, 0.2, 0.3]), np.array([0.1, 0.0])]
    # liquid: defect fraction strictly above 0.05 (method B's binarisation), 3 samples
    assert liquid_level(psi6, defects) == (pytest.approx(0.4), 3)
    level, n = liquid_level(psi6[:1], [np.zeros(4)])
    assert np.isnan(level) and n == 0


def test_rise_errors_are_bisected_to_the_one_percent_crossing():
    """The SM's error is where the residual has risen by 1 %.  On a residual R0 (1 + Σ ((p − p0)/σ)²)
    with asymmetric σ that crossing is 0.1 σ on each side exactly: the half-widths must match it to the
    bisection's 0.1 %, not stop at the end of the geometric step that passed it (up to 30 % out; on 30
    noisy fits of the ensemble's synthetic data that made the errors 13–14 % too large on average)."""
    from warp_pf.analysis.fss import _rise_errors

    p0 = np.array([1.967, 0.75, -0.044])
    up, down = np.array([0.01, 0.03, 0.004]), np.array([0.02, 0.05, 0.002])

    def f(p):
        d = p - p0
        return 0.3 * (1.0 + np.sum((d / np.where(d > 0, up, down)) ** 2))

    errs = _rise_errors(f, p0, 0.3, 0.01)
    assert np.allclose(errs, 0.1 * 0.5 * (up + down), rtol=1.5e-3)


# ------------------------------------------------------------------------- pilot → fine grid
def _pilot_points(truth):
    """The pilot ensemble's points table for noiseless :func:`realistic` data made with ``truth``."""
    import pandas as pd

    sizes, pes, psi = realistic(truth, ensemble_pe_grid(PILOT))
    rows = [
        {"N": N, "d": 0.1, "Pe": p, "psi6_mean": v}
        for N, pe, ps in zip(sizes, pes, psi, strict=True)
        for p, v in zip(pe, ps, strict=True)
    ]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("truth", [PAPER, (2.03, 0.65, -0.044), (1.90, 0.85, 0.0)])
def test_fine_grids_from_the_pilot_overlap_in_x_whatever_pe_star_and_nu_are(truth):
    """The pilot's coarse curves of data made with ``truth`` give fine grids that cover
    x ∈ [−1.4, 12] at every N, the p < 0 side included, in steps δx < 1.1 (the paper-centred
    grid's are < 0.9) — for a Pe* 3 % above or below the paper's and ν ± 0.1, where the
    paper-centred grid leaves parts of that window empty."""
    grids = pilot_grids(_pilot_points(truth), 0.1)
    assert sorted(grids) == [6, 10, 16, 20, 30]
    for n, g in grids.items():
        pe = expand_range(g)
        assert len(pe) == 20
        x = (pe / truth[0] - 1.0) * (n * n) ** truth[1]
        assert x[0] <= -1.4 and x[-1] >= 12.0, (n, x[0], x[-1])
        assert np.max(np.diff(x)) < 1.1
    if truth != PAPER:
        x = {n: (pe / truth[0] - 1.0) * (n * n) ** truth[1] for n, pe in ensemble_pe_grid(ENSEMBLE).items()}
        assert any(v[0] > -1.4 or v[-1] < 12.0 for v in x.values())


def test_pilot_too_coarse_for_the_drop_is_flagged():
    # ν = 0.9: at N = 900 the whole drop (20–80 %) falls between two pilot points, 0.03 apart
    from warp_pf.analysis.fss import pilot_drops

    drops = pilot_drops(_pilot_points((1.87, 0.9, 0.0)), 0.1)
    assert drops[30].inside == 0 and drops[30].width == drops[30].step
    assert all(drops[n].inside >= 1 for n in (6, 10, 16, 20))


def test_pilot_that_does_not_bracket_the_drop_is_refused():
    pe = np.linspace(2.0, 2.3, 7)
    with pytest.raises(ValueError, match="does not bracket"):
        pilot_drop(pe, [0.6, 0.5, 0.4, 0.3, 0.2, 0.2, 0.2])  # starts inside the drop
    with pytest.raises(ValueError, match="does not bracket"):
        pilot_drop(pe, [0.9, 0.9, 0.9, 0.8, 0.7, 0.6, 0.5])  # ends inside it
    with pytest.raises(ValueError, match="no drop"):
        pilot_drop(pe, [0.25, 0.22, 0.27, 0.2, 0.24, 0.21, 0.23])  # liquid throughout: noise only
    d = pilot_drop(pe, [0.9, 0.9, 0.9, 0.5, 0.1, 0.1, 0.1])
    assert d.pe_half == pytest.approx(2.15) and d.step == pytest.approx(0.05) and d.inside == 1
    # 80 % level 0.74 crossed at 2.12, 20 % level 0.26 at 2.18
    assert d.width == pytest.approx(0.06)


def test_the_pilot_cli_prints_a_table_the_fine_ensemble_can_take(tmp_path, capsys):
    import tomllib

    from warp_pf.reports.fss import main

    _pilot_points(PAPER).to_csv(tmp_path / "points.csv", index=False)
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr()
    table = tomllib.loads(out.out)["grid"]["Pe_for_n"]
    assert sorted(table, key=int) == ["6", "10", "16", "20", "30"]
    assert table == {str(n): g for n, g in pilot_grids(_pilot_points(PAPER), 0.1).items()}
    assert all(len(expand_range(g)) == 20 for g in table.values())
    assert "Pe_half" in out.err and "warning" not in out.err
    assert main([str(tmp_path / "missing")]) == 2
