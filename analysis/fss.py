"""Finite-size scaling |Ψ6| = N^ζ f(p N^ν), p = Pe/Pe* − 1, by the Bhattacharjee–Seno residual (SM).

The SM's residual is R = (1/𝒩) Σ_i Σ_{j≠i} Σ_{k∈overlap} | |Ψ6|_jk N_j^−ζ − L_i(p_jk N_j^ν) |,
with L_i the four-point Lagrange interpolant of set i and the inner sum over the points of
set j inside the rescaled range of set i; it is minimised by Nelder–Mead.

With ζ free, that linear residual can be shrunk towards zero by a large ζ (every rescaled
value goes to 0).  We compare the sets in log space, log|Ψ6| − ζ log N, where ζ only
shifts the curves and cannot shrink their differences: the residual is scale-free and has
a proper minimum.  Everything else (pairs, overlap, 4-point Lagrange, Nelder–Mead) is the SM's.

Errors: the SM quotes the change of each parameter that raises R by 1 % (``FSSFit.errors``,
kept as a second estimate).  That number depends on R's noise floor, not on the data's
statistical error, so :func:`fit_fss_replicas` also bootstraps over replicas: each
(N, Pe) point's replicas are resampled with replacement, the point means refitted, and the
spread of the refits is the quoted error (``FSSFit.errors_bootstrap``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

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


@dataclass
class _Sets:
    """Data sets flattened for the residual: log|Ψ6|, Pe, log N and set index of every point."""

    pe: np.ndarray
    logpsi: np.ndarray
    logN: np.ndarray
    set_id: np.ndarray
    n_sets: int


def _prepare(sizes, pe_sets, psi_sets) -> _Sets:
    """Drop non-finite or non-positive |Ψ6| (log space), sort each set by Pe, flatten."""
    pe_l, y_l, n_l, id_l = [], [], [], []
    for k, (N, pe, psi) in enumerate(zip(sizes, pe_sets, psi_sets, strict=True)):
        pe, psi = np.asarray(pe, dtype=np.float64), np.asarray(psi, dtype=np.float64)
        ok = np.isfinite(psi) & (psi > 0) & np.isfinite(pe)
        o = np.argsort(pe[ok])
        pe_l.append(pe[ok][o])
        y_l.append(np.log(psi[ok][o]))
        n_l.append(np.full(o.size, math.log(N)))
        id_l.append(np.full(o.size, k))
    cat = [np.concatenate(v) if v else np.empty(0) for v in (pe_l, y_l, n_l, id_l)]
    return _Sets(cat[0], cat[1], cat[2], cat[3].astype(int), len(pe_l))


def _residual_prepared(params, d: _Sets) -> tuple[float, int]:
    """Residual and the number 𝒩 of compared points; one interpolation call per set i."""
    pe_star, nu, zeta = params
    if not (pe_star > 0 and np.isfinite(nu) and np.isfinite(zeta)):
        return np.inf, 0
    x = (d.pe / pe_star - 1.0) * np.exp(nu * d.logN)
    y = d.logpsi - zeta * d.logN
    tot, cnt = 0.0, 0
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
        cnt += int(q.sum())
    if cnt < 3:
        return np.inf, cnt
    return tot / cnt, cnt


def residual(params, sizes, pe_sets, psi_sets) -> float:
    """Mean |log Ψ_jk − ζ log N_j − L_i(p_jk N_j^ν)| over all pairs i ≠ j in overlap (dimensionless).

    Parameters
    ----------
    params : (Pe*, ν, ζ)
    sizes : N of each set (number of cells)
    pe_sets, psi_sets : Pe values and ⟨|Ψ6|⟩ of each set
    """
    return _residual_prepared(params, _prepare(sizes, pe_sets, psi_sets))[0]


@dataclass
class FSSFit:
    """Best collapse (Pe*, ν, ζ) and its errors.

    errors : half-widths of the 1 % rise of the residual along each parameter (the SM's)
    residual : the minimum residual R0 (mean |Δ log|Ψ6||)
    boot : (B, 3) refits of the replica bootstrap (empty without one)
    """

    pe_star: float
    nu: float
    zeta: float
    errors: tuple[float, float, float]
    residual: float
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


def _rise_errors(f, p0, R0, rise):
    errs = []
    for k in range(3):
        half = []
        for sign in (1, -1):
            # start far below any error of interest, so a sharp minimum is not read as ±0.1 %
            step = max(abs(p0[k]) * 1e-5, 1e-7)
            d = 0.0
            for _ in range(200):
                d += step
                p = p0.copy()
                p[k] += sign * d
                if f(p) >= (1 + rise) * R0:
                    break
                step *= 1.3
            half.append(d)
        errs.append(0.5 * (half[0] + half[1]))
    return tuple(errs)


def fit_fss(sizes, pe_sets, psi_sets, starts=None, rise: float = 0.01) -> FSSFit:
    """Minimise the residual by Nelder–Mead from several starts; errors from a ``rise`` (1 %) increase.

    Parameters
    ----------
    sizes : N of each data set
    pe_sets, psi_sets : Pe values and ⟨|Ψ6|⟩ of each set (same lengths per set)
    starts : initial (Pe*, ν, ζ) guesses (default: a small grid around the data's Pe range)
    """
    prep = _prepare(sizes, pe_sets, psi_sets)
    pe_all = prep.pe
    if starts is None:
        lo, hi = np.percentile(pe_all, [30, 70])
        starts = [(pc, nu, z) for pc in np.linspace(lo, hi, 3) for nu in (0.5, 1.0) for z in (-0.1, 0.0)]

    def f(p):
        return _residual_prepared(p, prep)[0]

    best = _minimise(f, starts)
    p0, R0 = best.x, float(best.fun)
    return FSSFit(float(p0[0]), float(p0[1]), float(p0[2]), _rise_errors(f, p0, R0, rise), R0)


def fit_fss_replicas(
    sizes,
    pe_sets,
    replica_sets,
    n_boot: int = 200,
    seed: int = 0,
    starts=None,
    rise: float = 0.01,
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
    """
    reps = [np.asarray(r, dtype=np.float64) for r in replica_sets]
    means = [np.nanmean(r, axis=1) for r in reps]
    fit = fit_fss(sizes, pe_sets, means, starts=starts, rise=rise)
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
            return _residual_prepared(p, prep)[0]

        boot.append(_minimise(f, [p0], maxiter=2000).x)
    fit.boot = np.array(boot)
    return fit


def expand_range(v) -> np.ndarray:
    """A grid axis as the sweep expands it: a list, a number, or {start, stop, step} with stop included."""
    if isinstance(v, dict):
        a, b, s = float(v["start"]), float(v["stop"]), float(v["step"])
        n = int(math.floor((b - a) / s + 1e-9)) + 1
        return np.array([round(a + i * s, 12) for i in range(n)])
    return np.atleast_1d(np.asarray(v, dtype=np.float64))


def ensemble_pe_grid(path: str | Path) -> dict[int, np.ndarray]:
    """Pe grid per system size of an ensemble TOML: {n: Pe values}, N = n².

    ``grid.Pe_for_n`` (keys: values of ``system.n`` as strings) overrides ``grid.Pe``
    for that n, as the sweep's schema does.
    """
    cfg = tomllib.loads(Path(path).read_text())
    ns = cfg.get("system", {}).get("n", 6)
    ns = ns if isinstance(ns, list) else [ns]
    per = cfg["grid"].get("Pe_for_n", {})
    return {int(n): expand_range(per.get(str(n), cfg["grid"]["Pe"])) for n in ns}
