"""Whether a run can decide its labels, and the reason where it cannot (docs/model.md §5, "Undecided").

A label compares numbers with thresholds; the comparison means what the paper means only where the run
measures what the threshold was set for:

* **D̄_eff** is the limit MSD(t)/(4 D0 t) of long times.  Its fit window measures that limit only where the
  MSD has reached an asymptotic regime there.  :func:`msd_exponent` gives the logarithmic slope α of the
  MSD over the window, :func:`decide_d_eff` whether the window's verdict stands: a diffusive window
  (|α − 1| ≤ :data:`ALPHA_DIFFUSIVE` − 1) decides either way; a caged or sub-diffusive one (α below the
  band) decides *solid* only, since its MSD bends down and the slope it gives only falls later, while a
  liquid verdict there may be a cage the cells have not yet left (or a crystal's slow wander); a
  super-diffusive one (α above the band) decides *liquid* only and only once the window starts past the
  persistence time 1/D_r (:data:`PERSISTENCE_DRT`): before it self-propelled cells move ballistically
  whether or not they are caged, after it a caged cell no longer does, and the slope of a persistent walk
  rises to its limit from below.
* **SE(|Ψ6|)** compares the size of |Ψ6|'s fluctuations with a threshold; it says so only where the series
  holds enough independent samples for its standard deviation to be measured.  :func:`effective_samples`
  measures the integrated autocorrelation time τ_int on the series themselves
  (:func:`warp_pf.analysis.stats.correlation_time`); :func:`decide_psi6_sem` asks each series to span at
  least :data:`MIN_CORRELATION_TIMES` of it.

The bounds are chosen from this project's committed runs (docs/model.md §5 gives the numbers).  Each
decision carries its reason, worded for a reader of points.csv; :func:`join_reasons` puts several in one
``why_undecided`` cell.  Pure NumPy; the rule set (authors' or ours, :mod:`warp_pf.analysis.rules`) does
not enter: the same MSD and the same series are judged under either.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .stats import correlation_time

#: α of a diffusive window: [lo, hi].  lo: above the largest α a crystal shows over its window in the
#: committed runs (0.82, the defect-free N = 900 crystal at (0.1, 2.05); 0.83 at (2.0, 0.6), N = 36) and
#: at or below the smallest of a stationary liquid's point (0.91 at (0.1, 3.0), N = 36); hi: as far above
#: 1 (a replica's α scatters by ≈ 0.1 about its point's, (2.0, 2.0)), and below the sub-cage motion of a
#: crystal before 1/D_r (1.35 and 1.53 at N = 16, (0.1, 2.0), D_r t ∈ [0.1, 0.3]); docs/model.md §5
ALPHA_DIFFUSIVE = (0.9, 1.1)
#: D_r t the fit window must start at for a super-diffusive window to decide a liquid: the persistence time
PERSISTENCE_DRT = 1.0
#: correlation times (length/τ_int, measured) each |Ψ6| series must span for its standard error to be compared
#: with a threshold
MIN_CORRELATION_TIMES = 20.0


@dataclass(frozen=True)
class Decision:
    """Whether a comparison is decided; ``reason`` says why not ("" where it is)."""

    decided: bool
    reason: str = ""


DECIDED = Decision(True)


def _g(x: float) -> str:
    """A number as a reason prints it: 2 significant digits (3 for an integer part of 3 digits or more)."""
    return f"{x:.2g}" if abs(x) < 100 else f"{x:.0f}"


# ------------------------------------------------------------------ the MSD's exponent over the fit window
@dataclass(frozen=True)
class MsdBlocks:
    """The MSD over the first and the last third of the fit window's lags: their mean MSD [δx²] and their
    mean lag [the window's unit].  Means over replicas are a point's (:func:`pooled_exponent`)."""

    early: float
    late: float
    t_early: float
    t_late: float


def msd_blocks(msd: np.ndarray, lag_time: np.ndarray, window: tuple[float, float]) -> MsdBlocks:
    """:class:`MsdBlocks` of one MSD curve; NaN where the window holds fewer than 3 lags.

    msd : (S,) MSD(t) [δx²]; lag_time : (S,) lags [any unit]; window : (a, b) in the unit of ``lag_time``
    """
    m = np.asarray(msd, dtype=np.float64).ravel()
    t = np.asarray(lag_time, dtype=np.float64).ravel()
    sel = np.flatnonzero((t >= window[0]) & (t <= window[1]))
    k = sel.size // 3
    if k < 1:
        return MsdBlocks(np.nan, np.nan, np.nan, np.nan)
    first, last = sel[:k], sel[-k:]
    return MsdBlocks(float(m[first].mean()), float(m[last].mean()), float(t[first].mean()), float(t[last].mean()))


def block_exponent(b: MsdBlocks) -> float:
    """α = ln(MSD_late / MSD_early) / ln(t_late / t_early); NaN where either MSD is not positive (an MSD
    that does not grow at all has no exponent: :func:`decide_d_eff` reads NaN as caged)."""
    if not (b.early > 0 and b.late > 0 and b.t_early > 0 and b.t_late > b.t_early):
        return float("nan")
    return float(math.log(b.late / b.early) / math.log(b.t_late / b.t_early))


def msd_exponent(msd: np.ndarray, lag_time: np.ndarray, window: tuple[float, float]) -> float:
    """α = d ln MSD / d ln t over the fit window, from the mean MSD of its first and last third of lags
    (:func:`msd_blocks`, :func:`block_exponent`): 2 ballistic, 1 diffusive, 0 caged; exact for a power
    law.  Thirds, not a least-squares fit of ln MSD: a point's α is then that of its replicas' mean MSD
    (the curve its D̄_eff is the slope of) from the replicas' blocks alone (:func:`pooled_exponent`).
    On the committed runs the two estimates differ by 0.05 at most."""
    return block_exponent(msd_blocks(msd, lag_time, window))


def pooled_exponent(early, late, t_early: float, t_late: float) -> float:
    """α of the replicas' mean MSD from their :class:`MsdBlocks` (the lags are the same for all)."""
    e = np.asarray(early, dtype=np.float64).ravel()
    la = np.asarray(late, dtype=np.float64).ravel()
    keep = np.isfinite(e) & np.isfinite(la)
    if not keep.any():
        return float("nan")
    return block_exponent(MsdBlocks(float(e[keep].mean()), float(la[keep].mean()), float(t_early), float(t_late)))


def msd_regime(alpha: float, band: tuple[float, float] = ALPHA_DIFFUSIVE) -> str:
    """'sub-diffusive' (α below the band; NaN, an MSD that does not grow, counts), 'diffusive' or
    'super-diffusive'."""
    lo, hi = band
    if not np.isfinite(alpha) or alpha < lo:
        return "sub-diffusive"
    return "diffusive" if alpha <= hi else "super-diffusive"


def decide_d_eff(
    label: str,
    alpha: float,
    window_drt: tuple[float, float],
    band: tuple[float, float] = ALPHA_DIFFUSIVE,
    persistence_drt: float = PERSISTENCE_DRT,
) -> Decision:
    """Whether D̄_eff's verdict ``label`` ('solid' or 'liquid') over the fit window stands (module docstring).

    label : the dynamical label the window gives ('undefined', 'failed' and any other label are decided:
        no threshold is compared there)
    alpha : :func:`msd_exponent` over the window
    window_drt : the fit window in D_r t
    """
    if label not in ("solid", "liquid"):
        return DECIDED
    regime = msd_regime(alpha, band)
    a, b = window_drt
    where = f"over D_r t [{_g(a)}, {_g(b)}]"
    shown = "α undefined (the MSD does not grow)" if not np.isfinite(alpha) else f"α = {alpha:.2f}"
    if regime == "diffusive":
        return DECIDED
    if regime == "sub-diffusive":
        if label == "solid":
            return DECIDED
        return Decision(
            False,
            f"MSD sub-diffusive {where} ({shown} < {band[0]:g}): D̄_eff above its threshold there may be "
            "cells not yet settled in their cages — the run is too short to tell",
        )
    # super-diffusive
    if label == "liquid" and a >= persistence_drt:
        return DECIDED
    if a < persistence_drt:
        return Decision(
            False,
            f"MSD not asymptotic {where} ({shown} > {band[1]:g}): the window starts before the persistence "
            f"time (D_r t = {persistence_drt:g}), where caged and free cells both move ballistically — the run "
            "is too short",
        )
    return Decision(
        False,
        f"MSD super-diffusive {where} ({shown} > {band[1]:g}): D̄_eff below its threshold there may still "
        "rise — the run is too short",
    )


def window_reaches_asymptote(window_drt: tuple[float, float], persistence_drt: float = PERSISTENCE_DRT) -> bool:
    """Whether the fit window starts past the persistence time (the dry run's question: can a liquid
    that is still super-diffusive over the window be decided at all?)."""
    return window_drt[0] >= persistence_drt


# ------------------------------------------------------------------ independent samples of a series
@dataclass(frozen=True)
class Samples:
    """The correlation of one point's (or one replica's) |Ψ6| series.

    n : samples in all; length : samples of each series (the shortest where they differ); tau : τ_int
    [samples], the mean of the series' own; spans : length / tau, the correlation times one series spans;
    effective : n / tau, the independent samples of all of them
    """

    n: int
    length: int
    tau: float
    spans: float
    effective: float


def pooled_samples(n, tau) -> Samples:
    """:class:`Samples` of a point from its replicas' sample counts and τ_int (replicas with no sample left
    out): τ_int their mean, ``spans`` the shortest series over it."""
    n = np.asarray(n, dtype=np.float64).ravel()
    tau = np.asarray(tau, dtype=np.float64).ravel()
    keep = (n > 0) & np.isfinite(tau)
    if not keep.any():
        return Samples(0, 0, float("nan"), 0.0, 0.0)
    t = float(tau[keep].mean())
    length = int(n[keep].min())
    return Samples(int(n[keep].sum()), length, t, length / t, float(n[keep].sum()) / t)


def effective_samples(series: Iterable[np.ndarray]) -> Samples:
    """τ_int of each of a point's replicas' series, and what the series span of their mean.

    τ_int is Sokal's window estimate (:func:`warp_pf.analysis.stats.correlation_time`) on each series; a
    point's is the mean over its replicas (:func:`pooled_samples`), which narrows the scatter but not the
    bias: the window cannot reach past the series, so series of a few correlation times read a τ_int that
    is too short.  On three AR(1) replicas of k true correlation times each, length/τ_int reads ≈ 13 for
    k = 2, 21 for k = 10 and 29 for k = 20 (docs/model.md §5).  The rule (:func:`decide_psi6_sem`) is
    therefore on ``spans``, the correlation times each series spans, not on the independent samples of
    all of them: two replicas of 2 τ each read ≈ 25 of those.  Series with no finite sample are left out.
    """
    n, tau = [], []
    for s in series:
        x = np.asarray(s, dtype=np.float64).ravel()
        x = x[np.isfinite(x)]
        if x.size:
            n.append(x.size)
            tau.append(correlation_time(x))
    return pooled_samples(n, tau)


def decide_psi6_sem(
    samples: Samples, minimum: float = MIN_CORRELATION_TIMES, sample_drt: float | None = None
) -> Decision:
    """Whether SE(|Ψ6|) can be compared with its threshold: each series spans at least ``minimum`` of its
    measured correlation times (:func:`effective_samples`).

    sample_drt : D_r t between samples, to state the correlation time in units of 1/D_r as well
    """
    if samples.n == 0 or samples.spans >= minimum:
        return DECIDED  # no samples (a failed point): nothing is compared
    unit = f" = D_r t {_g(samples.tau * sample_drt)}" if sample_drt else ""
    return Decision(
        False,
        f"|Ψ6|(t) spans {_g(samples.spans)} correlation times ({samples.length} samples a series, τ_int ≈ "
        f"{_g(samples.tau)} samples{unit}, measured, {minimum:g} needed): SE(|Ψ6|) cannot be compared with "
        "its threshold — the run is too short",
    )


def expected_effective_samples(production_drt: float, replicas: int, tau_drt: float = 1.0) -> float:
    """Independent |Ψ6| samples a run will likely hold, before it runs (the dry run's estimate): its
    replicas' production over τ_int, R · D_r t / (D_r τ_int).  τ_int ≈ 1/D_r is what the committed runs
    measure (0.16–1.1/D_r on series of D_r t = 4–25, the longest reading 1.1; docs/model.md §5)."""
    return float(replicas) * float(production_drt) / float(tau_drt)


# ------------------------------------------------------------------ method B's reach
def decide_method_b(label: str, max_jumps: int, min_jumps: int) -> Decision:
    """Whether method B's verdict between liquid and SL can be made: where D̄_eff says liquid, a replica's
    smoothed signal must be able to hold ``min_jumps`` jumps at all (``max_jumps``, from the run's length:
    :func:`warp_pf.analysis.rules.hold_max_jumps`, or one less than the dwells our smoothing leaves).  A
    solid is decided whatever the signal (SL needs D̄_eff above its threshold)."""
    if label != "liquid" or max_jumps >= min_jumps:
        return DECIDED
    return Decision(
        False,
        f"cannot return SL in this run: a replica's smoothed defect signal holds at most {max_jumps} "
        f"jump(s), {min_jumps} needed — the run is too short",
    )


# ------------------------------------------------------------------ putting reasons together
def join_reasons(decisions: Iterable[Decision]) -> str:
    """The reasons of the undecided comparisons, in order, each once, joined by '; ' ("" if all decided)."""
    out: list[str] = []
    for d in decisions:
        if not d.decided and d.reason and d.reason not in out:
            out.append(d.reason)
    return "; ".join(out)


def label_or_undecided(label: str, *decisions: Decision) -> str:
    """``label`` where every comparison it rests on is decided, else 'undecided'."""
    return label if all(d.decided for d in decisions) else "undecided"


def close_to_threshold_reasons(d_eff: bool, psi6_sem: bool, n_ok: int, k: float) -> list[Decision]:
    """The reasons of :func:`warp_pf.analysis.phases.undecided`'s flags (a value within ``k`` of its
    standard errors of its threshold, or without an error where one healthy replica gives none)."""
    one = n_ok < 2
    out = []
    if d_eff:
        why = "one healthy replica gives D̄_eff no error" if one else f"D̄_eff lies within {k:g} s.e. of its threshold"
        out.append(Decision(False, why))
    if psi6_sem:
        why = (
            "one healthy replica gives SE(|Ψ6|) no error"
            if one
            else f"SE(|Ψ6|) lies within {k:g} of its s.e. of its threshold"
        )
        out.append(Decision(False, why))
    return out


# ------------------------------------------------------------------ before the run: what it can decide
@dataclass(frozen=True)
class Foresight:
    """What a run of a config can decide, from the config alone (the dry run's lines).

    lines : statements, one a line; warnings : where labels will likely be undecided (also in ``lines``)
    """

    lines: tuple[str, ...]
    warnings: tuple[str, ...]


def foresee(
    window_drt: tuple[float, float],
    production_drt: float,
    samples: int,
    replicas: int,
    method_b_frames: int,
    method_b_max_jumps: int,
    method_b_full_jumps: int,
    min_jumps: int,
    rule_set: str,
    persistence_drt: float = PERSISTENCE_DRT,
    minimum: float = MIN_CORRELATION_TIMES,
    tau_drt: float = 1.0,
) -> Foresight:
    """The dry run's account of what a run can decide (module docstring), from numbers of its config.

    window_drt : the D̄_eff fit window in D_r t; production_drt : D_r t of production; samples : |Ψ6| and
    defect samples a replica; replicas : replicas a point; method_b_frames : the shortest dwell method B
    keeps [samples]; method_b_max_jumps : the most jumps a replica's smoothed signal can hold;
    method_b_full_jumps : … with every dwell at least ``method_b_frames`` long (the same as the most under
    our rules; fewer under the authors', whose cut look-ahead lets a short first or last excursion stand);
    tau_drt : the |Ψ6| correlation time assumed [1/D_r] (the committed runs measure ≈ 1)
    """
    a, b = window_drt
    lines, warn = [], []
    lines.append(f"D̄_eff: fit window D_r t [{_g(a)}, {_g(b)}] of D_r t {_g(production_drt)} of production")
    if a < persistence_drt:
        warn.append(
            f"the D̄_eff fit window starts at D_r t = {_g(a)}, before the persistence time 1/D_r: labels will "
            "likely be undecided (a window there sees ballistic motion, caged or not; run D_r t ≥ "
            f"{_g(4 * persistence_drt)} of production for a window past it)"
        )
    spans = production_drt / tau_drt
    lines.append(
        f"|Ψ6|: {samples} samples a replica, × {replicas} replicas; at τ_int ≈ {_g(tau_drt)}/D_r a series spans "
        f"≈ {_g(spans)} correlation times ({minimum:g} needed to compare SE(|Ψ6|) with its threshold)"
    )
    if spans < minimum:
        warn.append(
            f"|Ψ6| series will span ≈ {_g(spans)} correlation times (< {minimum:g}): method A's SL-or-liquid will "
            f"likely be undecided (run D_r t ≥ {_g(minimum * tau_drt)} of production)"
        )
    if rule_set == "authors":
        how = f"the authors' hold: a new state stands once it lasts {method_b_frames} samples"
    else:
        how = f"our smoothing: runs shorter than {method_b_frames} samples deleted"
    lines.append(
        f"method B ({how}): a replica holds at most {method_b_max_jumps} jump(s), {method_b_full_jumps} with every "
        f"dwell that long; SL needs {min_jumps}"
    )
    if method_b_max_jumps < min_jumps:
        warn.append(f"method B cannot return SL in this run: a replica holds at most {method_b_max_jumps} jump(s)")
    elif method_b_full_jumps < min_jumps:
        warn.append(
            f"method B can return SL only through a short first or last excursion ({method_b_full_jumps} jump(s) "
            "with full dwells)"
        )
    return Foresight(tuple(lines + [f"warning: {w}" for w in warn]), tuple(warn))
