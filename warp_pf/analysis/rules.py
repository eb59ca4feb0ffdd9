"""The two rule sets that turn a run's series into labels: the authors' analysis scripts and ours.

Loewe, Chiang, Marenduzzo & Marchetti computed their labels with scripts published beside their simulator
(mchchiang/phase_field_model, ``c/benjamin_model/analysis``); where the paper's text leaves a choice open
those scripts make it, and where this project had chosen differently both choices are kept, under a name
(docs/model.md §5 says each rule's source and how the two differ):

``"authors"`` (the default)
    * method B: ⟨|ΔN_nn|⟩(t) binarised at 0.05; a change of state is accepted only once the new state has
      held for ``hold`` = 101 consecutive raw frames (5/D_r at a frame per 10³ steps, the frame of the
      change included), the look-ahead cut short at the ends of the run, so a short first or last
      excursion counts (:func:`hold_debounce`); a run is intermittent with at least 2 jumps of the smoothed
      signal; no rule on the fraction of time in each state;
    * SE(|Ψ6|) of a run: its std (ddof = 1) / √n_r; of a point: √(Σ_r SE_r²) / R (:func:`run_se`,
      :func:`combined_se`);
    * D_eff of a run is 0 where its fitted slope is ≤ 0 or v0 = 0, before the runs are averaged; the point's
      error is their std (ddof = 1) / √R (:func:`clamp_d_eff`, :func:`mean_and_error`).
``"ours"``
    * method B: runs shorter than min_duration/D_r deleted shortest first, the end runs absorbed
      (:func:`warp_pf.analysis.phases.remove_short_excursions`); ≥ 2 jumps and ≥ 0.1 of the time in each state;
    * SE(|Ψ6|): the std of the pooled series / √(Σ n_r) (:func:`warp_pf.analysis.phases.pool_psi6`);
    * D_eff kept as fitted (negative slopes too), NaN at v0 = 0 (the structural label decides there).

Pure NumPy on arrays; no file is read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .phases import intermittency, min_run_samples, pool_psi6, psi6_sem_error
from .stats import jackknife_se

#: the rule sets by name; the first is the default of ``analysis.rules``
RULE_SETS = ("authors", "ours")
DEFAULT_RULES = RULE_SETS[0]

#: the authors' hold [frames]: a new state must last this many consecutive raw frames to be accepted
#: (their ``time_thres`` = 10⁵ steps at ``tinc`` = 10³ steps looks 100 frames past the frame of the change)
AUTHORS_HOLD = 101


@dataclass(frozen=True)
class RuleSet:
    """What one rule set decides (module docstring).

    name : "authors" or "ours"
    debounce : "hold" (:func:`hold_debounce`) or "delete_short" (``phases.remove_short_excursions``)
    min_state_fraction : method B's least fraction of a run's time in each state (0: no such rule)
    se : "per_run" (:func:`combined_se`) or "pooled" (``phases.pool_psi6``)
    clamp : a run's D_eff is 0 where its slope is ≤ 0 or v0 = 0 (:func:`clamp_d_eff`); else kept as fitted
        and NaN at v0 = 0
    """

    name: str
    debounce: str
    min_state_fraction: float
    se: str
    clamp: bool


AUTHORS = RuleSet("authors", "hold", 0.0, "per_run", True)
OURS = RuleSet("ours", "delete_short", 0.1, "pooled", False)


def rule_set(name: str) -> RuleSet:
    """The :class:`RuleSet` called ``name`` (one of :data:`RULE_SETS`); ``ValueError`` for another name."""
    sets = {r.name: r for r in (AUTHORS, OURS)}
    if name not in sets:
        raise ValueError(f"unknown rule set {name!r}; one of {', '.join(RULE_SETS)}")
    return sets[name]


# ------------------------------------------------------------------ method B: the authors' debounce
def hold_debounce(binary: np.ndarray, hold: int = AUTHORS_HOLD) -> np.ndarray:
    """The authors' smoothing of a binary defect signal: a change of state stands only if it holds.

    Walking forward from the first frame (whose raw state is kept as it is), a frame whose raw state
    differs from the current smoothed state changes it only if the raw signal stays in the new state for
    ``hold`` consecutive frames starting at that frame — or up to the last frame, where fewer remain (the
    look-ahead is cut short at the end, so a short last excursion stands; the first frame is never
    questioned, so a short first excursion stands too).  Otherwise the frame keeps the current state.
    The look-ahead reads the raw signal, never the smoothed one.

    Parameters
    ----------
    binary : (S,) 0/1 states (1 = liquid), one per frame
    hold : frames a new state must last, the frame of the change included (the authors': 101)

    Returns
    -------
    (S,) int8 smoothed states
    """
    raw = np.asarray(binary, dtype=np.int8).ravel()
    S = raw.size
    out = raw.copy()
    if S < 2 or hold <= 1:
        return out
    # run[i]: consecutive frames from i on with the raw state of frame i (counted backwards)
    run = np.ones(S, dtype=np.int64)
    for i in range(S - 2, -1, -1):
        if raw[i + 1] == raw[i]:
            run[i] = run[i + 1] + 1
    current = raw[0]
    for i in range(1, S):
        # the new state must cover frames i … i + hold − 1, or every frame left when fewer remain
        if raw[i] != current and run[i] >= min(hold, S - i):
            current = raw[i]
        out[i] = current
    return out


@dataclass(frozen=True)
class HoldIntermittency:
    """Method B on one run under the authors' rules: smoothed signal, its jumps, the fraction liquid."""

    binary: np.ndarray
    n_jumps: int
    fraction_liquid: float


def hold_intermittency(defects: np.ndarray, threshold: float = 0.05, hold: int = AUTHORS_HOLD) -> HoldIntermittency:
    """Binarise ⟨|ΔN_nn|⟩(t) at ``threshold`` (above: 1, liquid), smooth it with :func:`hold_debounce`,
    count the jumps of the smoothed signal and the fraction of frames liquid (NaN for an empty series)."""
    b = hold_debounce((np.asarray(defects, dtype=np.float64).ravel() > threshold).astype(np.int8), hold)
    jumps = int(np.count_nonzero(np.diff(b)))
    return HoldIntermittency(b, jumps, float(b.mean()) if b.size else float("nan"))


def hold_frames(min_duration: float, Dr: float, sample_dt: float) -> int:
    """The hold of :func:`hold_debounce` for ``min_duration`` [1/D_r] at one frame per ``sample_dt`` [δt]:
    the frame of the change plus ⌊min_duration / (D_r · sample_dt)⌋ frames after it (the authors' 5/D_r at
    10³ steps of Δt = 0.5, D_r = 10⁻⁴: 1 + 100 = 101).  1 (no smoothing) at D_r = 0."""
    if Dr <= 0:
        return 1
    # round before flooring: 5 / (1e-4 · 500) is 99.99999999999999 in floating point, not 100
    return 1 + int(math.floor(round(min_duration / (Dr * sample_dt), 9)))


def hold_max_jumps(samples: int, hold: int) -> int:
    """The most jumps :func:`hold_debounce` can leave in a run of ``samples`` frames.

    Every dwell but the first and the last must last ``hold`` frames (a change stands only if its new state
    holds that long, and the next change needs a frame of the other state); the first and the last may be
    one frame each.  J jumps thus need hold · (J − 1) + 2 frames; 0 for fewer than 2 frames.
    """
    if samples < 2:
        return 0
    return (samples - 2) // max(int(hold), 1) + 1


# ------------------------------------------------------------------ SE(|Ψ6|) under the authors' rules
def run_se(series: np.ndarray) -> float:
    """A run's standard error of |Ψ6| as the authors' time average computes it: std (ddof = 1) / √n.
    NaN for fewer than two finite samples."""
    x = np.asarray(series, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    return float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan")


def run_se_from_moments(n: int, var: float) -> float:
    """:func:`run_se` from a run's sample count and population variance (ddof = 0), as replicas.csv keeps
    them: √(var · n/(n − 1)) / √n = √(var / (n − 1)).  NaN for n < 2."""
    return float(math.sqrt(var / (n - 1))) if n > 1 and np.isfinite(var) else float("nan")


def combined_se(se_runs) -> float:
    """A point's SE(|Ψ6|) from its runs' own, as the authors average files: √(Σ_r SE_r²) / R.

    R counts the runs given (the healthy replicas); NaN where any of them is NaN or none is given."""
    se = np.asarray(se_runs, dtype=np.float64).ravel()
    if not se.size or not np.isfinite(se).all():
        return float("nan")
    return float(math.sqrt((se**2).sum()) / se.size)


def combined_se_error(se_runs) -> float:
    """The replica jackknife of :func:`combined_se` (the runs are the independent units); NaN for fewer
    than two runs."""
    se = np.asarray(se_runs, dtype=np.float64).ravel()
    return jackknife_se(lambda keep: combined_se(se[keep]), se.size)


# ------------------------------------------------------------------ D̄_eff under the authors' rules
def clamp_d_eff(d_eff, slope, v0) -> np.ndarray:
    """Runs' D_eff as the authors keep them: 0 where the fitted slope is ≤ 0 or v0 = 0, else as fitted.

    d_eff, slope, v0 : (R,) the runs' D̄_eff (NaN at v0 = 0), MSD slopes [δx²/δt] and speeds [δx/δt]"""
    d = np.asarray(d_eff, dtype=np.float64).ravel()
    s = np.asarray(slope, dtype=np.float64).ravel()
    v = np.asarray(v0, dtype=np.float64).ravel()
    # a NaN slope (too short a window) is no measurement: it stays NaN rather than becoming a solid
    zero = (v <= 0) | (s <= 0)
    return np.where(zero, 0.0, d)


def mean_and_error(values) -> tuple[float, float]:
    """(mean, std (ddof = 1) / √R) of the runs' values, as the authors average runs; the error is NaN for
    one run, both are NaN for none."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if not x.size:
        return float("nan"), float("nan")
    err = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(x.mean()), err


def hold_full_jumps(samples: int, hold: int) -> int:
    """The most jumps :func:`hold_debounce` leaves where every dwell, the first and the last too, lasts the
    hold: ⌊samples / hold⌋ − 1 (at least 0) — the jumps a run holds without a short end excursion."""
    return max(int(samples) // max(int(hold), 1) - 1, 0)


# ------------------------------------------------------------------ a rule set applied to a replica, a point
def replica_d_eff(rules: RuleSet, value: float, slope: float, v0: float) -> float:
    """A replica's D_eff under ``rules``: clamped (:func:`clamp_d_eff`) under the authors', as fitted under ours."""
    return float(clamp_d_eff([value], [slope], [v0])[0]) if rules.clamp else float(value)


def replica_se(rules: RuleSet, psi6: np.ndarray) -> float:
    """A replica's SE(|Ψ6|) under ``rules``: std (ddof 1)/√n under the authors' (:func:`run_se`), std
    (ddof 0)/√n under ours (the pooled estimator of one series, ``phases.pool_psi6``)."""
    x = np.asarray(psi6, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if rules.se == "per_run":
        return run_se(x)
    return float(x.std() / math.sqrt(x.size)) if x.size else float("nan")


def point_se(rules: RuleSet, n, var, mean) -> tuple[float, float]:
    """A point's SE(|Ψ6|) and its replica jackknife from its healthy replicas' sample counts, population
    variances and means (what replicas.csv keeps): √(Σ SE_r²)/R under the authors' rules, the pooled
    series' under ours.  Replicas with no sample are left out."""
    n = np.asarray(n, dtype=np.float64).ravel()
    v = np.asarray(var, dtype=np.float64).ravel()
    m = np.asarray(mean, dtype=np.float64).ravel()
    keep = n > 0
    if rules.se == "per_run":
        se = [run_se_from_moments(int(k), float(x)) for k, x in zip(n[keep], v[keep], strict=True)]
        return combined_se(se), combined_se_error(se)
    return pool_psi6(n, m, v).sem, psi6_sem_error(n, m, v)


def state_fraction(rules: RuleSet, setting: float | None) -> float:
    """Method B's least fraction of a run's time in each state: ``setting`` where it is given (the config's
    ``analysis.min_state_fraction``), else the rule set's (the authors': none, 0; ours: 0.1)."""
    return rules.min_state_fraction if setting is None else float(setting)


def replica_intermittency(
    rules: RuleSet, defects: np.ndarray, threshold: float, min_duration: float, Dr: float, sample_dt: float
) -> tuple[int, float]:
    """(jumps, fraction of the frames liquid) of a replica's smoothed defect signal under ``rules``: the
    authors' hold (:func:`hold_intermittency`) or our deletion of short runs (``phases.intermittency``).

    threshold : the defect level [⟨|ΔN_nn|⟩]; min_duration : [1/D_r]; Dr : [1/δt]; sample_dt : [δt]"""
    if rules.debounce == "hold":
        r = hold_intermittency(defects, threshold, hold_frames(min_duration, Dr, sample_dt))
        return r.n_jumps, r.fraction_liquid
    r = intermittency(defects, sample_dt, Dr, threshold, min_duration)
    return r.n_jumps, r.fraction_liquid


def max_jumps(rules: RuleSet, samples: int, min_duration: float, Dr: float, sample_dt: float) -> tuple[int, int]:
    """(the most jumps, the most with every dwell at least min_duration long) a replica of ``samples``
    frames can hold under ``rules``'s smoothing.  Ours keeps dwells of ⌈min_duration/(D_r sample_dt)⌉
    frames at least, so both are the dwells that fit, less one."""
    if rules.debounce == "hold":
        hold = hold_frames(min_duration, Dr, sample_dt)
        return hold_max_jumps(samples, hold), hold_full_jumps(samples, hold)
    dwells = int(samples) // max(min_run_samples(min_duration, Dr, sample_dt), 1)
    return max(dwells - 1, 0), max(dwells - 1, 0)


def rule_set_words(name: str) -> str:
    """How a summary names the rule set: "the authors' rules" or "our rules"."""
    return "the authors' rules" if name == "authors" else "our rules"
