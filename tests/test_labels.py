"""The pooled |Ψ6| standard error and method B of the phase labels, on constructed data with exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warp_pf.analysis.phases import (
    Thresholds,
    intermittency,
    is_intermittent,
    label_method_a,
    label_method_b,
    label_point_b,
    pool_intermittency,
    pool_psi6,
    psi6_stats,
)


def test_pooled_psi6_standard_error_equals_that_of_the_concatenated_series():
    rng = np.random.default_rng(3)
    series = [rng.normal(0.7, 0.05, 400), rng.normal(0.75, 0.02, 250), rng.normal(0.6, 0.1, 1000)]
    st = pool_psi6([s.size for s in series], [s.mean() for s in series], [s.var() for s in series])
    pooled = np.concatenate(series)
    assert st.n_samples == 1650
    assert st.mean == pytest.approx(pooled.mean(), rel=1e-13)
    assert st.sem == pytest.approx(pooled.std() / math.sqrt(1650), rel=1e-12)
    means = np.array([s.mean() for s in series])
    assert st.replica_spread == pytest.approx(means.std(ddof=1) / math.sqrt(3), rel=1e-12)
    # psi6_stats is the same computation from the raw series
    assert psi6_stats(series) == st


def test_pooled_psi6_exact_small_cases():
    # two replicas [0, 1] and [1, 1]: pooled [0, 1, 1, 1], mean 3/4, variance 3/16, sem sqrt(3/16 / 4)
    st = pool_psi6([2, 2], [0.5, 1.0], [0.25, 0.0])
    assert st.mean == 0.75 and st.sem == math.sqrt(3 / 64) and st.n_samples == 4
    assert st.replica_spread == pytest.approx(np.std([0.5, 1.0], ddof=1) / math.sqrt(2))
    one = pool_psi6([4], [0.5], [0.04])  # one replica: its own sem, no spread
    assert one.sem == math.sqrt(0.04 / 4) and math.isnan(one.replica_spread)
    failed = pool_psi6([0, 4], [np.nan, 0.5], [np.nan, 0.04])  # failed replicas (no samples) are left out
    assert failed == one
    none = pool_psi6([], [], [])
    assert none.n_samples == 0 and math.isnan(none.mean) and math.isnan(none.sem)


def telegraph(dwells, low=0.01, high=0.2):
    """A clean defect signal: alternating solid (low) / liquid (high) runs of the given lengths, solid first."""
    return np.concatenate([np.full(n, high if k % 2 else low) for k, n in enumerate(dwells)])


# sample every 500 δt at D_r = 1e-4: excursions shorter than 5/D_r = 100 samples are removed
DT, DR = 500.0, 1e-4


def test_intermittency_of_constructed_telegraph_signals_is_exact():
    r = intermittency(telegraph([300, 200, 400, 100]), DT, DR)
    assert r.n_jumps == 3 and r.fraction_liquid == 300 / 1000
    # a 50-sample liquid excursion is too short to count; it is merged into the solid around it
    r = intermittency(telegraph([300, 50, 400]), DT, DR)
    assert r.n_jumps == 0 and r.fraction_liquid == 0.0


def test_point_summary_sums_jumps_without_crossing_replica_boundaries():
    a = intermittency(telegraph([500, 500]), DT, DR)  # solid → liquid: 1 jump, half liquid
    b = intermittency(telegraph([200, 200, 200, 400]), DT, DR)  # 3 jumps, 60 % liquid
    jumps, frac = pool_intermittency([a.n_jumps, b.n_jumps], [a.fraction_liquid, b.fraction_liquid], [1000, 1000])
    assert (jumps, frac) == (4, 0.55)
    # the boundary between a liquid end and a solid start is no jump: concatenating would count one more
    assert intermittency(np.concatenate([telegraph([500, 500]), telegraph([200, 200, 200, 400])]), DT, DR).n_jumps == 5
    # sample-weighted liquid fraction, failed replicas (0 samples) left out
    assert pool_intermittency([1, 2, 9], [1.0, 0.0, 0.5], [300, 100, 0]) == (3, 0.75)
    j, f = pool_intermittency([-1], [np.nan], [0])
    assert j == 0 and math.isnan(f)


@pytest.mark.parametrize(
    "d_eff,jumps,frac,label",
    [
        (1e-2, 2, 0.5, "SL"),  # liquid, two jumps (the paper: "a minimum of two jumps"), both states visited
        (1e-2, 1, 0.5, "liquid"),  # one jump (melts once, never returns) is not intermittent
        (1e-2, 8, 0.05, "liquid"),  # liquid only 5 % of the time
        (1e-2, 8, 0.95, "liquid"),  # solid only 5 % of the time
        (1e-2, 2, 0.1, "SL"),  # exactly the minimum fraction counts
        (1e-2, 2, 0.9, "SL"),
        (1e-4, 9, 0.5, "solid"),  # D_eff below threshold: never SL
        (np.nan, 9, 0.5, "undefined"),  # Pe = 0
        (1e-2, 9, np.nan, "liquid"),  # no fraction known: not SL
    ],
)
def test_method_b_labels_of_one_replica(d_eff, jumps, frac, label):
    assert label_method_b(d_eff, jumps, Thresholds(), frac) == label
    assert is_intermittent(jumps, frac) == (label == "SL" or (d_eff != 1e-2 and jumps >= 2 and 0.1 <= frac <= 0.9))


def test_min_jumps_and_state_fraction_change_the_replica_label():
    assert label_method_b(1e-2, 2, Thresholds(min_jumps=3), 0.5) == "liquid"
    assert label_method_b(1e-2, 3, Thresholds(min_jumps=3), 0.5) == "SL"
    assert label_method_b(1e-2, 3, Thresholds(min_state_fraction=0.4), 0.35) == "liquid"


def _point_b(series, d_eff=1e-2):
    """(n_intermittent, label_B) of a point from its replicas' defect signals, as the sweep computes them."""
    t = Thresholds()
    runs = [intermittency(s, DT, DR, t.defects, t.min_duration) for s in series]
    n_int = sum(is_intermittent(r.n_jumps, r.fraction_liquid, t) for r in runs)
    return n_int, label_point_b(d_eff, n_int, len(series), t)


def test_three_replicas_that_each_melt_once_are_not_intermittent():
    # each replica: solid, then liquid for good (1 jump, half the time liquid). Pooling their jumps would
    # give 3 jumps and a liquid fraction of 0.5, i.e. SL, though no replica is intermittent.
    series = [telegraph([400, 600]), telegraph([500, 500]), telegraph([600, 400])]
    runs = [intermittency(s, DT, DR) for s in series]
    jumps, frac = pool_intermittency([r.n_jumps for r in runs], [r.fraction_liquid for r in runs], [1000] * 3)
    assert (jumps, frac) == (3, 0.5)
    assert _point_b(series) == (0, "liquid")


def test_intermittent_replicas_beside_a_quiet_one_are_found():
    # two replicas melt and re-freeze (2 jumps) and spend 12 % of their time liquid; the third never leaves
    # the solid. Pooled, the liquid fraction is 0.08 < 0.1 and the point would be missed; per replica two
    # of three are intermittent, a majority: SL.
    flick = telegraph([400, 120, 480])  # a 120-sample excursion outlasts the 100-sample cleaning
    r = intermittency(flick, DT, DR)
    assert (r.n_jumps, r.fraction_liquid) == (2, 0.12)
    quiet = telegraph([1000])
    runs = [r, r, intermittency(quiet, DT, DR)]
    _, frac = pool_intermittency([x.n_jumps for x in runs], [x.fraction_liquid for x in runs], [1000] * 3)
    assert frac == pytest.approx(0.08)
    assert _point_b([flick, flick, quiet]) == (2, "SL")
    # one intermittent replica of three is counted but is not a majority
    assert _point_b([flick, quiet, quiet]) == (1, "liquid")
    # below the D_eff threshold nothing is SL, however intermittent
    assert _point_b([flick, flick, flick], d_eff=1e-4) == (3, "solid")


def _series(kind: str, T: int, rng) -> np.ndarray:
    """|Ψ6|(t) of T samples: a 'solid' (0.9 ± 0.02), a 'liquid' (0.3 ± 0.05) or an 'intermittent'
    point (telegraph between 0.85 and 0.45, dwell ≈ T/10, ± 0.03), all AR(1)-correlated over ≈ 20 samples."""
    a = 0.95
    noise = np.zeros(T)
    for t in range(1, T):
        noise[t] = a * noise[t - 1] + np.sqrt(1 - a * a) * rng.normal()
    if kind == "solid":
        return 0.9 + 0.02 * noise
    if kind == "liquid":
        return 0.3 + 0.05 * noise
    state = (np.arange(T) // max(T // 10, 1)) % 2
    return np.where(state == 0, 0.85, 0.45) + 0.03 * noise


def test_a_sweep_without_analysis_settings_labels_with_the_paper_thresholds_which_separate_its_phases():
    """The defaults a sweep uses (no [analysis] table) are the library's, under the default rule set (the
    authors' scripts: no state-fraction rule for method B); at the paper's sample count,
    3 runs × 2e4 samples, the default standard-error threshold tells an intermittent point (|Ψ6|
    jumping by 0.4) from a fluctuating liquid; at the demo's 2 × 120 samples it cannot, and the
    threshold the explore preset scales to them (ensembles/demo.toml, ×√250: 8e-3) restores the split."""
    from warp_pf.analysis.rules import AUTHORS, OURS
    from warp_pf.config import resolve

    default = resolve({"grid": {"d": [0.1], "Pe": [1.0]}}).thresholds
    assert default == Thresholds(min_state_fraction=AUTHORS.min_state_fraction)
    ours = resolve({"grid": {"d": [0.1], "Pe": [1.0]}, "analysis": {"rule_set": "ours"}}).thresholds
    assert ours == Thresholds() and ours.min_state_fraction == OURS.min_state_fraction
    rng = np.random.default_rng(11)

    def labels(runs, T, t):
        out = {}
        for kind, d_eff in (("solid", 1e-5), ("liquid", 1e-2), ("intermittent", 1e-2)):
            st = psi6_stats([_series(kind, T, rng) for _ in range(runs)])
            out[kind] = label_method_a(d_eff, st.sem, t)
        return out

    assert labels(3, 20_000, default) == {"solid": "solid", "liquid": "liquid", "intermittent": "SL"}
    assert labels(2, 120, default)["liquid"] == "SL"  # unscaled: every fluid point looks intermittent
    from warp_pf.config.presets import psi6_sem_threshold

    demo = Thresholds(d_eff=2e-3, psi6_sem=psi6_sem_threshold(2, 120))
    assert labels(2, 120, demo) == {"solid": "solid", "liquid": "liquid", "intermittent": "SL"}


# ------------------------------------------------------------------ undecided, per-replica A, stationarity
def _point(d_effs, psi6_series=None, rule_set="ours"):
    """The points.csv row of one point from its replicas' D_eff (and |Ψ6| series), as the sweep aggregates
    (rows without the decision columns: only the closeness to the thresholds is judged)."""
    import pandas as pd

    from warp_pf.config import resolve
    from warp_pf.labels import aggregate

    cfg = resolve({"grid": {"d": [0.1], "Pe": [2.4]}, "analysis": {"rule_set": rule_set}})
    rows = []
    for r, de in enumerate(d_effs):
        s = np.full(200, 0.8) if psi6_series is None else psi6_series[r]
        rows.append(
            dict(N=36, d=0.1, Pe=2.4, L=41, alpha=1.0, K=2.0, v0=0.00288, replica=r, status="ok", D_eff=de)
            | dict(psi6_mean=s.mean(), psi6_var=s.var(), psi6_n=s.size, defects_mean=0.0, n_jumps=0)
            | dict(fraction_liquid=0.0, intermittent=False, stationary=True, wall_time=1.0, site_updates_per_s=1.0)
        )
    return aggregate(pd.DataFrame(rows), cfg).iloc[0]


@pytest.mark.parametrize(
    "d_effs,label,undecided",
    [
        ([1.0e-3, 1.1e-3, 0.9e-3], "liquid", False),  # 1.0e-3 ± 5.8e-5: 8.7 errors above 5e-4
        ([5.5e-4, 6.5e-4, 6.0e-4], "liquid", False),  # 6.0e-4 ± 2.9e-5: 3.5 errors above
        ([4.0e-4, 8.0e-4, 6.0e-4], "liquid", True),  # 6.0e-4 ± 1.2e-4: 0.9 errors above
        ([3.0e-4, 6.0e-4, 4.0e-4], "solid", True),  # 4.3e-4 ± 8.8e-5: 0.8 errors below
        ([1.0e-4, 2.0e-4, 1.5e-4], "solid", False),  # 1.5e-4 ± 2.9e-5: 12 errors below
        # the short CPU run's (0.1, 2.4) at N = 36: −2.3e-4 ± 6.0e-4, its replicas 2e-3 apart
        ([-2.2587e-4, 7.9280e-4, -1.27007e-3], "solid", True),
        ([7.0e-4], "liquid", True),  # one replica: no error, nothing decided
    ],
)
def test_undecided_where_d_eff_is_within_two_replica_errors_of_its_threshold(d_effs, label, undecided):
    p = _point(d_effs)
    assert p["label_dynamical"] == label and bool(p["undecided"]) is undecided
    if len(d_effs) > 1:
        assert p["D_eff_se"] == pytest.approx(np.std(d_effs, ddof=1) / math.sqrt(len(d_effs)), rel=1e-12)


def test_psi6_sem_error_is_the_replica_jackknife_of_the_pooled_standard_error():
    from warp_pf.analysis.phases import psi6_sem_error

    rng = np.random.default_rng(4)
    series = [rng.normal(m, s, n) for m, s, n in ((0.8, 0.05, 300), (0.5, 0.1, 200), (0.7, 0.02, 250))]
    n_all = sum(s.size for s in series)
    # leave each replica out, pool the rest: the pooled std at every sample of the point
    loo = np.array([np.concatenate(series[:r] + series[r + 1 :]).std() for r in range(3)])
    want = math.sqrt(2 / 3 * ((loo - loo.mean()) ** 2).sum()) / math.sqrt(n_all)
    got = psi6_sem_error([s.size for s in series], [s.mean() for s in series], [s.var() for s in series])
    assert got == pytest.approx(want, rel=1e-12)
    assert math.isnan(psi6_sem_error([300], [0.8], [0.0025]))


def test_undecided_where_the_psi6_standard_error_cannot_tell_sl_from_liquid():
    """All three points are liquid by a wide margin in D_eff; method A then rests on SE(|Ψ6|) against
    5e-4 (3 × 200 samples here).  A point whose replicas sit at different |Ψ6| (an intermittent-looking
    spread) has a large SE with a large jackknife error; one of steady replicas is far from the threshold
    on either side."""
    rng = np.random.default_rng(5)
    quiet = [0.8 + 0.003 * rng.normal(size=200) for _ in range(3)]  # SE ≈ 1.2e-4 ± 1e-5: liquid, decided
    loud = [np.full(200, 0.3) + 0.05 * rng.normal(size=200) for _ in range(3)]  # SE ≈ 2e-3 ± 1e-4: SL
    mixed = [0.8 + 0.003 * rng.normal(size=200), 0.8 + 0.003 * rng.normal(size=200), 0.3 + 0.003 * rng.normal(size=200)]
    for series, label, undecided in ((quiet, "liquid", False), (loud, "SL", False), (mixed, "SL", True)):
        p = _point([1e-2, 1.1e-2, 0.9e-2], series)
        assert p["label_A"] == label and bool(p["undecided"]) is undecided, (label, p["psi6_sem"], p["psi6_sem_se"])
    # the same spread of |Ψ6| at a D_eff far below its threshold: solid by every method, decided
    p = _point([1e-5, 2e-5, 3e-5], mixed)
    assert p["label_A"] == "solid" and not p["undecided"]
    # the authors' SE, √(Σ SE_r²)/R, holds no spread between the replicas: the mixed point is a plain
    # liquid there (each run's own SE is ≈ 2e-4), the loud one still SL
    for series, label in ((quiet, "liquid"), (loud, "SL"), (mixed, "liquid")):
        p = _point([1e-2, 1.1e-2, 0.9e-2], series, rule_set="authors")
        assert p["label_A"] == label and not p["undecided"], (label, p["psi6_sem"], p["psi6_sem_se"])


def test_undecided_says_which_comparison_and_which_labels_rest_on_it():
    from warp_pf.analysis.phases import undecided

    u = undecided(6e-4, 1e-4, 1e-3, 1e-5)  # D_eff 1 error above: every label undecided
    assert u.d_eff and not u.psi6_sem and all(u.method(c) for c in ("label_dynamical", "label_A", "label_B"))
    u = undecided(1e-2, 1e-4, 6e-4, 1e-4)  # liquid for sure, SE 1 error above its threshold: A only
    assert u.psi6_sem and not u.d_eff and u.method("label_A") and not u.method("label_B")
    assert not undecided(np.nan, np.nan, 1e-3, np.nan).any  # Pe = 0: labelled by structure


def test_a_replicas_own_method_a_threshold_is_scaled_for_its_share_of_the_samples():
    """Three replicas each with SE(|Ψ6|) = 8e-4 pool to 8e-4/√3 = 4.6e-4 < 5e-4: the point is not SL by
    method A, and neither may any replica be: one replica holds a third of the samples, so its threshold
    is 5e-4 · √3 = 8.7e-4 (the unscaled 5e-4 would call every replica SL)."""
    from warp_pf.analysis.phases import replica_psi6_threshold
    from warp_pf.config import resolve
    from warp_pf.labels import replica_analysis

    cfg = resolve(
        {
            "grid": {"d": [0.1], "Pe": [2.4], "replicas": 3},
            "protocol": {"production_steps": 200_000},
            "analysis": {"rule_set": "ours"},  # the std of ddof 0 (the authors': ddof 1, × √(200/199))
        }
    )
    assert replica_psi6_threshold(cfg.thresholds, 3) == pytest.approx(5e-4 * math.sqrt(3))
    t = np.arange(200)
    psi6 = 0.8 + 8e-4 * math.sqrt(200) * np.where(t % 2, 1.0, -1.0)  # std 8e-4·√200: SE 8e-4 exactly
    lags, v0 = cfg.lag_times, 2.4 * cfg.model.Dr * cfg.model.R
    msd = 4 * 1e-2 * v0**2 / (2 * cfg.model.Dr) * lags  # D̄_eff = 1e-2: liquid by far
    row = replica_analysis(cfg, "ok", v0, psi6, np.zeros(200), msd, lags)
    assert row["psi6_sem"] == pytest.approx(8e-4) and row["D_eff"] == pytest.approx(1e-2)
    assert row["label_dynamical"] == "liquid" and row["label_A"] == "liquid"
    loud = 0.8 + 9e-4 * math.sqrt(200) * np.where(t % 2, 1.0, -1.0)  # SE 9e-4 > 8.7e-4: this replica is SL
    assert replica_analysis(cfg, "ok", v0, loud, np.zeros(200), msd, lags)["label_A"] == "SL"


def _ar1(rng, T, a):
    x = np.empty(T)
    x[0] = rng.normal()
    for t in range(1, T):
        x[t] = a * x[t - 1] + math.sqrt(1 - a * a) * rng.normal()
    return x


def test_correlation_time_of_an_ar1_series_and_the_error_of_half_means():
    """τ_int = (1 + a)/(1 − a) = 19 samples for AR(1) with a = 0.9 (20 % is the estimator's scatter over
    3000 × 20 samples); the halves' z is their difference over √(var τ/h) each, so a pure step of 0 noise
    is infinitely far and equal constant halves are 0 apart."""
    from warp_pf.analysis.stats import correlation_time, half_means

    rng = np.random.default_rng(9)
    x = np.stack([_ar1(rng, 3000, 0.9) for _ in range(20)], axis=1)
    assert correlation_time(x) == pytest.approx(19.0, rel=0.2)
    assert correlation_time(np.full(50, 0.3)) == 1.0
    step = half_means(np.r_[np.zeros(100), np.ones(100)])
    assert (step.first, step.second, step.z) == (0.0, 1.0, np.inf)
    assert half_means(np.zeros(9)).z == 0.0 and np.isnan(half_means(np.zeros(7)).z)
    h = half_means(x[:, 0])
    tau = [correlation_time(x[:1500, 0]), correlation_time(x[1500:, 0])]
    se = math.sqrt(x[:1500, 0].var() * tau[0] / 1500 + x[1500:, 0].var() * tau[1] / 1500)
    assert h.z == pytest.approx((x[1500:, 0].mean() - x[:1500, 0].mean()) / se, rel=1e-12)


def test_a_replica_that_melts_during_production_is_not_stationary():
    """Solid (|Ψ6| 0.82, no defects) for the first 40 % of 200 samples, then liquid (0.35, defects 0.25),
    both with AR(1) noise: the (0.1, 3.0) replicas of the short CPU run.  Flagged; a replica that switches
    every 20 samples (many dwells each half) and one that drifts inside its phase are not."""
    from warp_pf.analysis.phases import stationarity

    rng = np.random.default_rng(1)
    T = 200
    solid = np.arange(T) < 80
    psi6 = np.where(solid, 0.82, 0.35) + 0.05 * _ar1(rng, T, 0.8)
    defects = np.where(solid, 0.0, 0.25) + np.where(solid, 0.0, 0.05 * _ar1(rng, T, 0.8))
    s = stationarity(psi6, defects)
    assert not s.stationary and s.psi6.first > 0.5 > s.psi6.second and s.defects.second > 0.05 > s.defects.first
    switching = (np.arange(T) // 20) % 2 == 0
    s = stationarity(np.where(switching, 0.82, 0.35) + 0.05 * _ar1(rng, T, 0.8), np.where(switching, 0.0, 0.25))
    assert s.stationary
    drift = 0.3 + 0.2 * np.arange(T) / T + 0.02 * _ar1(rng, T, 0.8)  # liquid, |Ψ6| 0.3 → 0.5: one phase
    assert stationarity(drift, np.full(T, 0.3)).stationary


def test_a_stationary_replica_sitting_on_the_level_is_rarely_flagged():
    """|Ψ6| stationary at 0.5 ± 0.1, the level itself, AR(1) with τ_int = 9 over 200 samples: the halves
    fall on opposite sides half the time, but a change of phase also needs them 3 errors apart.  Measured
    4 % over many such series (STATIONARY_Z); 100 give 4 ± 2, so at most 10."""
    from warp_pf.analysis.phases import stationarity

    rng = np.random.default_rng(3)
    flagged = sum(not stationarity(0.5 + 0.1 * _ar1(rng, 200, 0.8), np.zeros(200)).stationary for _ in range(100))
    assert flagged <= 10


# ------------------------------------------------------------------ the rule sets and the run's own undecided labels
def _short_cfg(rule_set="authors", production=8000, sample_every=100, replicas=2):
    """The acceptance case's config: N = 16 at (0.1, 2.0), 8000 production steps sampled every 100."""
    from warp_pf.config import resolve

    return resolve(
        {
            "system": {"n": 4},
            "grid": {"points": [[0.1, 2.0]], "replicas": replicas},
            "protocol": {"production_steps": production, "sample_every": sample_every},
            "analysis": {"rule_set": rule_set},
        }
    )


def _ballistic_then_caged(lags_drt, cage):
    """A crystal's MSD before 1/D_r: ballistic, turning over into a cage of ``cage`` δx² at D_r t ≈ 0.25."""
    return cage * (1.0 - np.exp(-((lags_drt / 0.25) ** 2)))


@pytest.mark.parametrize("rule_set", ["authors", "ours"])
def test_a_crystal_read_before_the_persistence_time_is_undecided_not_liquid(rule_set):
    """The acceptance case on constructed series: N = 16, D_r t = 0.4 of production.  The window D_r t ∈
    [0.1, 0.3] sees a crystal's sub-cage motion (its MSD still rising, D̄_eff far above 5e-4, α ≈ 1.5), and
    |Ψ6| steady at 0.9 over 80 samples: every label is undecided, with its reasons, under either set."""
    from warp_pf.labels import aggregate, in_point_context, replica_analysis

    cfg = _short_cfg(rule_set)
    lags = cfg.lag_times
    v0 = 2.0 * cfg.model.Dr * cfg.model.R
    msd = _ballistic_then_caged(lags * cfg.model.Dr, 1.0)
    rng = np.random.default_rng(2)
    rows = []
    for r in range(2):
        psi6 = 0.9 + 0.01 * _ar1(rng, 80, 0.95)  # τ_int = 39 samples: the series spans 2 of them
        row = replica_analysis(cfg, "ok", v0, psi6, np.zeros(80), msd, lags)
        assert row["D_eff"] > 4 * 5e-4 and row["msd_alpha"] > 1.1
        assert row["label_dynamical"] == row["label_A"] == row["label_B"] == "undecided"
        assert "before the persistence time" in row["why_undecided"]
        rows.append(
            dict(N=16, d=0.1, Pe=2.0, L=41, alpha=1.0, K=2.0, v0=v0, replica=r, status="ok", wall_time=1.0)
            | dict(site_updates_per_s=1.0)
            | row
        )
    import pandas as pd

    reps = in_point_context(pd.DataFrame(rows), cfg)
    p = aggregate(reps, cfg).iloc[0]
    assert (p["label_dynamical"], p["label_A"], p["label_B"]) == ("undecided",) * 3 and p["undecided"]
    why = p["why_undecided"].split("; ")
    assert why[0].startswith("all labels: MSD not asymptotic over D_r t [0.099, 0.3]")
    assert any(w.startswith("method A: |Ψ6|(t) spans") for w in why)
    assert any(w.startswith("method B: cannot return SL") for w in why)
    # the same replicas over a run long enough (D_r t = 40): a diffusive window decides them liquid
    long = _short_cfg(rule_set, production=800_000, sample_every=1000)
    lags = long.lag_times
    msd = 4 * 5e-3 * v0**2 / (2 * long.model.Dr) * lags  # D̄_eff = 5e-3, α = 1
    psi6 = 0.4 + 0.05 * rng.normal(size=800)
    row = replica_analysis(long, "ok", v0, psi6, np.zeros(800), msd, lags)
    assert row["label_dynamical"] == "liquid" and row["why_undecided"] == ""


def test_the_rule_sets_differ_where_their_sources_do():
    """A replica whose MSD falls over the window (slope < 0) and whose defect signal has a 30-frame liquid
    start: the authors' rules clamp its D_eff to 0 and count the start as a jump; ours keep the negative
    D_eff and absorb the start."""
    from warp_pf.labels import replica_analysis

    out = {}
    for rule_set in ("authors", "ours"):
        cfg = _short_cfg(rule_set, production=200_000, sample_every=1000, replicas=3)
        lags = cfg.lag_times
        v0 = 2.4 * cfg.model.Dr * cfg.model.R
        msd = 8.0 - 1e-5 * lags  # a solid's noisy plateau that happens to fall
        defects = np.r_[np.full(30, 0.11), np.zeros(170)]
        out[rule_set] = replica_analysis(cfg, "ok", v0, np.full(200, 0.85), defects, msd, lags)
    a, o = out["authors"], out["ours"]
    assert a["D_eff"] == 0.0 and o["D_eff"] < 0
    assert (a["n_jumps"], o["n_jumps"]) == (1, 0)
    assert a["label_dynamical"] == o["label_dynamical"] == "solid" and a["why_undecided"] == o["why_undecided"] == ""


def test_a_replicas_own_threshold_counts_the_replicas_that_finished():
    """Three replicas planned, one failed: the two healthy ones hold half the point's samples each, so a
    replica's method-A threshold is 5e-4 · √2 (not · √3): SE 8e-4 > 7.1e-4 is SL for a replica of this
    point, though it would not be with all three."""
    import pandas as pd

    from warp_pf.config import resolve
    from warp_pf.labels import in_point_context, replica_analysis

    cfg = resolve(
        {
            "grid": {"d": [0.1], "Pe": [2.4], "replicas": 3},
            "protocol": {"production_steps": 200_000},
            "analysis": {"rule_set": "ours"},
        }
    )
    t = np.arange(200)
    psi6 = 0.8 + 8e-4 * math.sqrt(200) * np.where(t % 2, 1.0, -1.0)  # SE 8e-4, no correlation
    lags, v0 = cfg.lag_times, 2.4 * cfg.model.Dr * cfg.model.R
    msd = 4 * 1e-2 * v0**2 / (2 * cfg.model.Dr) * lags
    rows = []
    for r, status in enumerate(("ok", "ok", "left_subdomain")):
        row = replica_analysis(cfg, status, v0, psi6, np.zeros(200), msd, lags)
        rows.append(dict(N=36, d=0.1, Pe=2.4, v0=v0, replica=r, status=status) | row)
    before = pd.DataFrame(rows)
    assert (before["label_A"][:2] == "liquid").all()  # × √3 (grid.replicas): 8.7e-4
    after = in_point_context(before, cfg)
    assert (after["label_A"][:2] == "SL").all() and after["label_A"][2] == "left_subdomain"
