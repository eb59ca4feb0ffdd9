"""Finite-size scaling |Ψ6| = N^ζ f(p N^ν), p = Pe/Pe* − 1, by the Bhattacharjee–Seno residual (SM).

The SM's residual is

    R = (1/𝒩) Σ_i Σ_{j≠i} Σ_{k∈overlap} | |Ψ6|_jk N_j^−ζ − L_i(p_jk N_j^ν) |,

with L_i the four-point Lagrange interpolant of set i and the inner sum over the points of
set j inside the rescaled range of set i; it is minimised by Nelder–Mead, and the SM's errors
are the change of each parameter that raises R by 1 %.

Three residuals are offered (``residual=``):

``"linear"``
    the SM's R itself.  Every rescaled value goes to 0 as ζ → +∞ (N ≥ 36 > 1), so R can be
    shrunk without collapsing anything; ζ is therefore confined to |ζ| ≤ ``zeta_bound``
    (0.5: an order parameter in [0, 1] over N = 36 … 900 cannot scale faster without leaving
    [0, 1]), and a fit that ends on the bound says so (``FSSFit.at_bound``).
``"normalised"`` (default)
    R divided by the mean rescaled |Ψ6| of the compared points.  A common factor of all
    rescaled values cancels, so ζ → +∞ gains nothing; elsewhere it is the SM's residual
    up to a slowly varying scale, with the same minimum wherever the linear one has an
    interior minimum (tests/test_fss.py).
``"log"``
    |log|Ψ6|_jk − ζ log N_j − L_i|, the earlier choice of this module.  It weights relative
    differences, i.e. the liquid side, where |Ψ6| → 0 as N → ∞ (a liquid's |Ψ6| is a sum of
    N random phases, ∝ N^−1/2) and the ansatz fails; on synthetic data with such a liquid side
    it biases ν more than the linear residuals do (tests/test_fss.py).

Errors: the SM's 1 % rise of the minimum residual (``FSSFit.errors``) depends on R's noise
floor, not on the data's statistical error (4–5 times too small on synthetic data), so the error to
quote is :func:`fit_fss_replicas`'s bootstrap over replicas: each (N, Pe) point's replicas are
resampled with replacement, the point means refitted, and the spread of the refits is
``FSSFit.errors_bootstrap``; the 1 % rise is reported beside it.  Neither covers the bias a liquid
side that breaks the ansatz gives (:func:`toy_psi6`, docs/model.md §5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize


def lagrange4(xs: np.ndarray, ys: np.ndarray, x) -> np.ndarray | float:
    """Four-point Lagrange interpolation of sorted (xs, ys) at x (scalar or array, inside the range).

    The four nodes are the two on each side of x where they exist, else the first or
    last four; with fewer than four points, all of them.
    """
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    xq = np.asarray(x, dtype=np.float64)
    scalar = xq.ndim == 0
    xq = np.atleast_1d(xq)
    n = len(xs)
    m = min(4, n)
    k = np.searchsorted(xs, xq)
    lo = np.clip(k - 2, 0, n - m)
    nodes = lo[:, None] + np.arange(m)[None, :]
    px, py = xs[nodes], ys[nodes]
    out = np.zeros(len(xq))
    for a in range(m):
        w = np.ones(len(xq))
        for b in range(m):
            if a != b:
                w *= (xq - px[:, b]) / (px[:, a] - px[:, b])
        out += w * py[:, a]
    return float(out[0]) if scalar else out


#: the residuals :func:`fit_fss` can minimise (module docstring)
RESIDUALS = ("normalised", "linear", "log")

#: default bound on |ζ| (module docstring: |Ψ6| ∈ [0, 1] over N = 36 … 900)
ZETA_BOUND = 0.5


@dataclass
class _Sets:
    """Data sets flattened for the residual: Pe, |Ψ6|, log N and set index of every point."""

    pe: np.ndarray
    psi: np.ndarray
    logN: np.ndarray
    set_id: np.ndarray
    n_sets: int


def _prepare(sizes, pe_sets, psi_sets) -> _Sets:
    """Drop non-finite or non-positive |Ψ6|, sort each set by Pe, flatten.

    Non-positive values are dropped for every residual, so that all three compare the same
    points (the log residual cannot use them).
    """
    pe_l, y_l, n_l, id_l = [], [], [], []
    for k, (N, pe, psi) in enumerate(zip(sizes, pe_sets, psi_sets, strict=True)):
        pe, psi = np.asarray(pe, dtype=np.float64), np.asarray(psi, dtype=np.float64)
        ok = np.isfinite(psi) & (psi > 0) & np.isfinite(pe)
        o = np.argsort(pe[ok])
        pe_l.append(pe[ok][o])
        y_l.append(psi[ok][o])
        n_l.append(np.full(o.size, math.log(N)))
        id_l.append(np.full(o.size, k))
    cat = [np.concatenate(v) if v else np.empty(0) for v in (pe_l, y_l, n_l, id_l)]
    return _Sets(cat[0], cat[1], cat[2], cat[3].astype(int), len(pe_l))


def _residual_prepared(params, d: _Sets, kind: str = "normalised", zeta_bound: float = ZETA_BOUND) -> tuple[float, int]:
    """Residual of ``kind`` and the number 𝒩 of compared points; one interpolation call per set i.

    Outside Pe* > 0, |ζ| ≤ ``zeta_bound`` the residual is +inf (Nelder–Mead then stays inside).
    """
    pe_star, nu, zeta = params
    if not (pe_star > 0 and np.isfinite(nu) and np.isfinite(zeta) and abs(zeta) <= zeta_bound):
        return np.inf, 0
    x = (d.pe / pe_star - 1.0) * np.exp(nu * d.logN)
    if kind == "log":
        y = np.log(d.psi) - zeta * d.logN
    elif kind in ("linear", "normalised"):
        y = d.psi * np.exp(-zeta * d.logN)
    else:
        raise ValueError(f"unknown FSS residual {kind!r}; expected one of {RESIDUALS}")
    tot, scale, cnt = 0.0, 0.0, 0
    for i in range(d.n_sets):
        own = d.set_id == i
        xi, yi = x[own], y[own]
        if xi.size < 2:
            continue
        # the points of every other set j inside set i's rescaled range (x is sorted within a set)
        q = ~own & (x >= xi[0]) & (x <= xi[-1])
        if not q.any():
            continue
        tot += float(np.abs(y[q] - lagrange4(xi, yi, x[q])).sum())
        scale += float(np.abs(y[q]).sum())
        cnt += int(q.sum())
    if cnt < 3:
        return np.inf, cnt
    if kind == "normalised":
        return (tot / scale if scale > 0 else np.inf), cnt
    return tot / cnt, cnt


def residual(params, sizes, pe_sets, psi_sets, kind: str = "normalised", zeta_bound: float = ZETA_BOUND) -> float:
    """The collapse residual at (Pe*, ν, ζ) (dimensionless).

    Parameters
    ----------
    params : (Pe*, ν, ζ)
    sizes : N of each set (number of cells)
    pe_sets, psi_sets : Pe values and ⟨|Ψ6|⟩ of each set
    kind : "linear" (the SM's mean |Δ(|Ψ6| N^−ζ)|), "normalised" (that over the mean rescaled
        |Ψ6| of the compared points) or "log" (mean |Δ(log|Ψ6| − ζ log N)|); module docstring
    zeta_bound : +inf outside |ζ| ≤ zeta_bound
    """
    return _residual_prepared(params, _prepare(sizes, pe_sets, psi_sets), kind, zeta_bound)[0]


@dataclass
class FSSFit:
    """Best collapse (Pe*, ν, ζ) and its errors.

    errors : half-widths of the 1 % rise of the residual along each parameter (the SM's)
    residual : the minimum residual R0, of kind ``kind``
    kind : which residual was minimised (:data:`RESIDUALS`)
    at_bound : ζ ended within 1e-3 of ±zeta_bound (the collapse is then not a minimum of the residual)
    boot : (B, 3) refits of the replica bootstrap (empty without one)
    """

    pe_star: float
    nu: float
    zeta: float
    errors: tuple[float, float, float]
    residual: float
    kind: str = "normalised"
    at_bound: bool = False
    boot: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))

    @property
    def params(self) -> np.ndarray:
        return np.array([self.pe_star, self.nu, self.zeta])

    @property
    def errors_bootstrap(self) -> tuple[float, float, float]:
        """Standard deviation of the bootstrap refits of (Pe*, ν, ζ); NaN without a bootstrap."""
        if len(self.boot) < 2:
            return (np.nan, np.nan, np.nan)
        return tuple(float(v) for v in np.std(self.boot, axis=0, ddof=1))

    def collapse(self, sizes, pe_sets, psi_sets):
        """Rescaled (x, y) = (p N^ν, Ψ N^−ζ) of every set, for the collapse figure."""
        return [
            ((np.asarray(pe) / self.pe_star - 1) * N**self.nu, np.asarray(psi) * N ** (-self.zeta))
            for N, pe, psi in zip(sizes, pe_sets, psi_sets, strict=True)
        ]


def _minimise(f, starts, maxiter=4000):
    best = None
    for s in starts:
        r = minimize(
            f, np.asarray(s, float), method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-8, "maxiter": maxiter}
        )
        if best is None or r.fun < best.fun:
            best = r
    return best


def _rise_errors(f, p0, R0, rise, rtol: float = 1e-3):
    """Half-widths of the ``rise`` (1 %) increase of the residual along each parameter, averaged over
    the two sides: the SM's errors.

    Along each direction the offset grows geometrically (×1.3 from 1e-5 of the parameter) until the
    residual first reaches (1 + rise) R0, then the crossing is bisected inside that last step to
    ``rtol`` of its offset; without the bisection the answer is the end of the step, up to 30 % too
    far out (5–18 % on the ensembles' synthetic data).
    """
    target = (1 + rise) * R0
    errs = []
    for k in range(3):
        half = []
        for sign in (1, -1):

            def g(d, k=k, sign=sign):
                p = p0.copy()
                p[k] += sign * d
                return f(p)

            # start far below any error of interest, so a sharp minimum is not read as ±0.1 %
            step = max(abs(p0[k]) * 1e-5, 1e-7)
            lo, hi = 0.0, step
            for _ in range(200):
                if g(hi) >= target:
                    break
                lo, step = hi, step * 1.3
                hi = lo + step
            while hi - lo > rtol * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if g(mid) >= target else (mid, hi)
            half.append(hi)
        errs.append(0.5 * (half[0] + half[1]))
    return tuple(errs)


def fit_fss(
    sizes,
    pe_sets,
    psi_sets,
    starts=None,
    rise: float = 0.01,
    residual: str = "normalised",
    zeta_bound: float = ZETA_BOUND,
) -> FSSFit:
    """Minimise the residual by Nelder–Mead from several starts; errors from a ``rise`` (1 %) increase.

    Parameters
    ----------
    sizes : N of each data set
    pe_sets, psi_sets : Pe values and ⟨|Ψ6|⟩ of each set (same lengths per set)
    starts : initial (Pe*, ν, ζ) guesses (default: a small grid around the data's Pe range)
    rise : relative rise of the residual that defines the SM's errors (1 %)
    residual : "normalised" (default), "linear" (the SM's) or "log"; see the module docstring
    zeta_bound : ζ is confined to |ζ| ≤ zeta_bound
    """
    if residual not in RESIDUALS:
        raise ValueError(f"unknown FSS residual {residual!r}; expected one of {RESIDUALS}")
    prep = _prepare(sizes, pe_sets, psi_sets)
    pe_all = prep.pe
    if starts is None:
        lo, hi = np.percentile(pe_all, [30, 70])
        starts = [(pc, nu, z) for pc in np.linspace(lo, hi, 3) for nu in (0.5, 1.0) for z in (-0.1, 0.0)]

    def f(p):
        return _residual_prepared(p, prep, residual, zeta_bound)[0]

    best = _minimise(f, starts)
    p0, R0 = best.x, float(best.fun)
    return FSSFit(
        float(p0[0]),
        float(p0[1]),
        float(p0[2]),
        _rise_errors(f, p0, R0, rise),
        R0,
        kind=residual,
        at_bound=bool(abs(p0[2]) > zeta_bound - 1e-3),
    )


def fit_fss_replicas(
    sizes,
    pe_sets,
    replica_sets,
    n_boot: int = 200,
    seed: int = 0,
    starts=None,
    rise: float = 0.01,
    residual: str = "normalised",
    zeta_bound: float = ZETA_BOUND,
) -> FSSFit:
    """FSS fit of replica-averaged |Ψ6| with errors by bootstrap over replicas.

    The central fit uses each point's mean over its replicas.  For the bootstrap, every
    (N, Pe) point draws as many replicas as it has, with replacement, independently of
    the other points; the means are refitted by Nelder–Mead started at the central fit
    (its first simplex spans ±5 % of each parameter, so a refit is not held at the start).

    Parameters
    ----------
    sizes : N of each data set
    pe_sets : Pe values of each set, (P_k,)
    replica_sets : per-replica time-averaged |Ψ6| of each set, (P_k, R); NaN marks a
        missing (failed) replica
    n_boot : number of bootstrap refits
    seed : seed of the resampling
    residual, zeta_bound : as :func:`fit_fss`
    """
    reps = [np.asarray(r, dtype=np.float64) for r in replica_sets]
    means = [np.nanmean(r, axis=1) for r in reps]
    fit = fit_fss(sizes, pe_sets, means, starts=starts, rise=rise, residual=residual, zeta_bound=zeta_bound)
    rng = np.random.default_rng(seed)
    p0 = fit.params
    boot = []
    for _ in range(n_boot):
        bm = []
        for r in reps:
            sample = np.empty(r.shape[0])
            for k, row in enumerate(r):
                ok = row[np.isfinite(row)]
                if ok.size:
                    # rescaled by √(n/(n−1)): a plain resample of n values has variance (n−1)/n of
                    # the sample's (2/3 for three replicas) and would understate the error
                    m = ok.mean()
                    c = math.sqrt(ok.size / (ok.size - 1)) if ok.size > 1 else 1.0
                    sample[k] = m + c * (rng.choice(ok, size=ok.size, replace=True).mean() - m)
                else:
                    sample[k] = np.nan
            bm.append(sample)
        prep = _prepare(sizes, pe_sets, bm)

        def f(p, prep=prep):
            return _residual_prepared(p, prep, residual, zeta_bound)[0]

        boot.append(_minimise(f, [p0], maxiter=2000).x)
    fit.boot = np.array(boot)
    return fit


def toy_psi6(
    params, grid: dict[int, np.ndarray], liquid: float, solid: float = 0.9, drop: float = 7.0, width: float = 1.5
):
    """Synthetic |Ψ6| whose liquid side breaks the ansatz: (sizes, Pe sets, |Ψ6| sets) on ``grid`` ({n: Pe}).

    |Ψ6| = s · solid · N^ζ + (1 − s) · liquid · N^−1/2 with s = 1/(1 + exp((p N^ν − drop)/width)), the
    fraction of time solid.  Only the solid side and the drop's position scale with (Pe*, ν, ζ); the
    liquid level falls like N^−1/2 (a sum of N bond-order phases that have lost their correlation),
    as a real finite liquid's does, and no (Pe*, ν, ζ) collapses it.  ``liquid`` is the liquid state's
    |Ψ6| times √N (:func:`liquid_level` measures it from runs); the fit's bias on such data grows with
    it (docs/model.md §5, Finite-size scaling).
    """
    pe_star, nu, zeta = params
    sizes, pes, psi = [], [], []
    for n, pe in sorted(grid.items()):
        N = n * n
        pe = np.asarray(pe, dtype=np.float64)
        s = 1.0 / (1.0 + np.exp(((pe / pe_star - 1.0) * N**nu - drop) / width))
        sizes.append(N)
        pes.append(pe)
        psi.append(s * solid * N**zeta + (1.0 - s) * liquid / np.sqrt(N))
    return sizes, pes, psi


def liquid_level(psi6, defects, threshold: float = 0.05) -> tuple[float, int]:
    """Mean |Ψ6| of the samples in the liquid state, and how many there are.

    psi6, defects : the |Ψ6|(t) and ⟨|ΔN_nn|⟩(t) series of some replicas (lists of 1-D arrays); a sample
    is liquid where its defect fraction is above ``threshold`` (method B's binarisation, uncleaned).
    (NaN, 0) where no sample is liquid.
    """
    p = np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in psi6]) if len(psi6) else np.empty(0)
    d = np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in defects]) if len(defects) else np.empty(0)
    liq = d > threshold
    return (float(p[liq].mean()) if liq.any() else float("nan")), int(liq.sum())


@dataclass
class PilotDrop:
    """Where one N's pilot ⟨|Ψ6|⟩(Pe) drops from its solid to its liquid level.

    pe_half : Pe at which ⟨|Ψ6|⟩ first falls below the midpoint of its largest and smallest value
    width : Pe between the 80 % and the 20 % crossings of that drop (at least one pilot step)
    step : the pilot's largest Pe step around the drop (the resolution of both numbers)
    inside : pilot points strictly between the 20 % and 80 % levels; with none, the drop fell
        between two pilot points and ``width`` is only an upper bound (refine the pilot there)
    """

    pe_half: float
    width: float
    step: float
    inside: int


def _crossing(pe: np.ndarray, psi: np.ndarray, level: float) -> float:
    """First Pe where psi falls below ``level`` (linear between the bracketing points); NaN if never."""
    below = np.flatnonzero(psi < level)
    if below.size == 0 or below[0] == 0:
        return np.nan
    k = below[0]
    x0, x1, y0, y1 = pe[k - 1], pe[k], psi[k - 1], psi[k]
    return float(x0 + (level - y0) * (x1 - x0) / (y1 - y0))


def pilot_drop(pe, psi, min_drop: float = 0.1) -> PilotDrop:
    """Locate the drop of one N's coarse pilot curve ⟨|Ψ6|⟩(Pe) without assuming the scaling ansatz.

    The levels are the curve's own largest (solid) and smallest (liquid) value, so a liquid
    plateau that falls with N moves the midpoint with it.  Raises ``ValueError`` when the
    curve has no drop (max − min < ``min_drop``: a solid's or liquid's noise is a few 0.01, the
    drop from solid to liquid ≳ 0.3) or the pilot does not bracket it (a plateau on each side:
    its first two points within the top 20 % of the drop and its last two within the bottom
    20 %): the pilot's Pe range must then be moved or widened.
    """
    pe, psi = np.asarray(pe, dtype=np.float64), np.asarray(psi, dtype=np.float64)
    ok = np.isfinite(pe) & np.isfinite(psi)
    o = np.argsort(pe[ok])
    pe, psi = pe[ok][o], psi[ok][o]
    if pe.size < 4:
        raise ValueError(f"a pilot curve needs at least 4 Pe values, got {pe.size}")
    hi, lo = psi.max(), psi.min()
    if hi - lo < min_drop:
        raise ValueError(f"no drop of |Ψ6| in the pilot's Pe range {pe[0]:g}–{pe[-1]:g} (max − min = {hi - lo:.3g})")
    if np.any(psi[:2] < lo + 0.8 * (hi - lo)) or np.any(psi[-2:] > lo + 0.2 * (hi - lo)):
        raise ValueError(f"the pilot's Pe range {pe[0]:g}–{pe[-1]:g} does not bracket the drop of |Ψ6| (widen it)")
    half = _crossing(pe, psi, lo + 0.5 * (hi - lo))
    a, b = _crossing(pe, psi, lo + 0.8 * (hi - lo)), _crossing(pe, psi, lo + 0.2 * (hi - lo))
    k = int(np.searchsorted(pe, half))
    step = float(np.max(np.diff(pe[max(k - 2, 0) : k + 2])))
    width = b - a if np.isfinite(a) and np.isfinite(b) else step
    inside = int(np.count_nonzero((psi > lo + 0.2 * (hi - lo)) & (psi < lo + 0.8 * (hi - lo))))
    return PilotDrop(float(half), float(max(width, step)), step, inside)


def fine_grid(drop: PilotDrop, below: float = 2.2, above: float = 1.5, points: int = 20) -> dict:
    """A fine Pe grid ``{start, stop, step}`` centred on a pilot drop (one N).

    It spans Pe_half − ``below``·width … Pe_half + ``above``·width in ``points`` steps.  Why
    these numbers: for a drop like the paper's (midpoint at x = p N^ν ≈ 7, 20–80 % width
    ≈ 4 in x), 2.2 widths below the midpoint reach x ≈ −2, i.e. the p < 0 side of Pe*, and
    1.5 above reach the liquid plateau at x ≈ 13; 20 points give δx ≈ 0.8, fine enough for the
    four-point Lagrange interpolation.  The window is set by the measured drop alone, so the
    windows of different N overlap in x whatever Pe* and ν turn out to be.
    """
    start = drop.pe_half - below * drop.width
    step = (below + above) * drop.width / (points - 1)
    # a step of 3 significant digits, and a stop that the sweep reproduces exactly (warp_pf.config.expand_axis)
    step = float(f"{step:.3g}")
    start = round(start, 4)
    return {"start": start, "stop": round(start + (points - 1) * step, 10), "step": step}


def pilot_drops(points, d: float) -> dict[int, PilotDrop]:
    """``{n: PilotDrop}`` of a pilot's points table at deformability ``d``.

    points : a sweep's points.csv as a DataFrame (columns N, d, Pe, psi6_mean); n = √N
    """
    sel = points[np.isclose(points["d"], d)]
    return {
        int(round(math.sqrt(N))): pilot_drop(g["Pe"].to_numpy(), g["psi6_mean"].to_numpy()) for N, g in sel.groupby("N")
    }


def pilot_grids(points, d: float, **kw) -> dict[int, dict]:
    """``{n: {start, stop, step}}`` of the fine FSS grid at ``d`` from a pilot's points table.

    kw : passed to :func:`fine_grid`
    """
    return {n: fine_grid(drop, **kw) for n, drop in pilot_drops(points, d).items()}
