"""Standard errors of |Ψ6|, intermittency (method B), the phase labels of docs/model.md §5, where the data
cannot decide them (``undecided``) and whether a replica's production is stationary."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stats import Halves, half_means, jackknife_se

#: ⟨|Ψ6|⟩ that separates an ordered from a disordered state (the main text: "close to or below 0.5" is
#: liquid): :func:`structural_label`'s and :func:`stationarity`'s level
PSI6_ORDERED = 0.5


@dataclass
class Psi6Stats:
    """|Ψ6| statistics of one grid point (all replicas pooled).

    mean : mean of the pooled |Ψ6| time series
    sem : docs/model.md §5 estimator: std of the pooled series / √(number of samples)
    replica_spread : std of the replica means / √(number of replicas) (ddof=1; NaN for one)
    """

    mean: float
    sem: float
    replica_spread: float
    n_samples: int


def pool_psi6(n, mean, var) -> Psi6Stats:
    """Pool replicas given by their sample counts, means and (population) variances of |Ψ6|.

    The one implementation of the docs/model.md §5 standard error: the pooled series' variance is
    Σ n_r (v_r + (m_r − m)²) / Σ n_r, its standard error that over √(Σ n_r).  Replicas with
    n_r = 0 (failed ones) are left out; ``replica_spread`` is the std (ddof=1) of the replica
    means over √(replicas), NaN for fewer than two.
    """
    n = np.asarray(n, dtype=np.float64).ravel()
    m = np.asarray(mean, dtype=np.float64).ravel()
    v = np.asarray(var, dtype=np.float64).ravel()
    keep = n > 0
    n, m, v = n[keep], m[keep], v[keep]
    if not n.size:
        return Psi6Stats(np.nan, np.nan, np.nan, 0)
    total = n.sum()
    pooled_mean = float((n * m).sum() / total)
    pooled_var = float((n * (v + (m - pooled_mean) ** 2)).sum() / total)
    spread = float(m.std(ddof=1) / np.sqrt(m.size)) if m.size > 1 else np.nan
    return Psi6Stats(pooled_mean, float(np.sqrt(pooled_var / total)), spread, int(total))


def psi6_sem_error(n, mean, var) -> float:
    """Standard error of the pooled SE(|Ψ6|) of :func:`pool_psi6` itself: the replica jackknife.

    The replicas are the independent units (the samples of one replica are correlated, and an
    intermittent point's variance comes mostly from where each replica happens to be), so the pooled
    standard deviation is recomputed without each healthy replica in turn; its jackknife error,
    divided by √(all pooled samples) as the SE itself is, is returned.  NaN for fewer than two
    healthy replicas.
    """
    n = np.asarray(n, dtype=np.float64).ravel()
    m = np.asarray(mean, dtype=np.float64).ravel()
    v = np.asarray(var, dtype=np.float64).ravel()
    keep = n > 0
    n, m, v = n[keep], m[keep], v[keep]

    def pooled_std(sel: np.ndarray) -> float:
        w = n[sel]
        mu = (w * m[sel]).sum() / w.sum()
        return math.sqrt((w * (v[sel] + (m[sel] - mu) ** 2)).sum() / w.sum())

    return jackknife_se(pooled_std, n.size) / math.sqrt(n.sum()) if n.size else float("nan")


def psi6_stats(series: list[np.ndarray] | np.ndarray) -> Psi6Stats:
    """Pool the |Ψ6|(t) series of a point's replicas (list of 1-D arrays); see :func:`pool_psi6`."""
    ser = [np.asarray(s, dtype=np.float64).ravel() for s in series]
    ser = [s[np.isfinite(s)] for s in ser]
    ser = [s for s in ser if s.size]
    return pool_psi6([s.size for s in ser], [s.mean() for s in ser], [s.var() for s in ser])


def bimodality_coefficient(x: np.ndarray) -> float:
    """Sarle's b = (γ1² + 1)/(γ2 + 3(n−1)²/((n−2)(n−3))); above 5/9 ≈ 0.555 suggests bimodality."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if n < 4 or x.std() == 0:
        return np.nan
    z = (x - x.mean()) / x.std()
    g1 = (z**3).mean() * np.sqrt(n * (n - 1)) / (n - 2)
    g2 = ((n + 1) * ((z**4).mean() - 3.0) + 6.0) * (n - 1) / ((n - 2) * (n - 3))
    return float((g1**2 + 1) / (g2 + 3 * (n - 1) ** 2 / ((n - 2) * (n - 3))))


def pdf(x: np.ndarray, bins: int = 40, range_=(0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Normalised histogram of |Ψ6|: (bin centres, density)."""
    h, e = np.histogram(np.asarray(x).ravel(), bins=bins, range=range_, density=True)
    return 0.5 * (e[1:] + e[:-1]), h


@dataclass
class Intermittency:
    """Method B on one ⟨|ΔN_nn|⟩(t) series: binarised signal, jumps, time fraction liquid."""

    binary: np.ndarray
    n_jumps: int
    fraction_liquid: float


def remove_short_excursions(binary: np.ndarray, min_len: int) -> np.ndarray:
    """Delete runs shorter than ``min_len`` samples by giving them their neighbour's state.

    Runs are removed shortest first, so a short blip inside a long state vanishes
    before it can split that state; a short run at either end takes the state of
    the run next to it.  A signal that is one run stays as it is.
    """
    b = np.asarray(binary, dtype=np.int8).copy()
    if b.size == 0 or min_len <= 1:
        return b
    while True:
        edges = np.flatnonzero(np.diff(b)) + 1
        if edges.size == 0:
            return b
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [b.size]])
        lens = ends - starts
        short = np.flatnonzero(lens < min_len)
        if short.size == 0:
            return b
        k = short[np.argmin(lens[short])]
        b[starts[k] : ends[k]] = b[starts[k] - 1] if k > 0 else b[ends[k]]


def min_run_samples(min_duration: float, Dr: float, sample_dt: float) -> int:
    """Method B's shortest kept excursion [samples]: ⌈min_duration / (D_r · sample_dt)⌉, 1 at D_r = 0.

    min_duration : [1/D_r]; Dr : [1/δt]; sample_dt : time between samples [δt]
    """
    return int(np.ceil(min_duration / Dr / sample_dt)) if Dr > 0 else 1


def intermittency(
    defects: np.ndarray, sample_dt: float, Dr: float, threshold: float = 0.05, min_duration: float = 5.0
) -> Intermittency:
    """Binarise ⟨|ΔN_nn|⟩(t) at ``threshold`` (1 = liquid), delete excursions shorter than
    ``min_duration``/D_r, count the remaining jumps and the fraction of time liquid.

    Parameters
    ----------
    defects : (T,) ⟨|ΔN_nn|⟩ samples
    sample_dt : time between samples [δt]
    Dr : rotational diffusion [1/δt]
    """
    b = (np.asarray(defects) > threshold).astype(np.int8)
    b = remove_short_excursions(b, min_run_samples(min_duration, Dr, sample_dt))
    jumps = int(np.count_nonzero(np.diff(b)))
    return Intermittency(b, jumps, float(b.mean()) if b.size else np.nan)


@dataclass(frozen=True)
class Thresholds:
    """Thresholds of the phase labels (docs/model.md §5 and SM defaults).

    min_jumps : method B: a replica's cleaned defect signal is intermittent with at least this many
        jumps (2: the paper's main text, "a minimum of two jumps between the states", and SM, "at
        least two jumps in the binarized signal"; only the Fig. S8 caption says "more than two")
    min_state_fraction : … and each state (solid, liquid) at least this fraction of its time
    """

    d_eff: float = 5e-4
    psi6_sem: float = 5e-4
    defects: float = 0.05
    min_duration: float = 5.0
    min_jumps: int = 2
    min_state_fraction: float = 0.1


def dynamical_label(d_eff: float, t: Thresholds = Thresholds()) -> str:
    """'liquid' if D̄_eff > threshold, 'solid' if not, 'undefined' if D̄_eff is NaN (Pe = 0)."""
    if not np.isfinite(d_eff):
        return "undefined"
    return "liquid" if d_eff > t.d_eff else "solid"


def label_method_a(d_eff: float, psi6_sem: float, t: Thresholds = Thresholds()) -> str:
    """SL where D̄_eff and the standard error of |Ψ6| are both above their thresholds."""
    base = dynamical_label(d_eff, t)
    if base == "liquid" and np.isfinite(psi6_sem) and psi6_sem > t.psi6_sem:
        return "SL"
    return base


def replica_psi6_threshold(t: Thresholds, replicas: int) -> float:
    """The SE(|Ψ6|) threshold of method A applied to one replica's own series: ``t.psi6_sem`` × √replicas.

    The point's threshold is meant for the pooled series of its ``replicas`` replicas; one replica
    has 1/replicas of those samples, so the same fluctuations give a √replicas larger standard
    error (SE ∝ 1/√samples), and the unscaled threshold would call a replica SL √replicas too easily.
    """
    return t.psi6_sem * math.sqrt(max(int(replicas), 1))


def pool_intermittency(n_jumps, fraction_liquid, n_samples) -> tuple[int, float]:
    """A point's defect-signal summary from its healthy replicas: (jumps in all, fraction of the pooled
    time liquid, sample-weighted).  Informative columns only: method B is decided per replica
    (:func:`is_intermittent`, :func:`label_point_b`).  Replicas with no samples are left out; none
    left gives (0, NaN).
    """
    j = np.asarray(n_jumps, dtype=np.int64).ravel()
    f = np.asarray(fraction_liquid, dtype=np.float64).ravel()
    n = np.asarray(n_samples, dtype=np.float64).ravel()
    keep = n > 0
    if not keep.any():
        return 0, float("nan")
    return int(j[keep].sum()), float((n[keep] * f[keep]).sum() / n[keep].sum())


def is_intermittent(n_jumps: int, fraction_liquid: float, t: Thresholds = Thresholds()) -> bool:
    """Whether one replica's cleaned defect signal is intermittent (the paper's rule, applied to that
    time series alone): at least ``min_jumps`` jumps and each state at least ``min_state_fraction`` of
    its time, min(f, 1 − f) ≥ min_state_fraction."""
    f, m = float(fraction_liquid), t.min_state_fraction
    # m ≤ f ≤ 1 − m rather than min(f, 1 − f) ≥ m: symmetric in floating point
    return bool(n_jumps >= t.min_jumps and np.isfinite(f) and m <= f <= 1.0 - m)


def label_method_b(
    d_eff: float, n_jumps: int, t: Thresholds = Thresholds(), fraction_liquid: float | None = None
) -> str:
    """Method B of one replica: SL (intermittent) where its D_eff > threshold and its own cleaned defect
    signal is intermittent (:func:`is_intermittent`).  ``fraction_liquid=None`` skips the
    state-fraction condition (the jump count alone decides); the sweep always passes it.
    """
    base = dynamical_label(d_eff, t)
    if base != "liquid" or n_jumps < t.min_jumps:
        return base
    if fraction_liquid is not None and not is_intermittent(n_jumps, fraction_liquid, t):
        return base
    return "SL"


def label_point_b(d_eff: float, n_intermittent: int, n_replicas: int, t: Thresholds = Thresholds()) -> str:
    """Method B of a point: SL where D̄_eff > threshold and most of its healthy replicas (more than
    half of ``n_replicas``) are intermittent each on its own; else the dynamical label.

    Pooling the replicas' jumps instead would call three replicas that each melt once and never
    return SL, and miss one truly intermittent replica beside quiet ones.
    """
    base = dynamical_label(d_eff, t)
    if base == "liquid" and n_replicas > 0 and 2 * n_intermittent > n_replicas:
        return "SL"
    return base


def structural_label(psi6_mean: float, threshold: float = PSI6_ORDERED) -> str:
    """Fallback label at Pe = 0 where D̄_eff is undefined: ordered if ⟨|Ψ6|⟩ > threshold."""
    if not np.isfinite(psi6_mean):
        return "undefined"
    return "solid" if psi6_mean > threshold else "liquid"


# ------------------------------------------------------------------ where the data cannot decide
#: standard errors between a value and its threshold for the label to count as decided
UNDECIDED_SE = 2.0


@dataclass(frozen=True)
class Undecided:
    """Which threshold comparison of a point's labels its data cannot decide (:func:`undecided`).

    d_eff : D̄_eff lies within ``k`` replica standard errors of its threshold (or has no error: one
        replica); every label (dynamical, A, B) rests on that comparison
    psi6_sem : SE(|Ψ6|) lies within ``k`` of its own standard errors of its threshold (or has none)
        where D̄_eff is not clearly below its threshold; method A's SL-or-liquid rests on it
    """

    d_eff: bool
    psi6_sem: bool

    @property
    def any(self) -> bool:
        return self.d_eff or self.psi6_sem

    def method(self, label_col: str) -> bool:
        """Whether the label of ``label_col`` ('label_dynamical', 'label_A', 'label_B') is undecided."""
        return self.any if label_col == "label_A" else self.d_eff


def undecided(
    d_eff: float,
    d_eff_se: float,
    psi6_sem: float,
    psi6_sem_se: float,
    t: Thresholds = Thresholds(),
    k: float = UNDECIDED_SE,
) -> Undecided:
    """Whether a point's labels rest on a threshold comparison its data cannot decide.

    D̄_eff is undecided when |D̄_eff − threshold| ≤ k · SE(D̄_eff) (the standard error of the replicas'
    D_eff); SE(|Ψ6|) when |SE − threshold| ≤ k · SE(SE) (:func:`psi6_sem_error`), but only where
    D̄_eff is not clearly solid (D̄_eff + k · SE > threshold): below, every label is solid whatever
    the |Ψ6| fluctuations.  A missing error (one healthy replica) decides nothing.  At Pe = 0
    (D̄_eff NaN) no threshold decides the label (it is structural): never undecided.
    """
    if not np.isfinite(d_eff):
        return Undecided(False, False)

    def close(x: float, se: float, level: float) -> bool:
        return not (np.isfinite(se) and abs(x - level) > k * se)

    d = close(d_eff, d_eff_se, t.d_eff)
    not_solid = not (np.isfinite(d_eff_se) and d_eff + k * d_eff_se <= t.d_eff)
    sem = bool(not_solid and np.isfinite(psi6_sem) and close(psi6_sem, psi6_sem_se, t.psi6_sem))
    return Undecided(bool(d), sem)


# ------------------------------------------------------------------ equilibration
#: standard errors between the halves' means for a change of phase to count (:func:`stationarity`).  Not
#: 2: the halves' errors come from correlation times measured on a few of them each, which underestimates
#: them; on stationary AR(1) series whose mean sits on the level, |z| > 3 (and opposite sides) flags 4 % of
#: 200-sample series with τ_int = 9, 11 % with τ_int = 19 and 3 % of 2000-sample ones with τ_int = 39
#: (|z| > 2: 16 %, 27 % and 13 %)
STATIONARY_Z = 3.0


@dataclass(frozen=True)
class Stationarity:
    """First and second half of one replica's production (:func:`stationarity`)."""

    psi6: Halves
    defects: Halves
    stationary: bool


def stationarity(
    psi6: np.ndarray,
    defects: np.ndarray,
    t: Thresholds = Thresholds(),
    psi6_level: float = PSI6_ORDERED,
    z: float = STATIONARY_Z,
) -> Stationarity:
    """Whether one replica's production is stationary, from its first and second half.

    A replica is *not* stationary when |Ψ6| or ⟨|ΔN_nn|⟩ changes phase between the halves: the two
    half means lie on opposite sides of the observable's solid–liquid level (|Ψ6| at ``psi6_level``,
    the defect fraction at method B's ``t.defects``) and differ by more than ``z`` standard errors,
    each half's error from its own correlation time (:func:`warp_pf.analysis.stats.half_means`).  A
    replica that starts solid and melts for good (a transient, not intermittency) is caught; a drift
    within one phase, or noise about a level, is not: only a change of phase changes a label.  A
    replica switching back and forth many times has similar halves and passes; one that switches once
    or twice in the run is flagged — over this run it cannot be told from a transient.
    """
    hp, hd = half_means(psi6), half_means(defects)

    def changed(h: Halves, level: float) -> bool:
        sides = (h.first > level) != (h.second > level)
        return bool(np.isfinite(h.z) and sides and abs(h.z) > z)

    return Stationarity(hp, hd, not (changed(hp, psi6_level) or changed(hd, t.defects)))
