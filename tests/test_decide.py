"""Whether a run can decide its labels (warp_pf.analysis.decide): synthetic MSDs with known exponents and
series with known autocorrelation times."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warp_pf.analysis.decide import (
    ALPHA_DIFFUSIVE,
    MIN_CORRELATION_TIMES,
    Decision,
    close_to_threshold_reasons,
    decide_d_eff,
    decide_method_b,
    decide_psi6_sem,
    effective_samples,
    expected_effective_samples,
    foresee,
    join_reasons,
    label_or_undecided,
    msd_blocks,
    msd_exponent,
    msd_regime,
    pooled_exponent,
)

# lags in units of 1/D_r, 200 of them over a run of D_r t = T (the sweep's: one per sample)


def lags(T: float, n: int = 200) -> np.ndarray:
    return np.arange(n) * (T / n)


def window(T: float) -> tuple[float, float]:
    t = lags(T)
    return 0.25 * t[-1], 0.75 * t[-1]


def abp(t: np.ndarray) -> np.ndarray:
    """A free active Brownian particle's MSD in units of 4 D0 / D_r: D_r t − 1 + exp(−D_r t)."""
    return t - 1.0 + np.exp(-t)


def test_pure_power_laws_give_their_exponent():
    t = lags(10.0)
    w = window(10.0)
    # α from the mean MSD of the window's first and last third: exact where the MSD is linear in t (or
    # flat), off by the curvature of t^α across a third elsewhere (≈ 1 % for t²)
    assert msd_exponent(3.0 * t**2, t, w) == pytest.approx(2.0, abs=0.03)  # ballistic
    assert msd_exponent(0.4 * t, t, w) == pytest.approx(1.0, abs=1e-12)  # diffusive
    assert msd_exponent(5.0 * t**0.5, t, w) == pytest.approx(0.5, abs=0.01)
    # caged: a plateau reached long before the window
    cage = 2.0 * (1.0 - np.exp(-t / 0.05))
    assert abs(msd_exponent(cage, t, w)) < 1e-9
    # a point's α is that of its replicas' mean MSD, from their blocks alone
    curves = [0.4 * t, 3.0 * t**2, cage]
    blocks = [msd_blocks(c, t, w) for c in curves]
    pooled = pooled_exponent([b.early for b in blocks], [b.late for b in blocks], blocks[0].t_early, blocks[0].t_late)
    assert pooled == pytest.approx(msd_exponent(np.mean(curves, axis=0), t, w), rel=1e-12)
    # nothing moves: no exponent (the MSD is 0 in the window)
    assert math.isnan(msd_exponent(np.zeros_like(t), t, w))
    assert [msd_regime(a) for a in (0.0, 0.5, 0.95, 1.0, 1.1, 1.3, np.nan)] == [
        "sub-diffusive",
        "sub-diffusive",
        "diffusive",
        "diffusive",
        "diffusive",
        "super-diffusive",
        "sub-diffusive",
    ]


def test_a_free_active_particle_is_ballistic_before_1_over_dr_and_diffusive_long_after():
    for T, lo, hi in [(0.4, 1.9, 1.97), (10.0, 1.2, 1.35), (1000.0, 0.999, 1.01)]:
        t = lags(T)
        a = msd_exponent(abp(t), t, window(T))
        assert lo < a < hi, (T, a)
    # the acceptance case's window D_r t ∈ [0.1, 0.3]: super-diffusive before the persistence time, so
    # neither verdict stands; the paper's window [250, 750]: diffusive, both stand
    t = lags(0.4)
    a = msd_exponent(abp(t), t, window(0.4))
    for label in ("liquid", "solid"):
        d = decide_d_eff(label, a, window(0.4))
        assert not d.decided and "before the persistence time" in d.reason and "too short" in d.reason
    t = lags(1000.0)
    a = msd_exponent(abp(t), t, window(1000.0))
    assert decide_d_eff("liquid", a, window(1000.0)).decided and decide_d_eff("solid", a, window(1000.0)).decided


def test_past_the_persistence_time_a_super_diffusive_window_decides_a_liquid_not_a_solid():
    # D_r t = 10: the window [2.5, 7.5] starts past 1/D_r; a free particle still reads α ≈ 1.27 there, yet its
    # slope is within 2 % of the limit (the slope rises to it from below), so a liquid verdict stands
    t = lags(10.0)
    a = msd_exponent(abp(t), t, window(10.0))
    assert a > ALPHA_DIFFUSIVE[1]
    sel = (t >= window(10.0)[0]) & (t <= window(10.0)[1])
    assert 0.98 < np.polyfit(t[sel], abp(t)[sel], 1)[0] <= 1.0
    assert decide_d_eff("liquid", a, window(10.0)).decided
    d = decide_d_eff("solid", a, window(10.0))
    assert not d.decided and "super-diffusive" in d.reason and "may still rise" in d.reason


def test_a_caged_or_sub_diffusive_window_decides_a_solid_not_a_liquid():
    t = lags(10.0)
    w = window(10.0)
    cage = 2.0 * (1.0 - np.exp(-t / 0.05))
    a = msd_exponent(cage, t, w)
    assert decide_d_eff("solid", a, w).decided
    d = decide_d_eff("liquid", a, w)
    assert not d.decided and "sub-diffusive" in d.reason and "[2.5, 7.5]" in d.reason
    # a cage being left (plateau, then diffusion): α rises through the band; below it, a liquid is undecided
    esc = 2.0 * (1.0 - np.exp(-t / 0.05)) + 0.5 * np.maximum(t - 4.0, 0.0)
    a = msd_exponent(esc, t, w)
    assert a < ALPHA_DIFFUSIVE[0] and not decide_d_eff("liquid", a, w).decided
    # an MSD that falls over the window (a solid's noisy plateau): α < 0, a solid
    assert decide_d_eff("solid", msd_exponent(3.0 - 0.1 * t, t, w), w).decided
    # an MSD that does not move at all: a solid is decided, a liquid verdict (impossible) is not
    assert decide_d_eff("solid", float("nan"), w).decided
    assert "α undefined" in decide_d_eff("liquid", float("nan"), w).reason


def test_a_trapped_active_particle_before_1_over_dr_looks_diffusive_with_a_tiny_d_eff():
    # x = v0 τ n(t) with n diffusing on the circle: MSD = 2 (v0 τ)² (1 − e^{−D_r t}); over [0.1, 0.3] its
    # α is 0.90 (in the band), and D̄_eff = slope / (4 D0) ≈ (D_r τ)² e^{−D_r t}: a solid, decided
    t = lags(0.4)
    w = window(0.4)
    a = msd_exponent(1.0 - np.exp(-t), t, w)
    assert msd_regime(a) == "diffusive" and decide_d_eff("solid", a, w).decided


def test_labels_without_a_threshold_comparison_are_decided():
    for label in ("undefined", "failed", "left_subdomain"):
        assert decide_d_eff(label, 1.7, (0.1, 0.3)).decided


def ar1(rng, tau: float, shape: tuple[int, ...]) -> np.ndarray:
    """AR(1) series with integrated autocorrelation time τ_int = (1 + φ)/(1 − φ) = tau, along axis 0."""
    phi = (tau - 1.0) / (tau + 1.0)
    x = np.empty(shape)
    x[0] = rng.normal(size=shape[1:]) / math.sqrt(1 - phi**2)
    e = rng.normal(size=shape)
    for i in range(1, shape[0]):
        x[i] = phi * x[i - 1] + e[i]
    return x


@pytest.mark.parametrize("tau", [1.0, 5.0, 19.0])
def test_effective_samples_of_long_series_with_known_correlation_times(tau):
    rng = np.random.default_rng(int(tau))
    series = list(ar1(rng, tau, (int(1000 * tau), 4)).T)  # 4 replicas of 1000 τ each
    s = effective_samples(series)
    assert s.n == 4000 * tau and s.length == 1000 * tau
    # 4 × 1000 τ measured together: τ_int within 10 % (its scatter there is ≈ 3 %, and Sokal's window
    # cuts the tail of the sum, so it reads a few per cent low)
    assert s.tau == pytest.approx(tau, rel=0.1)
    assert s.effective == pytest.approx(4000.0, rel=0.1) and s.spans == pytest.approx(1000.0, rel=0.1)
    assert decide_psi6_sem(s).decided


def test_series_of_a_few_correlation_times_are_undecided_and_say_why():
    # two replicas of 2 τ each (τ = 20 samples): 4 independent samples in truth.  The estimate cannot see a
    # correlation longer than its series: it reads each series as spanning ≈ 10 correlation times, and the
    # two together as holding more than the 20 the rule asks of one series, which is why the rule is on the
    # span of each series
    rng = np.random.default_rng(7)
    series = list(ar1(rng, 20.0, (40, 2)).T)
    s = effective_samples(series)
    assert s.effective > MIN_CORRELATION_TIMES > s.spans > 2.0
    d = decide_psi6_sem(s, sample_drt=0.05)
    assert not d.decided
    assert "correlation times" in d.reason and "40 samples a series" in d.reason and "too short" in d.reason
    # a failed point (no samples): nothing is compared, nothing undecided
    assert decide_psi6_sem(effective_samples([np.array([np.nan])])).decided


@pytest.mark.parametrize(
    "k, lo, hi, passing", [(2, 10.0, 16.0, (0.0, 0.15)), (10, 17.0, 24.0, (0.4, 0.7)), (20, 25.0, 34.0, (0.85, 1.0))]
)
def test_the_span_short_series_read_and_the_rules_20(k, lo, hi, passing):
    # the bias and scatter the rule lives with: 200 points of three replicas of k τ each (τ = 20 samples,
    # the committed runs' |Ψ6| at one sample per 10³ steps), their median span read and how many pass 20.
    # Measured (docs/model.md §5): 2 τ read 13 and pass 6.5 %, 10 τ read 21 and pass 55 %, 20 τ read 29 and
    # pass 92.5 %; the bounds leave the scatter of 200 draws (a binomial σ of 3.5 % at one half)
    rng = np.random.default_rng(k + 300)
    x = ar1(rng, 20.0, (20 * k, 600))
    spans = np.array([effective_samples(list(x[:, 3 * j : 3 * j + 3].T)).spans for j in range(200)])
    assert lo < np.median(spans) < hi
    assert passing[0] <= (spans >= MIN_CORRELATION_TIMES).mean() <= passing[1]


def test_the_dry_runs_estimate_and_the_reasons_put_together():
    assert expected_effective_samples(0.4, 2) == pytest.approx(0.8)  # the acceptance run: far below 20
    assert expected_effective_samples(10.0, 3) == pytest.approx(30.0)  # the CPU short run
    a, b = Decision(False, "A"), Decision(False, "B")
    assert join_reasons([a, Decision(True), b, a]) == "A; B"
    assert join_reasons([]) == ""
    assert label_or_undecided("liquid", Decision(True), a) == "undecided"
    assert label_or_undecided("solid", Decision(True)) == "solid"
    one = close_to_threshold_reasons(True, True, 1, 2.0)
    assert [d.reason for d in one] == [
        "one healthy replica gives D̄_eff no error",
        "one healthy replica gives SE(|Ψ6|) no error",
    ]
    three = close_to_threshold_reasons(True, False, 3, 2.0)
    assert [d.reason for d in three] == ["D̄_eff lies within 2 s.e. of its threshold"]


def test_the_dry_run_foresees_the_acceptance_run_and_the_papers():
    from warp_pf.analysis.rules import hold_full_jumps, hold_max_jumps

    # N = 16, 8000 steps sampled every 100 (80 samples), 2 replicas: every part warns
    f = foresee((0.099, 0.3), 0.4, 80, 2, 201, hold_max_jumps(80, 201), hold_full_jumps(80, 201), 2, "authors")
    assert len(f.warnings) == 3
    assert "before the persistence time" in f.warnings[0] and "cannot return SL" in f.warnings[2]
    # the CPU short run under the authors' rules: SL only through an end excursion
    f = foresee((2.49, 7.46), 10.0, 200, 3, 101, hold_max_jumps(200, 101), hold_full_jumps(200, 101), 2, "authors")
    assert [w.split(":")[0] for w in f.warnings] == [
        "|Ψ6| series will span ≈ 10 correlation times (< 20)",
        "method B can return SL only through a short first or last excursion (0 jump(s) with full dwells)",
    ]
    # the paper's protocol: nothing to warn about
    f = foresee(
        (250.0, 750.0), 1000.0, 20000, 3, 101, hold_max_jumps(20000, 101), hold_full_jumps(20000, 101), 2, "authors"
    )
    assert f.warnings == () and any("1000 correlation times" in line for line in f.lines)


def test_method_b_is_undecided_where_the_run_cannot_hold_its_jumps():
    from warp_pf.analysis.rules import hold_max_jumps

    # ours at 200 samples: two 100-sample dwells, one jump; the authors' hold: two (through an end excursion)
    d = decide_method_b("liquid", 200 // 100 - 1, 2)
    assert not d.decided and "at most 1 jump(s), 2 needed" in d.reason
    assert decide_method_b("liquid", hold_max_jumps(200, 101), 2).decided
    assert decide_method_b("solid", 0, 2).decided and decide_method_b("undefined", 0, 2).decided
