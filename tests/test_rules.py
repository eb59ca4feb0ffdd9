"""The authors' rule set (warp_pf.analysis.rules) on hand-made signals and hand-computed replicas.

Method B's debounce: a state change stands only once the new state has held for 101 consecutive raw
frames, the look-ahead cut short at the ends.  Every expected count below follows from that sentence by
hand; the signals are built so that each case tests one part of it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warp_pf.analysis.phases import intermittency
from warp_pf.analysis.rules import (
    AUTHORS_HOLD,
    RULE_SETS,
    clamp_d_eff,
    combined_se,
    combined_se_error,
    hold_debounce,
    hold_frames,
    hold_full_jumps,
    hold_intermittency,
    hold_max_jumps,
    mean_and_error,
    rule_set,
    run_se,
    run_se_from_moments,
)

H = AUTHORS_HOLD  # 101


def runs(*pairs: tuple[int, int]) -> np.ndarray:
    """A binary signal from (state, frames) runs."""
    return np.concatenate([np.full(n, s, dtype=np.int8) for s, n in pairs])


def jumps(b: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(hold_debounce(b, H))))


def test_the_authors_hold_is_101_frames_at_their_cadence():
    # 5/D_r at one frame per 10³ steps of Δt = 0.5 with D_r = 10⁻⁴: the frame of the change + 100 after it
    assert hold_frames(5.0, 1e-4, 1000 * 0.5) == 101 == H
    assert hold_frames(5.0, 1e-4, 500 * 0.5) == 201  # twice the frames at twice the cadence
    assert hold_frames(5.0, 0.0, 500.0) == 1


@pytest.mark.parametrize("blip", [1, 50, 99, 100])
def test_blips_shorter_than_the_hold_never_change_the_state(blip):
    # a solid run with a liquid blip of fewer than 101 frames in its middle: removed, 0 jumps
    b = runs((0, 300), (1, blip), (0, 300))
    out = hold_debounce(b, H)
    assert not out.any() and jumps(b) == 0
    # many of them, each followed by a return: still nothing
    b = np.tile(runs((0, 120), (1, blip)), 10)
    b = np.concatenate([b, np.zeros(200, np.int8)])
    assert jumps(b) == 0


def test_an_excursion_of_the_full_hold_changes_the_state_and_one_frame_less_does_not():
    b = runs((0, 300), (1, H), (0, 300))
    out = hold_debounce(b, H)
    assert jumps(b) == 2 and out[300 : 300 + H].all() and not out[:300].any() and not out[300 + H :].any()
    assert jumps(runs((0, 300), (1, H - 1), (0, 300))) == 0


def test_a_blip_inside_a_long_excursion_delays_nothing_already_accepted():
    # liquid accepted at frame 300 (≥ 101 frames); a 20-frame solid blip inside it is ignored (it does not
    # hold), so the excursion is one liquid dwell: 2 jumps, and the smoothed signal is liquid over the blip
    b = runs((0, 300), (1, 150), (0, 20), (1, 150), (0, 300))
    out = hold_debounce(b, H)
    assert jumps(b) == 2 and out[300:620].all()


def test_a_change_waits_for_the_first_frame_from_which_the_new_state_holds():
    # the liquid run starts with a 10-frame liquid blip, a 5-frame solid gap, then 200 liquid frames: the
    # change is accepted at the first frame from which 101 liquid frames follow, i.e. after the gap
    b = runs((0, 300), (1, 10), (0, 5), (1, 200), (0, 300))
    out = hold_debounce(b, H)
    assert jumps(b) == 2
    assert not out[:315].any() and out[315:515].all() and not out[515:].any()


def test_the_first_frame_is_never_questioned_so_a_short_first_excursion_counts():
    # frame 0 liquid, solid after: the first state is frame 0's; the change at frame 1 holds: 1 jump
    assert jumps(runs((1, 1), (0, 400))) == 1
    # a 30-frame liquid start then solid: 1 jump (ours absorbs the short end run: 0)
    b = runs((1, 30), (0, 400))
    assert jumps(b) == 1
    assert intermittency(b.astype(float) * 0.2, sample_dt=500.0, Dr=1e-4).n_jumps == 0


def test_the_look_ahead_is_cut_short_at_the_end_so_a_short_last_excursion_counts():
    # 30 liquid frames at the end: fewer than 101 remain, all liquid: accepted, 1 jump
    assert jumps(runs((0, 400), (1, 30))) == 1
    assert jumps(runs((0, 400), (1, 1))) == 1  # even the very last frame alone
    # but a short excursion that returns before the end is still removed
    assert jumps(runs((0, 400), (1, 30), (0, 5))) == 0
    # a short first and a short last excursion around a solid middle: two jumps, SL by the authors' count
    b = runs((1, 20), (0, 300), (1, 20))
    assert jumps(b) == 2
    # ours: no intermittency (the short end runs are absorbed)
    assert intermittency(b.astype(float) * 0.2, sample_dt=500.0, Dr=1e-4).n_jumps == 0


def test_a_clean_telegraph_signal_keeps_every_jump():
    b = runs((0, 300), (1, 200), (0, 400), (1, 101), (0, 150))
    assert jumps(b) == 4
    np.testing.assert_array_equal(hold_debounce(b, H), b)


def test_hold_intermittency_binarises_above_the_threshold():
    d = np.concatenate([np.full(300, 0.05), np.full(200, 0.0556), np.full(300, 0.0)])  # one 5–7 pair in 36: 2/36
    r = hold_intermittency(d, threshold=0.05)
    assert r.n_jumps == 2 and r.fraction_liquid == 200 / 800  # 0.05 itself is solid ("> threshold")
    assert hold_intermittency(d, threshold=0.1).n_jumps == 0  # the threshold of the authors' N = 36 signal script
    e = hold_intermittency(np.empty(0))
    assert e.n_jumps == 0 and math.isnan(e.fraction_liquid)


@pytest.mark.parametrize("samples", [2, 102, 103, 203, 204, 1000])
def test_hold_max_jumps_is_reached_and_not_exceeded(samples):
    J = hold_max_jumps(samples, H)
    # the signal that reaches it: a 1-frame first dwell, full holds, the rest in the last dwell
    dwells = [1] + [H] * (J - 1)
    dwells.append(samples - sum(dwells))
    assert dwells[-1] >= 1
    b = np.concatenate([np.full(n, k % 2, np.int8) for k, n in enumerate(dwells)])
    assert jumps(b) == J
    # and no alternation of the same length does better (every dwell one frame shorter than the hold)
    worst = np.concatenate([np.full(n, k % 2, np.int8) for k, n in enumerate([1] + [H - 1] * samples)])[:samples]
    assert jumps(worst) <= J
    assert hold_max_jumps(200, H) == 2 and hold_max_jumps(102, H) == 1 and hold_max_jumps(1, H) == 0
    # with every dwell a full hold (no short end excursion): ⌊S/101⌋ − 1
    assert [hold_full_jumps(s, H) for s in (100, 200, 202, 303, 20000)] == [0, 0, 1, 2, 197]
    assert jumps(runs((0, 101), (1, 101))) == 1 == hold_full_jumps(202, H)


def test_run_se_and_the_combination_of_three_replicas_by_hand():
    a, b, c = np.array([0.8, 0.9, 1.0]), np.array([0.5, 0.7]), np.array([0.6, 0.6, 0.6, 1.0])
    # σ (ddof 1) / √n by hand: a: σ = 0.1, SE = 0.1/√3; b: σ = √0.02, SE = 0.1; c: σ = 0.2, SE = 0.1
    se = [run_se(a), run_se(b), run_se(c)]
    assert se == pytest.approx([0.1 / math.sqrt(3), 0.1, 0.1], rel=1e-12)
    # the same from a replica's count and population variance (replicas.csv keeps those)
    assert run_se_from_moments(3, a.var()) == pytest.approx(se[0], rel=1e-12)
    assert math.isnan(run_se_from_moments(1, 0.0)) and math.isnan(run_se(np.array([0.3])))
    # point: √(Σ SE²) / R = √(0.01/3 + 0.01 + 0.01) / 3
    want = math.sqrt(0.01 / 3 + 0.02) / 3
    assert combined_se(se) == pytest.approx(want, rel=1e-12)
    # its jackknife over the replicas: leave-one-out values √(Σ_{r≠k} SE²)/2
    loo = np.array([math.sqrt(0.02) / 2, math.sqrt(0.01 / 3 + 0.01) / 2, math.sqrt(0.01 / 3 + 0.01) / 2])
    jk = math.sqrt(2 / 3 * ((loo - loo.mean()) ** 2).sum())
    assert combined_se_error(se) == pytest.approx(jk, rel=1e-12)
    # ours would pool the three series: std of the nine samples / √9, larger where the replicas' means differ
    pooled = np.concatenate([a, b, c])
    assert pooled.std() / 3 > combined_se(se)
    assert math.isnan(combined_se([])) and math.isnan(combined_se([0.1, np.nan]))


def test_the_clamp_by_hand_on_the_short_runs_replicas():
    # the CPU short run's (0.1, 2.4), N = 36: three replicas' D_eff (their slopes have the same sign)
    d = np.array([-2.3e-4, 7.9e-4, -1.3e-3])
    slope = d * 4 * (0.00288**2 / 2e-4)  # slope = 4 D0 D_eff
    v0 = np.full(3, 0.00288)
    kept = clamp_d_eff(d, slope, v0)
    np.testing.assert_array_equal(kept, [0.0, 7.9e-4, 0.0])
    mean, err = mean_and_error(kept)
    assert mean == pytest.approx(7.9e-4 / 3, rel=1e-12)  # 2.6e-4: theirs; ours, the plain mean, −2.5e-4
    assert err == pytest.approx(np.std([0.0, 7.9e-4, 0.0], ddof=1) / math.sqrt(3), rel=1e-12)
    assert err == pytest.approx(7.9e-4 / 3, rel=1e-12)  # σ = 7.9e-4/√3 for one nonzero value of three
    # v0 = 0: D_eff = 0 (a solid), whatever the slope; a NaN slope (no fit) stays NaN
    np.testing.assert_array_equal(clamp_d_eff([np.nan, 3e-4], [0.1, 0.1], [0.0, 0.001]), [0.0, 3e-4])
    assert np.isnan(clamp_d_eff([np.nan], [np.nan], [0.001])[0])
    m1, e1 = mean_and_error([4e-4])
    assert m1 == 4e-4 and math.isnan(e1)


def test_rule_sets_are_named_for_their_source():
    assert RULE_SETS[0] == "authors"
    a, o = rule_set("authors"), rule_set("ours")
    assert (a.debounce, a.min_state_fraction, a.se, a.clamp) == ("hold", 0.0, "per_run", True)
    assert (o.debounce, o.min_state_fraction, o.se, o.clamp) == ("delete_short", 0.1, "pooled", False)
    with pytest.raises(ValueError, match="unknown rule set"):
        rule_set("paper")


def test_a_rule_set_applied_to_replicas_and_points():
    from warp_pf.analysis.phases import pool_psi6, psi6_sem_error
    from warp_pf.analysis.rules import (
        AUTHORS,
        OURS,
        max_jumps,
        point_se,
        replica_d_eff,
        replica_intermittency,
        replica_se,
        state_fraction,
    )

    assert (
        replica_d_eff(AUTHORS, -2.3e-4, -1.0, 0.00288) == 0.0 and replica_d_eff(OURS, -2.3e-4, -1.0, 0.00288) == -2.3e-4
    )
    x = np.array([0.8, 0.9, 1.0])
    assert replica_se(AUTHORS, x) == pytest.approx(0.1 / math.sqrt(3)) and replica_se(OURS, x) == pytest.approx(
        x.std() / math.sqrt(3)
    )
    series = [np.array([0.8, 0.9, 1.0]), np.array([0.5, 0.7]), np.array([0.6, 0.6, 0.6, 1.0])]
    n, v, m = [s.size for s in series], [s.var() for s in series], [s.mean() for s in series]
    se, err = point_se(AUTHORS, n, v, m)
    assert se == pytest.approx(math.sqrt(0.01 / 3 + 0.02) / 3, rel=1e-12) and err > 0
    assert point_se(OURS, n, v, m) == (pool_psi6(n, m, v).sem, psi6_sem_error(n, m, v))
    assert (
        state_fraction(AUTHORS, None) == 0.0
        and state_fraction(OURS, None) == 0.1
        and state_fraction(AUTHORS, 0.2) == 0.2
    )
    # a 30-frame liquid start: a jump under the authors' hold, none under ours (at 500 δt a frame, D_r = 1e-4)
    d = np.concatenate([np.full(30, 0.2), np.zeros(400)])
    assert replica_intermittency(AUTHORS, d, 0.05, 5.0, 1e-4, 500.0) == (1, 30 / 430)
    assert replica_intermittency(OURS, d, 0.05, 5.0, 1e-4, 500.0) == (0, 0.0)
    # the CPU short run's 200 frames at 10³ steps of Δt = 0.5: the authors' 2 (0 with full dwells), ours 1
    assert max_jumps(AUTHORS, 200, 5.0, 1e-4, 500.0) == (2, 0) and max_jumps(OURS, 200, 5.0, 1e-4, 500.0) == (1, 1)
