"""Periodic Delaunay neighbours, bond-orientational order Ψ6 and coordination defects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay


def periodic_delaunay_bonds(points: np.ndarray, box: tuple[float, float], margin: float | None = None) -> np.ndarray:
    """Unique neighbour pairs (M, 2), i < j, of the Delaunay triangulation in a periodic box.

    The points are padded with their periodic images within ``margin`` of the box
    (default: 3 mean spacings, which holds every Delaunay edge of a dense packing);
    an edge is kept when at least one end is an original point, and mapped back
    to the original indices.

    Parameters
    ----------
    points : (N, 2) positions [δx], any unwrapped values
    box : (Lx, Ly) [δx]
    """
    Lx, Ly = float(box[0]), float(box[1])
    p = np.mod(np.asarray(points, dtype=np.float64), [Lx, Ly])
    N = len(p)
    if margin is None:
        margin = 3.0 * np.sqrt(Lx * Ly / max(N, 1))
    margin = min(margin, Lx, Ly)
    imgs, idx = [p], [np.arange(N)]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            q = p + [sx * Lx, sy * Ly]
            keep = (q[:, 0] > -margin) & (q[:, 0] < Lx + margin) & (q[:, 1] > -margin) & (q[:, 1] < Ly + margin)
            imgs.append(q[keep])
            idx.append(np.nonzero(keep)[0])
    allp = np.concatenate(imgs)
    allidx = np.concatenate(idx)
    tri = Delaunay(allp)
    s = tri.simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    e = e[(e[:, 0] < N) | (e[:, 1] < N)]
    a, b = allidx[e[:, 0]], allidx[e[:, 1]]
    a, b = np.minimum(a, b), np.maximum(a, b)
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    return pairs[pairs[:, 0] != pairs[:, 1]]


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


def bond_order(points: np.ndarray, box: tuple[float, float]) -> BondOrderFrame:
    """Ψ6,j = (1/N_nn,j) Σ_k exp(6iθ_jk) over Delaunay neighbours; Ψ6 = (1/N) Σ_j Ψ6,j."""
    p = np.asarray(points, dtype=np.float64)
    N = len(p)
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

    def __init__(self, box: tuple[float, float]):
        self.box = (float(box[0]), float(box[1]))

    def compute(self, positions: np.ndarray) -> BondOrder:
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim == 2:
            pos = pos[None]
        frames = [bond_order(p, self.box) for p in pos]
        self.psi6 = np.array([abs(f.psi6_global) for f in frames])
        self.defects = np.array([f.mean_abs_dnn for f in frames])
        self.n_nn = np.stack([f.n_nn for f in frames])
        self.psi6_local = np.stack([f.psi6_local for f in frames])
        self.d_nn = np.stack([f.d_nn for f in frames])
        return self
