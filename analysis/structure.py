"""Structure factor, cell shape (index, eccentricity), local overlap χ and their KS tests.

Field-based observables read the per-cell snapshots that the simulator records:
``fields`` (F, B, N, L, L) with the (x, y) ``offsets`` of each subdomain's site (0, 0).
Shapes are measured inside the cell's own subdomain, so the periodic box never cuts
a contour; the overlap is assembled on the periodic box explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

import contourpy
import numpy as np
from scipy import stats

from .neighbors import minimum_image


def allowed_wavevectors(box: tuple[float, float], qmax: float) -> np.ndarray:
    """Wave vectors q = 2π (m/Lx, n/Ly) of the periodic box with 0 < |q| ≤ qmax, (M, 2)."""
    Lx, Ly = box
    mx = int(np.floor(qmax * Lx / (2 * np.pi)))
    my = int(np.floor(qmax * Ly / (2 * np.pi)))
    m, n = np.meshgrid(np.arange(-mx, mx + 1), np.arange(-my, my + 1), indexing="ij")
    q = np.stack([2 * np.pi * m.ravel() / Lx, 2 * np.pi * n.ravel() / Ly], axis=1)
    k = np.hypot(q[:, 0], q[:, 1])
    return q[(k > 0) & (k <= qmax)]


def structure_factor(positions: np.ndarray, q: np.ndarray) -> np.ndarray:
    """S(q) = ⟨|Σ_j exp(i q·R_j)|²⟩ / N, averaged over frames.

    positions : (T, N, 2) or (N, 2); q : (M, 2) → (M,)
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim == 2:
        p = p[None]
    N = p.shape[1]
    out = np.zeros(len(q))
    for frame in p:
        rho = np.exp(1j * frame @ q.T).sum(axis=0)
        out += np.abs(rho) ** 2 / N
    return out / len(p)


def reciprocal_vectors(spacing: float) -> np.ndarray:
    """b1, b2 of the triangular lattice with a1 = (ℓ, 0), a2 = ℓ/2 (−1, √3) (SM)."""
    return 2 * np.pi / spacing * np.array([[1.0, 1.0 / np.sqrt(3.0)], [0.0, 2.0 / np.sqrt(3.0)]])


@dataclass
class Shape:
    """Per-cell shape of the φ = level contour: perimeter P, enclosed area A, q = P/√A."""

    perimeter: float
    area: float
    shape_index: float
    closed: bool


def shape_index(phi: np.ndarray, level: float = 1.0) -> Shape:
    """q = P/√A of the longest closed φ = ``level`` contour of one cell's field (L, L).

    The contour is the piecewise-linear marching-squares line (contourpy); P is its
    length, A its shoelace area.  NaN when the contour is open (touches the border).
    """
    gen = contourpy.contour_generator(z=np.asarray(phi, dtype=np.float64))
    lines = gen.lines(level)
    if not lines:
        return Shape(np.nan, np.nan, np.nan, False)
    line = max(lines, key=len)
    closed = bool(np.allclose(line[0], line[-1]))
    seg = np.diff(line, axis=0)
    P = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
    x, y = line[:, 0], line[:, 1]
    A = float(abs(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])) / 2)
    if not closed or A <= 0:
        return Shape(P, A, np.nan, False)
    return Shape(P, A, P / np.sqrt(A), True)


def eccentricity(phi: np.ndarray, level: float = 1.0) -> float:
    """|λ+ − λ−|/(λ+ + λ−) of the gyration tensor of the region φ > ``level`` (SM)."""
    m = np.asarray(phi) > level
    if m.sum() < 3:
        return np.nan
    yy, xx = np.nonzero(m)
    r = np.stack([xx, yy], axis=1).astype(np.float64)
    r -= r.mean(axis=0)
    G = r.T @ r / len(r)
    lam = np.linalg.eigvalsh(G)
    return float(abs(lam[1] - lam[0]) / (lam[1] + lam[0]))


def local_overlap(fields: np.ndarray, offsets: np.ndarray, box: tuple[int, int], level: float = 1.0) -> np.ndarray:
    """χ_i = Σ_{j≠i} ∫ H(φ_i − 1) H(φ_j − 1) [sites], for one replica's snapshot.

    fields : (N, L, L); offsets : (N, 2) integer (x, y) of each subdomain's origin;
    box : (Lx, Ly) integer box.  Returns (N,).
    """
    Lx, Ly = int(box[0]), int(box[1])
    N, L, _ = fields.shape
    inside = np.asarray(fields) > level
    count = np.zeros((Ly, Lx), dtype=np.int32)
    ar = np.arange(L)
    idx = []
    for n in range(N):
        ys = (offsets[n, 1] + ar) % Ly
        xs = (offsets[n, 0] + ar) % Lx
        idx.append((ys, xs))
        np.add.at(count, (ys[:, None], xs[None, :]), inside[n].astype(np.int32))
    chi = np.empty(N)
    for n, (ys, xs) in enumerate(idx):
        c = count[np.ix_(ys, xs)]
        chi[n] = float(((c - 1) * inside[n]).sum())
    return chi


def neighbour_distance(points: np.ndarray, pairs: np.ndarray, box: tuple[float, float]) -> np.ndarray:
    """Mean distance of each point to its bonded neighbours, (N,)."""
    dr = minimum_image(points[pairs[:, 1]] - points[pairs[:, 0]], box)
    d = np.hypot(dr[:, 0], dr[:, 1])
    N = len(points)
    s = np.bincount(pairs[:, 0], d, N) + np.bincount(pairs[:, 1], d, N)
    c = np.bincount(pairs[:, 0], minlength=N) + np.bincount(pairs[:, 1], minlength=N)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / c


def correlation_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time [samples] of a (T,) or (T, N) series (Sokal window)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    x = x - x.mean(axis=0)
    T = x.shape[0]
    if T < 4 or np.all(x == 0):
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


@dataclass
class KSResult:
    statistic: float
    pvalue: float
    n1: int
    n2: int


def ks_thinned(a: np.ndarray, b: np.ndarray) -> KSResult:
    """Two-sample KS test of per-cell samples (T, N) thinned by their correlation time.

    Consecutive frames of one cell are correlated; a KS p-value assumes independent
    draws, so each sample is thinned to one frame per integrated correlation time
    before pooling the cells.  ``a`` and ``b`` may be (T, N) arrays with NaN where a
    cell is not in the class (e.g. not 5-fold at that frame).
    """

    def thin(x):
        x = np.asarray(x, dtype=np.float64)
        filled = np.where(np.isfinite(x), x, np.nanmean(x) if np.isfinite(x).any() else 0.0)
        tau = correlation_time(filled)
        step = max(1, int(np.ceil(tau)))
        y = x[::step].ravel()
        return y[np.isfinite(y)]

    ta, tb = thin(a), thin(b)
    if ta.size < 2 or tb.size < 2:
        return KSResult(np.nan, np.nan, ta.size, tb.size)
    r = stats.ks_2samp(ta, tb)
    return KSResult(float(r.statistic), float(r.pvalue), ta.size, tb.size)


def by_coordination(values: np.ndarray, n_nn: np.ndarray) -> dict:
    """Split per-cell samples (F, N) into 5-fold, 7-fold and all cells (NaN elsewhere)."""
    v = np.asarray(values, dtype=np.float64)
    n = np.asarray(n_nn)
    return {"5": np.where(n == 5, v, np.nan), "7": np.where(n == 7, v, np.nan), "all": v}


def defect_ks(values: np.ndarray, n_nn: np.ndarray) -> dict:
    """KS tests (thinned) of a per-cell observable between 5-fold, 7-fold and all cells."""
    g = by_coordination(values, n_nn)
    return {
        "5_vs_all": ks_thinned(g["5"], g["all"]),
        "7_vs_all": ks_thinned(g["7"], g["all"]),
        "5_vs_7": ks_thinned(g["5"], g["7"]),
    }


def main(argv=None) -> int:
    """Shape index, eccentricity, overlap χ and neighbour distance by coordination, from field snapshots."""
    import argparse
    import sys
    from pathlib import Path

    import pandas as pd

    from warp_pf.io import read_h5md

    from .neighbors import BondOrder

    p = argparse.ArgumentParser(prog="python -m analysis.structure", description=main.__doc__)
    p.add_argument("results")
    a = p.parse_args(argv)
    rows = []
    for f in sorted(Path(a.results, "trajectories").glob("batch_*.h5")):
        t = read_h5md(f)
        if "fields" not in t:
            continue
        box = tuple(t["box"])
        fs = t["fields"]
        idx = np.searchsorted(t["step"], fs["step"])
        for b in range(fs["value"].shape[1]):
            pos = t["position"][idx, b]
            bo = BondOrder(box, workers=1).compute(pos)
            F, N = bo.n_nn.shape
            q = np.array([[shape_index(fs["value"][k, b, n]).shape_index for n in range(N)] for k in range(F)])
            ecc = np.array([[eccentricity(fs["value"][k, b, n]) for n in range(N)] for k in range(F)])
            chi = np.stack([local_overlap(fs["value"][k, b], fs["offsets"][k, b], box) for k in range(F)])
            area = t["area"][idx, b]
            row = {
                "file": f.name,
                "d": t["parameters"]["d"][b],
                "Pe": t["parameters"]["Pe"][b],
                "replica": int(t["parameters"]["replica"][b]),
                "frames": F,
                "shape_index": float(np.nanmean(q)),
                "eccentricity": float(np.nanmean(ecc)),
            }
            for name, val in (("chi", chi), ("area", area), ("d_nn", bo.d_nn)):
                g = by_coordination(val, bo.n_nn)
                for cls in ("5", "7", "all"):
                    row[f"{name}_{cls}"] = float(np.nanmean(g[cls])) if np.isfinite(g[cls]).any() else np.nan
            for k, r in defect_ks(chi, bo.n_nn).items():
                row[f"ks_chi_{k}_p"] = r.pvalue
            rows.append(row)
    if not rows:
        print("error: no field snapshots (set protocol.fields_every > 0)", file=sys.stderr)
        return 2
    df = pd.DataFrame(rows)
    out = Path(a.results) / "structure.csv"
    df.to_csv(out, index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(df.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(out)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
