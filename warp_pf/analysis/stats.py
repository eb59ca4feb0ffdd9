"""Error bars and tests that respect the correlations of a simulation's samples.

* :func:`correlation_time`: the integrated autocorrelation time of a series (Sokal's window);
* :func:`half_means`: the first and second half of a production series and how many standard
  errors apart their means are (an equilibration check, docs/model.md §5);
* :func:`jackknife_se`: the replica jackknife of a statistic of pooled replicas;
* :func:`class_ks`: two-sample Kolmogorov–Smirnov distances between classes of per-cell samples
  (the SM's KS table), with p-values from a randomisation null that keeps every cell's time track
  whole — the class tracks moved among the cells by a symmetry of the lattice
  (:class:`LatticeSymmetry`, which keeps their spatial arrangement) or by any permutation — and
  with bootstrap confidence intervals of D from resampled cell tracks.

Pure NumPy: the sweep's tables (:mod:`warp_pf.tables`) and the structure table use them alike.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import isqrt

import numpy as np
from scipy import stats


def correlation_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time τ_int = 1 + 2 Σ_t ρ(t) [samples] of a (T,) or (T, N) series.

    The autocorrelation ρ is summed over the N columns before normalising, and the sum over
    lags stops at Sokal's self-consistent window (first m ≥ 5 τ).  Each column's own mean is
    removed first, so a static offset between columns does not count as correlation (a test
    across columns must account for it otherwise: :func:`class_ks`).  Returns at least 1.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    scale = float(np.abs(x).max()) if x.size else 0.0
    x = x - x.mean(axis=0)
    T = x.shape[0]
    # a constant column leaves only the rounding of its mean, which is perfectly "correlated"
    if T < 4 or np.all(np.abs(x) <= 8 * np.finfo(np.float64).eps * scale):
        return 1.0
    nfft = 1 << int(np.ceil(np.log2(2 * T)))
    f = np.fft.rfft(x, n=nfft, axis=0)
    ac = np.fft.irfft(f * np.conj(f), n=nfft, axis=0)[:T].sum(axis=1)
    ac = ac / ac[0]
    tau = 1.0
    for m in range(1, T):
        tau = 1.0 + 2.0 * ac[1 : m + 1].sum()
        if m >= 5 * tau:
            break
    return max(float(tau), 1.0)


@dataclass(frozen=True)
class Halves:
    """Means of the first and second half of a series and their difference in standard errors.

    z : (second − first) / √(SE1² + SE2²), each half's standard error √(var · τ_int / n) from its
        own variance and correlation time (:func:`correlation_time`), so a step between the halves
        does not widen the error of either; 0 where both halves are constant and equal, ±inf where
        they are constant and differ, NaN for fewer than 8 samples
    """

    first: float
    second: float
    z: float


def half_means(x: np.ndarray) -> Halves:
    """:class:`Halves` of a (T,) series; an odd T leaves its middle sample out."""
    x = np.asarray(x, dtype=np.float64).ravel()
    h = x.size // 2
    if h < 4:
        return Halves(np.nan, np.nan, np.nan)
    a, b = x[:h], x[x.size - h :]
    var = sum(s.var() * correlation_time(s) / h for s in (a, b))
    diff = b.mean() - a.mean()
    if var > 0:
        z = diff / np.sqrt(var)
    else:
        z = 0.0 if diff == 0 else np.copysign(np.inf, diff)
    return Halves(float(a.mean()), float(b.mean()), float(z))


def jackknife_se(stat: Callable[[np.ndarray], float], n: int) -> float:
    """Jackknife standard error of ``stat`` over ``n`` independent units (replicas).

    ``stat(keep)`` evaluates the statistic on the units where the boolean mask ``keep`` (n,) is True.
    √((n − 1)/n Σ_r (θ_(r) − θ̄)²) with θ_(r) the statistic without unit r; NaN for n < 2.
    """
    if n < 2:
        return float("nan")
    keep = np.ones(n, dtype=bool)
    loo = []
    for r in range(n):
        keep[r] = False
        loo.append(stat(keep))
        keep[r] = True
    loo = np.asarray(loo, dtype=np.float64)
    return float(np.sqrt((n - 1) / n * ((loo - loo.mean()) ** 2).sum()))


# ------------------------------------------------------------------ KS tests of per-cell samples
@dataclass(frozen=True)
class LatticeSymmetry:
    """The symmetries of the simulator's ``n × n`` triangular lattice on its periodic box, as
    permutations of the cells.

    Cell ``i = r n + k`` starts at column ``k`` of row ``r`` of :func:`warp_pf.geometry.triangular_lattice`
    (odd rows shifted by half a spacing).  The isometries of the torus that map this set of sites
    onto itself are the lattice translations — any whole number of columns, and, for even ``n`` (an
    odd ``n`` leaves a seam where two unshifted rows meet), any number of rows, each row moving by
    half a spacing — composed with the four reflections of the rectangle (x ↦ −x, y ↦ −y, both):
    ``4 n²`` elements for even ``n``, ``4 n`` for odd.  (A 60° rotation maps the triangular lattice
    onto itself but not the rectangular box, so it is no symmetry of the periodic system.)

    Where every cell starts on its site and the dynamics are translation and reflection invariant
    (the model's are; the seeded jitter and the angles are drawn independently per cell), the joint
    law of all cells' tracks is unchanged when the cells are relabelled by one of these
    permutations: the basis of the KS null of :func:`class_ks`.  A site moved by a translation that
    is not a whole number of grid sites (rows are Ly/n apart) is rounded by the grid, so on the
    grid the symmetry holds to a sub-δx shift of the initial centres, which the dynamics forget.
    """

    n: int

    def __post_init__(self):
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"LatticeSymmetry: n = {self.n!r} must be a positive integer")

    @classmethod
    def for_cells(cls, cells: int) -> LatticeSymmetry:
        """The symmetry of the simulator's lattice of ``cells`` = n² cells; ``ValueError`` otherwise."""
        n = isqrt(int(cells))
        if n * n != cells or n < 1:
            raise ValueError(
                f"{cells} cells are not the n × n lattice the simulator starts from: its symmetries are unknown "
                "(the exchangeable-cells null, null='tracks', needs no lattice)"
            )
        return cls(n)

    @property
    def cells(self) -> int:
        return self.n * self.n

    @property
    def translations(self) -> int:
        """Lattice translations of the periodic box: n² for even n, n (columns only) for odd."""
        return self.n * self.n if self.n % 2 == 0 else self.n

    @property
    def order(self) -> int:
        """Elements of the group (translations × the rectangle's four reflections)."""
        return 4 * self.translations

    def element(self, index: np.ndarray) -> np.ndarray:
        """(M, N) permutations g of the cells for element numbers ``index`` (M,) in [0, order): cell i's
        site is mapped to cell g[i]'s.  Element ``4 t + m`` is reflection ``m`` (bit 0: x ↦ −x, bit 1:
        y ↦ −y) followed by translation ``t`` (t mod n columns, t // n rows); element 0 is the identity."""
        n = self.n
        idx = np.asarray(index, dtype=np.int64).reshape(-1, 1)
        m, t = idx % 4, idx // 4
        a, b = t % n, t // n
        cell = np.arange(n * n, dtype=np.int64)[None, :]
        r, k = cell // n, cell % n
        # x ↦ −x about a site of an even row: u = k + (r % 2)/2 ↦ −u, so an odd row's k ↦ −k − 1
        k = np.where(m & 1, (-k - r % 2) % n, k)
        # y ↦ −y keeping every row's parity (its half-spacing shift): r ↦ −r (even n), n − 1 − r (odd n)
        r = np.where(m & 2, (-r) % n if n % 2 == 0 else n - 1 - r, r)
        # b rows up moves x by b/2 spacings: the column changes by (r % 2 + b − (r + b) % 2)/2
        k = (k + a + (r % 2 + b - (r + b) % 2) // 2) % n
        r = (r + b) % n
        return r * n + k

    def draw(self, rng: np.random.Generator, M: int) -> np.ndarray:
        """(M, N) elements drawn uniformly (with replacement) from the group."""
        return self.element(rng.integers(0, self.order, M))


@dataclass(frozen=True)
class ClassKS:
    """Two-sample KS comparison of two classes of per-cell samples.

    statistic : D, the largest distance between the two empirical distributions
    pvalue : randomisation p-value, (1 + #{D_perm ≥ D}) / (1 + permutations); never below
        1/(1 + permutations), nor (with a :class:`LatticeSymmetry`) much below 1/order^replicas, as
        the identity is drawn as often as any other element
    ci : (low, high) percentile bootstrap interval of D over resampled cell tracks (``level``)
    n1, n2 : samples in each class (cell × frame)
    pvalue_iid : what ``scipy.stats.ks_2samp`` would say if every sample were independent (it is not:
        kept for comparison only)
    permutations : the permutations (draws of the null) behind ``pvalue``
    null_median : median D of the permutations: the distance that sampling noise alone gives samples
        this correlated (D is never 0 in a finite sample; an observed D near this floor says nothing)
    """

    statistic: float
    pvalue: float
    ci: tuple[float, float]
    n1: int
    n2: int
    pvalue_iid: float
    permutations: int
    null_median: float


def _cdfs(weights: np.ndarray, classes: np.ndarray, codes: list, ends: np.ndarray) -> dict:
    """Per class code (None: every sample) the weighted empirical distribution function of the sorted
    samples at the ends of their runs of equal values, (M, n_ends); NaN rows where a class is empty.

    weights : (M, n) or (1, n) sample weights (1, or bootstrap counts); classes : (M, n) or (1, n)
    """
    out = {}
    for k in codes:
        w = weights if k is None else weights * (classes == k)
        cum = np.cumsum(w, axis=1, dtype=np.float64)
        total = cum[:, -1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[k] = np.where(total > 0, cum[:, ends] / total, np.nan)
    return out


def _distance(cdf: dict, a, b) -> np.ndarray:
    """(M,) KS distance D between classes a and b from :func:`_cdfs` (NaN where either is empty)."""
    return np.abs(cdf[a] - cdf[b]).max(axis=1)


def class_ks(
    values: np.ndarray,
    classes: np.ndarray,
    pairs: Sequence[tuple[str, int | None, int]],
    groups: np.ndarray | None = None,
    permutations: int = 999,
    boot: int = 500,
    level: float = 0.95,
    block: int | None = None,
    seed: int = 0,
    symmetry: LatticeSymmetry | None = None,
) -> dict[str, ClassKS]:
    """KS distances between classes of per-cell samples, with a null that respects their correlations.

    Samples of one cell at successive frames are correlated, a cell may keep a static offset
    of its value for the whole run, and a defect may live for many frames: a test that treats
    every (cell, frame) as independent rejects a true null far too often.  So the p-value counts
    the relabellings of whole class tracks among the cells of a replica (one per replica, or per
    ``block`` consecutive frames of it) whose D is at least the observed one; each frame keeps its
    number of cells per class, and the time structure of both the values and the classes is kept.
    The relabellings are a group G of permutations of the cells, and the test is exact (its
    rejection rate at p ≤ α is at most α) for the null hypothesis "the class tracks are
    independent of the value tracks, and their joint law is unchanged by every element of G":

    * ``symmetry = None``: G is every permutation, so the cells must be exchangeable.  Cells of a
      tissue are not: a value correlated between neighbours and defects in compact clusters make
      the observed D far noisier than that of the scattered classes a permutation gives, and the
      test rejects a true null too often (docs/model.md §5, KS tests; ``python -m analysis.ks_null``);
    * a :class:`LatticeSymmetry`: G is the lattice's translations and reflections on the periodic
      box, which keep the spatial arrangement of the classes (a cluster stays a cluster, a 5–7 pair
      a pair) and move it as a whole relative to the values.  Its null needs only the symmetry of
      the initial lattice and of the dynamics, which the model has.

    Permuting within every frame instead (``block = 1``) would spread a persistent defect's samples
    over many cells and is valid only for classes that forget faster than a frame.

    The confidence interval of D resamples the cells of each replica with replacement, each
    with its whole track of values and classes (the correlations a cell carries stay inside its
    track).

    Parameters
    ----------
    values : (F, N) per-cell samples (frames × cells); NaN samples are left out of every class
    classes : (F, N) integer class of each sample
    pairs : (name, first, second) to compare; ``first = None`` is every sample of the frame
        (any class)
    groups : (F,) replica of each frame; the cells of different replicas are different cells
        (default: one replica)
    permutations : permutations of the class tracks for the p-values (0: none, p = NaN)
    boot : bootstrap resamples for the interval of D (0: none, NaN)
    level : confidence level of the interval
    block : frames per permutation block (default: the replica's whole run)
    seed : seed of the permutations and the resampling
    symmetry : the group the null draws from (cells in the order of its lattice); None: every
        permutation of the N cells

    Returns
    -------
    {name: :class:`ClassKS`}
    """
    v = np.asarray(values, dtype=np.float64)
    c = np.asarray(classes)
    F, N = v.shape
    if symmetry is not None and symmetry.cells != N:
        raise ValueError(f"class_ks: a symmetry of {symmetry.cells} cells for samples of {N} cells")
    g = np.zeros(F, dtype=np.int64) if groups is None else np.asarray(groups)
    ok = np.isfinite(v)
    order = np.argsort(v[ok], kind="stable")
    sv = v[ok][order]
    ends = np.ones(sv.size, dtype=bool)
    ends[:-1] = sv[1:] != sv[:-1]
    rng = np.random.default_rng(seed)
    keep = ok.ravel()
    blocks = []
    for r in np.unique(g):
        frames = np.flatnonzero(g == r)
        step = frames.size if block is None else max(int(block), 1)
        blocks += [frames[k : k + step] for k in range(0, frames.size, step)]

    # the frame and cell of every kept sample in sorted order, and the permutation block of its frame
    frame_s, cell_s = np.divmod(np.flatnonzero(keep)[order], N)
    block_of = np.empty(F, dtype=np.int64)
    for b, fr in enumerate(blocks):
        block_of[fr] = b
    block_s = block_of[frame_s]
    flat_c = c.ravel()

    def permuted(M: int) -> np.ndarray:
        """(M, n) classes of the kept samples, in sorted order, under M permutations of the tracks."""
        perm = np.empty((M, len(blocks), N), dtype=np.int64)
        for b in range(len(blocks)):
            # cell n takes the class track of cell perm[n]
            perm[:, b] = np.argsort(rng.random((M, N)), axis=1) if symmetry is None else symmetry.draw(rng, M)
        return flat_c[frame_s * N + perm[:, block_s, cell_s]]

    codes = list(dict.fromkeys(k for _, a, b in pairs for k in (a, b)))
    obs_cls = c[ok][order][None, :]
    one = np.ones((1, sv.size))
    cdf = _cdfs(one, obs_cls, codes, ends)
    observed = {name: float(_distance(cdf, a, b)[0]) if sv.size else np.nan for name, a, b in pairs}
    # permutation null: the same permuted tracks for every pair (one draw, all comparisons).  In integers
    # (exact, and several times faster than the CDFs in floats): D = max |C_a n_b − C_b n_a| / (n_a n_b)
    # with C the running counts of a class at the ends of the runs of equal values and n its total;
    # every sample's counts ("None") do not depend on the classes
    null: dict[str, list] = {name: [] for name, _, _ in pairs}
    at = None if ends.all() else np.flatnonzero(ends)
    itype = np.int32 if sv.size * sv.size < 2**31 else np.int64  # C_a n_b ≤ n²
    every = np.arange(1, sv.size + 1, dtype=itype)[None]
    every = (every if at is None else every[:, at], np.full((1, 1), sv.size, dtype=itype))
    done = 0
    while done < permutations and sv.size:
        M = min(64, permutations - done)
        cls = permuted(M)
        counts = {}
        for k in codes:
            if k is None:
                counts[k] = every
                continue
            cum = np.cumsum(cls == k, axis=1, dtype=itype)
            counts[k] = (cum if at is None else cum[:, at], cum[:, -1:])
        for name, a, b in pairs:
            (ca, na), (cb, nb) = counts[a], counts[b]
            den = (na * nb).astype(np.float64)[:, 0]
            with np.errstate(invalid="ignore", divide="ignore"):
                null[name].append(np.where(den > 0, np.abs(ca * nb - cb * na).max(axis=1) / den, np.nan))
        done += M
    # bootstrap: each cell of each replica drawn with replacement, with its whole track
    boots: dict[str, list] = {name: [] for name, _, _ in pairs}
    frames_of = [np.flatnonzero(g == r) for r in np.unique(g)]
    done = 0
    while done < boot and sv.size:
        M = min(64, boot - done)
        w = np.empty((M, F, N))
        for frames in frames_of:
            draw = rng.integers(0, N, (M, N)) + N * np.arange(M)[:, None]
            w[:, frames, :] = np.bincount(draw.ravel(), minlength=M * N).reshape(M, 1, N)
        cdf = _cdfs(w.reshape(M, -1)[:, keep][:, order], obs_cls, codes, ends)
        for name, a, b in pairs:
            boots[name].append(_distance(cdf, a, b))
        done += M
    tail = 0.5 * (1.0 - level)
    out: dict[str, ClassKS] = {}
    for name, a, b in pairs:
        sa = v[ok] if a is None else v[ok & (c == a)]
        sb = v[ok & (c == b)]
        iid = float(stats.ks_2samp(sa, sb).pvalue) if sa.size >= 2 and sb.size >= 2 else np.nan
        d = observed[name]
        bs = np.concatenate(boots[name]) if boots[name] else np.empty(0)
        bs = bs[np.isfinite(bs)]
        ci = (float(np.quantile(bs, tail)), float(np.quantile(bs, 1 - tail))) if bs.size else (np.nan, np.nan)
        nd = np.concatenate(null[name]) if null[name] else np.empty(0)
        # ≥ D up to rounding: a permutation that reproduces the observed classes must count
        p = (1 + np.count_nonzero(nd >= d - 1e-12)) / (1 + nd.size) if nd.size and np.isfinite(d) else np.nan
        med = float(np.nanmedian(nd)) if np.isfinite(nd).any() else np.nan
        if sa.size < 2 or sb.size < 2:
            d, p, ci, med = np.nan, np.nan, (np.nan, np.nan), np.nan
        out[name] = ClassKS(d, float(p), ci, int(sa.size), int(sb.size), iid, int(permutations), med)
    return out
