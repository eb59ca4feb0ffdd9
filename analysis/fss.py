"""Finite-size scaling |Ψ6| = N^ζ f(p N^ν), p = Pe/Pe* − 1, by the Bhattacharjee–Seno residual.

With ζ free, the plain residual Σ|Ψ N^−ζ − L(x)| can be shrunk towards zero by a
large ζ (every rescaled value goes to 0).  We compare the sets in log space,
log Ψ − ζ log N, where ζ only shifts the curves and cannot shrink their
differences: the residual is scale-free and has a proper minimum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


def lagrange4(xs: np.ndarray, ys: np.ndarray, x: float) -> float:
    """Four-point Lagrange interpolation of sorted (xs, ys) at x (inside the range)."""
    n = len(xs)
    k = int(np.searchsorted(xs, x))
    lo = min(max(k - 2, 0), max(n - 4, 0))
    px, py = xs[lo : lo + 4], ys[lo : lo + 4]
    out = 0.0
    for a in range(len(px)):
        w = 1.0
        for b in range(len(px)):
            if a != b:
                w *= (x - px[b]) / (px[a] - px[b])
        out += w * py[a]
    return out


def residual(params, sizes, pe_sets, psi_sets) -> float:
    """Mean |log Ψ_jk − ζ log N_j − L_i(p_jk N_j^ν)| over all pairs i ≠ j in overlap."""
    pe_star, nu, zeta = params
    if pe_star <= 0:
        return np.inf
    xs, ys = [], []
    for N, pe, psi in zip(sizes, pe_sets, psi_sets, strict=True):
        x = (np.asarray(pe) / pe_star - 1.0) * N**nu
        y = np.log(np.asarray(psi)) - zeta * np.log(N)
        o = np.argsort(x)
        xs.append(x[o])
        ys.append(y[o])
    tot, cnt = 0.0, 0
    for i in range(len(sizes)):
        if len(xs[i]) < 2:
            continue
        for j in range(len(sizes)):
            if i == j:
                continue
            inside = (xs[j] >= xs[i][0]) & (xs[j] <= xs[i][-1])
            for x, y in zip(xs[j][inside], ys[j][inside], strict=True):
                tot += abs(y - lagrange4(xs[i], ys[i], x))
                cnt += 1
    if cnt < 3:
        return np.inf
    return tot / cnt


@dataclass
class FSSFit:
    pe_star: float
    nu: float
    zeta: float
    errors: tuple[float, float, float]
    residual: float

    def collapse(self, sizes, pe_sets, psi_sets):
        """Rescaled (x, y) = (p N^ν, Ψ N^−ζ) of every set, for the collapse figure."""
        return [
            ((np.asarray(pe) / self.pe_star - 1) * N**self.nu, np.asarray(psi) * N ** (-self.zeta))
            for N, pe, psi in zip(sizes, pe_sets, psi_sets, strict=True)
        ]


def fit_fss(sizes, pe_sets, psi_sets, starts=None, rise: float = 0.01) -> FSSFit:
    """Minimise the residual by Nelder–Mead from several starts; errors from a ``rise`` (1 %) increase.

    Parameters
    ----------
    sizes : N of each data set
    pe_sets, psi_sets : Pe values and ⟨|Ψ6|⟩ of each set (same lengths per set)
    starts : initial (Pe*, ν, ζ) guesses (default: a small grid around the data's Pe range)
    """
    pe_all = np.concatenate([np.asarray(p, dtype=float) for p in pe_sets])
    if starts is None:
        lo, hi = np.percentile(pe_all, [30, 70])
        starts = [(pc, nu, z) for pc in np.linspace(lo, hi, 3) for nu in (0.5, 1.0) for z in (-0.1, 0.0)]

    def f(p):
        return residual(p, sizes, pe_sets, psi_sets)

    best = None
    for s in starts:
        r = minimize(
            f, np.asarray(s, float), method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-8, "maxiter": 4000}
        )
        if best is None or r.fun < best.fun:
            best = r
    p0, R0 = best.x, best.fun
    errs = []
    for k in range(3):
        half = []
        for sign in (1, -1):
            step = max(abs(p0[k]) * 1e-3, 1e-4)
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
    return FSSFit(float(p0[0]), float(p0[1]), float(p0[2]), tuple(errs), float(R0))
