"""Periodic Delaunay neighbours, bond-orientational order Ψ6 and coordination defects."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay


def _padded(p: np.ndarray, box: tuple[float, float], m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points in [0, L) plus their periodic images within ``m`` of the box; and their original indices."""
    Lx, Ly = box
    N = len(p)
    imgs, idx = [p], [np.arange(N)]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            q = p + [sx * Lx, sy * Ly]
            keep = (q[:, 0] > -m) & (q[:, 0] < Lx + m) & (q[:, 1] > -m) & (q[:, 1] < Ly + m)
            imgs.append(q[keep])
            idx.append(np.nonzero(keep)[0])
    return np.concatenate(imgs), np.concatenate(idx)


def _reach(allp: np.ndarray, s: np.ndarray, box: tuple[float, float]) -> float:
    """How far past the box the circumcircles of triangles ``s`` reach (≤ margin: padding was enough)."""
    if len(s) == 0:
        return 0.0
    A, B, Cc = allp[s[:, 0]], allp[s[:, 1]], allp[s[:, 2]]
    bx, by = B[:, 0] - A[:, 0], B[:, 1] - A[:, 1]
    cx, cy = Cc[:, 0] - A[:, 0], Cc[:, 1] - A[:, 1]
    dd = 2.0 * (bx * cy - by * cx)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (cy * (bx**2 + by**2) - by * (cx**2 + cy**2)) / dd
        uy = (bx * (cx**2 + cy**2) - cx * (bx**2 + by**2)) / dd
        R = np.hypot(ux, uy)
        ox, oy = A[:, 0] + ux, A[:, 1] + uy
        # a degenerate (collinear) triangle has no finite circumcircle: it cannot be checked, skip it
        reach = np.maximum.reduce([R - ox, ox + R - box[0], R - oy, oy + R - box[1]])
    reach = reach[np.isfinite(reach)]
    return float(reach.max()) if reach.size else 0.0


def _pairs(s: np.ndarray, allidx: np.ndarray, N: int) -> np.ndarray:
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    e = e[(e[:, 0] < N) | (e[:, 1] < N)]
    a, b = allidx[e[:, 0]], allidx[e[:, 1]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = np.unique(lo.astype(np.int64) * N + hi)
    pairs = np.stack([key // N, key % N], axis=1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def periodic_delaunay_bonds(points: np.ndarray, box: tuple[float, float], margin: float | None = None) -> np.ndarray:
    """Unique neighbour pairs (M, 2), i < j, of the Delaunay triangulation in a periodic box.

    The points are padded with their periodic images within ``margin`` of the box
    (default 1.5 mean spacings).  An edge is kept when at least one end is an
    original point, and mapped back to the original indices.  The padding is
    enough when no kept triangle's circumcircle reaches past it (then no image
    outside could have changed the triangulation near the box); otherwise the
    triangulation is redone with a wider margin, so sparse or clustered points
    are handled exactly too.

    Parameters
    ----------
    points : (N, 2) positions [δx], any unwrapped values
    box : (Lx, Ly) [δx]
    """
    return periodic_delaunay_bonds_many(np.asarray(points)[None], box, margin)[0]


def periodic_delaunay_bonds_many(
    frames: np.ndarray,
    box: tuple[float, float],
    margin: float | None = None,
) -> list[np.ndarray]:
    """:func:`periodic_delaunay_bonds` of every frame of (T, N, 2).

    One Qhull call per frame: stacking frames into one call was measured 5× slower
    per frame (Qhull's cost per point grows with the set), so frames stay separate.
    """
    Lx, Ly = float(box[0]), float(box[1])
    fr = np.mod(np.asarray(frames, dtype=np.float64), [Lx, Ly])
    T, N = fr.shape[:2]
    m0 = 1.5 * np.sqrt(Lx * Ly / max(N, 1)) if margin is None else margin
    out = []
    for t in range(T):
        m = min(m0, Lx, Ly)
        while True:
            ap, ai = _padded(fr[t], (Lx, Ly), m)
            s = Delaunay(ap).simplices
            s = s[(s < N).any(axis=1)]
            if _reach(ap, s, (Lx, Ly)) <= m or m >= max(Lx, Ly):
                break
            m = min(2.0 * m, max(Lx, Ly))
        out.append(_pairs(s, ai, N))
    return out


def _frames(pos: np.ndarray, box: tuple[float, float]) -> list:
    bonds = periodic_delaunay_bonds_many(pos, box)
    return [bond_order(p, box, b) for p, b in zip(pos, bonds, strict=True)]


def minimum_image(dr: np.ndarray, box: tuple[float, float]) -> np.ndarray:
    L = np.asarray(box, dtype=np.float64)
    return dr - L * np.round(dr / L)


@dataclass
class BondOrderFrame:
    """Per-frame result: local Ψ6 (complex, N), coordination numbers (N), global |Ψ6|."""

    psi6_local: np.ndarray
    n_nn: np.ndarray
    psi6_global: complex
    mean_abs_dnn: float
    d_nn: np.ndarray


def bond_order(points: np.ndarray, box: tuple[float, float], pairs: np.ndarray | None = None) -> BondOrderFrame:
    """Ψ6,j = (1/N_nn,j) Σ_k exp(6iθ_jk) over Delaunay neighbours; Ψ6 = (1/N) Σ_j Ψ6,j."""
    p = np.asarray(points, dtype=np.float64)
    N = len(p)
    if pairs is None:
        pairs = periodic_delaunay_bonds(p, box)
    dr = minimum_image(p[pairs[:, 1]] - p[pairs[:, 0]], box)
    z = np.exp(6j * np.arctan2(dr[:, 1], dr[:, 0]))  # θ_jk + π gives the same exp(6iθ)
    dist = np.hypot(dr[:, 0], dr[:, 1])
    n_nn = np.bincount(pairs[:, 0], minlength=N) + np.bincount(pairs[:, 1], minlength=N)
    s = np.zeros(N, complex)
    np.add.at(s, pairs[:, 0], z)
    np.add.at(s, pairs[:, 1], z)
    dsum = np.bincount(pairs[:, 0], dist, N) + np.bincount(pairs[:, 1], dist, N)
    with np.errstate(invalid="ignore", divide="ignore"):
        loc = s / n_nn
        dnn = dsum / n_nn
    return BondOrderFrame(loc, n_nn, complex(loc.mean()), float(np.abs(n_nn - 6).mean()), dnn)


class BondOrder:
    """Time series of |Ψ6| and ⟨|ΔN_nn|⟩ from trajectories, freud-style.

    ``BondOrder(box).compute(positions)`` with positions (T, N, 2) fills
    ``psi6`` (T,) = |Ψ6|(t), ``defects`` (T,) = ⟨|ΔN_nn|⟩(t), ``n_nn`` (T, N),
    ``psi6_local`` (T, N) complex and ``d_nn`` (T, N) mean neighbour distances.
    """

    def __init__(self, box: tuple[float, float], workers: int | None = None):
        self.box = (float(box[0]), float(box[1]))
        self.workers = workers

    def compute(self, positions: np.ndarray) -> BondOrder:
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim == 2:
            pos = pos[None]
        workers = self.workers if self.workers is not None else min(os.cpu_count() or 1, 8)
        import multiprocessing

        if multiprocessing.current_process().daemon:  # e.g. inside a Dask worker: no child processes
            workers = 1
        if workers > 1 and len(pos) >= 2000:
            # one Qhull call per frame dominates: spread frames over processes
            from concurrent.futures import ProcessPoolExecutor

            chunks = np.array_split(pos, workers * 4)
            with ProcessPoolExecutor(workers) as ex:
                frames = [f for part in ex.map(_frames, chunks, [self.box] * len(chunks)) for f in part]
        else:
            frames = _frames(pos, self.box)
        self.psi6 = np.array([abs(f.psi6_global) for f in frames])
        self.defects = np.array([f.mean_abs_dnn for f in frames])
        self.n_nn = np.stack([f.n_nn for f in frames])
        self.psi6_local = np.stack([f.psi6_local for f in frames])
        self.d_nn = np.stack([f.d_nn for f in frames])
        return self
