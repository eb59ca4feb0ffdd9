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
    """The defaults a sweep uses (no [analysis] table) are the library's; at the paper's sample count,
    3 runs × 2e4 samples, the default standard-error threshold tells an intermittent point (|Ψ6|
    jumping by 0.4) from a fluctuating liquid; at the demo's 2 × 120 samples it cannot, and the
    demo's scaled threshold (ensembles/demo.toml, ×√250 rounded up to 1e-2) restores the split."""
    from warp_pf.config import resolve, thresholds_of

    default = thresholds_of(resolve({"grid": {"d": [0.1], "Pe": [1.0]}}))
    assert default == Thresholds()
    rng = np.random.default_rng(11)

    def labels(runs, T, t):
        out = {}
        for kind, d_eff in (("solid", 1e-5), ("liquid", 1e-2), ("intermittent", 1e-2)):
            st = psi6_stats([_series(kind, T, rng) for _ in range(runs)])
            out[kind] = label_method_a(d_eff, st.sem, t)
        return out

    assert labels(3, 20_000, default) == {"solid": "solid", "liquid": "liquid", "intermittent": "SL"}
    assert labels(2, 120, default)["liquid"] == "SL"  # unscaled: every fluid point looks intermittent
    demo = Thresholds(d_eff=2e-3, psi6_sem=1e-2)
    assert labels(2, 120, demo) == {"solid": "solid", "liquid": "liquid", "intermittent": "SL"}
