"""Local bond order of one frame: coarse-grained |ψ6| and orientation θ6 per cell, and what they say of
the frame's homogeneity — solid–liquid coexistence or a polycrystal (docs/hexatic.md §3).

A phase is homogeneous; g6 and C_G average over the whole box and cannot tell a uniform state from two
coexisting ones (a box that is half crystal, half melt has a constant C_G from its crystal half) or from
grains (a 15° bicrystal turns ψ6 by 90° between its grains and g6 averages away).  The local order can:

* ``psi6_cg`` — ψ6 of each cell averaged over the cells within ``radius`` (default 2 spacings, about 15
  cells: enough to average a crystal's bond noise, short enough to resolve domains of a few spacings);
  ``order`` = |psi6_cg| (≈ 1 in a crystal, ≈ 0.1–0.3 in a melt), ``theta6`` = arg(psi6_cg)/6 [rad];
* cells are *ordered* where order ≥ ``order_min`` (0.5, between the two);
* **coexistence**: the ordered and the disordered cells are each a sizeable fraction (≥ ``min_fraction``
  = 0.15), each mostly in one connected domain over Delaunay bonds (the largest holds ≥ ``domain_share``
  = 1/2 of its population), and the domains are compact: the cells with a neighbour of the other kind
  are at most ``interface_ratio`` = 1/2 of the minority (a homogeneous state whose local order straddles
  the threshold splits into patches of the coarse-graining size, nearly all interface);
* **polycrystal**: ordered almost everywhere (≥ ``poly_ordered`` = 0.8 of the cells; the coarse-graining
  lowers the order in a band about each grain boundary), and θ6 in *grains*: the connected components of
  ordered six-fold cells over Delaunay bonds along which θ6 turns by less than ``grain_step`` = 2°
  (defects cut them, and so does a jump of θ6; a hexatic's slowly turning orientation does not), at least
  two of them ≥ ``grain_min`` = 0.1 of the cells, misoriented by ≥ ``misorientation_min`` = 5°.

Everything takes positions [δx] in a periodic box and plain arrays, and returns plain NumPy results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .neighbors import bond_order, periodic_delaunay_bonds

#: the local-order rule's parameters (docs/hexatic.md §3)
RADIUS = 2.0  # coarse-graining radius [spacings]
ORDER_MIN = 0.5
MIN_FRACTION = 0.15
DOMAIN_SHARE = 0.5
INTERFACE_RATIO = 0.5
POLY_ORDERED = 0.8
GRAIN_STEP = 2.0  # [degrees]
GRAIN_MIN = 0.1
MISORIENTATION_MIN = 5.0  # [degrees]


def _components(n: int, bonds: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Connected-component label of each of ``n`` nodes over the ``bonds`` (M, 2) where ``keep`` (M,) holds."""
    b = bonds[keep]
    g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _largest_share(labels: np.ndarray, members: np.ndarray) -> float:
    """The fraction of the ``members`` (bool mask) that lie in their largest component (0 if none)."""
    lab = labels[members]
    return float(np.bincount(lab).max() / lab.size) if lab.size else 0.0


def misorientation(theta1: float, theta2: float) -> float:
    """Angle [degrees] between two six-fold orientations [rad], in [0°, 30°]."""
    return float(np.degrees(abs(np.angle(np.exp(6j * (theta1 - theta2)))) / 6.0))


@dataclass
class LocalOrder:
    """Coarse-grained local order of one frame and its coexistence / polycrystal reading, freud-style.

    ``LocalOrder(box).compute(points, psi6_local, n_nn, bonds)`` (ψ6, coordination numbers and Delaunay bonds
    are computed when not given; ``spacing`` a [δx] defaults to the triangular lattice's of this density)
    fills:

    * ``psi6_cg`` (N,) complex, ``order`` (N,), ``theta6`` (N,) [rad], ``ordered`` (N,) bool;
    * ``ordered_fraction``; ``ordered_domain_share``, ``disordered_domain_share`` (the fraction of each
      population in its largest connected domain); ``interface_fraction`` (cells with a Delaunay neighbour
      of the other population, over N);
    * ``grain`` (N,) grain index (largest first) of the cells in a grain of ≥ ``grain_min`` N, −1 elsewhere;
      ``grain_fractions`` (K,), ``grain_orientation`` (K,) [rad] (arg Σ ψ6,j / 6 over the grain);
      ``misorientation`` [degrees] the largest between two such grains (0 with fewer than two);
    * ``coexistence``, ``polycrystal`` bool (the rule in the module docstring).

    Parameters
    ----------
    box : (Lx, Ly) [δx]
    radius : coarse-graining radius [δx] (default 2 a)
    order_min, min_fraction, domain_share, interface_ratio, poly_ordered, grain_step [degrees], grain_min,
    misorientation_min [degrees] : the rule's parameters (module docstring)
    """

    box: tuple
    radius: float | None = None
    spacing: float | None = None
    order_min: float = ORDER_MIN
    min_fraction: float = MIN_FRACTION
    domain_share: float = DOMAIN_SHARE
    interface_ratio: float = INTERFACE_RATIO
    poly_ordered: float = POLY_ORDERED
    grain_step: float = GRAIN_STEP
    grain_min: float = GRAIN_MIN
    misorientation_min: float = MISORIENTATION_MIN

    def compute(self, points, psi6_local=None, n_nn=None, bonds=None) -> LocalOrder:
        L = np.asarray(self.box, dtype=np.float64).reshape(2)
        p = np.mod(np.asarray(points, dtype=np.float64), L)
        p = np.where(p >= L, 0.0, p)
        N = len(p)
        if bonds is None:
            bonds = periodic_delaunay_bonds(p, tuple(L))
        bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        if psi6_local is None or n_nn is None:
            bo = bond_order(p, tuple(L), bonds)
            psi6_local = bo.psi6_local if psi6_local is None else psi6_local
            n_nn = bo.n_nn if n_nn is None else n_nn
        psi = np.asarray(psi6_local, dtype=np.complex128)
        n_nn = np.asarray(n_nn)
        a = float(np.sqrt(2.0 * L[0] * L[1] / (np.sqrt(3.0) * N))) if self.spacing is None else float(self.spacing)
        R = RADIUS * a if self.radius is None else float(self.radius)
        # Σ_k over |r_j − r_k| ≤ R (minimum image) of ψ6,k, self included, over the count
        tree = cKDTree(p, boxsize=L)
        M = tree.sparse_distance_matrix(tree, R, output_type="coo_matrix")
        rows = np.concatenate([M.row, np.arange(N)])
        cols = np.concatenate([M.col, np.arange(N)])
        S = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(N, N)).tocsr()
        cg = (S @ psi) / np.asarray(S.sum(axis=1)).ravel()
        order = np.abs(cg)
        theta = np.angle(cg) / 6.0
        ordered = order >= self.order_min
        same = ordered[bonds[:, 0]] == ordered[bonds[:, 1]]
        lab = _components(N, bonds, same)
        interface = np.zeros(N, bool)
        interface[bonds[~same].ravel()] = True
        f_o = float(ordered.mean())
        share_o = _largest_share(lab, ordered)
        share_d = _largest_share(lab, ~ordered)
        minority = min(f_o, 1.0 - f_o)
        self.coexistence = bool(
            minority >= self.min_fraction
            and share_o >= self.domain_share
            and share_d >= self.domain_share
            and interface.mean() <= self.interface_ratio * minority
        )
        # grains: ordered six-fold cells joined where θ6 turns by less than grain_step
        good = ordered & (n_nn == 6)
        dth = np.degrees(np.abs(np.angle(np.exp(6j * (theta[bonds[:, 0]] - theta[bonds[:, 1]])))) / 6.0)
        glab = _components(N, bonds, good[bonds[:, 0]] & good[bonds[:, 1]] & (dth < self.grain_step))
        glab = np.where(good, glab, -1)
        sizes = np.bincount(glab[glab >= 0], minlength=1)
        big = np.flatnonzero(sizes >= self.grain_min * N)
        big = big[np.argsort(-sizes[big], kind="stable")]
        remap = np.full(len(sizes), -1)
        remap[big] = np.arange(len(big))
        self.grain = np.where(glab >= 0, remap[np.maximum(glab, 0)], -1)
        self.grain_fractions = sizes[big] / N
        # from the cells' own ψ6: the coarse-grained one mixes in the neighbouring grain near a boundary
        self.grain_orientation = np.array([np.angle(np.sum(psi[glab == k])) / 6.0 for k in big])
        mis = [
            misorientation(t1, t2)
            for i, t1 in enumerate(self.grain_orientation)
            for t2 in self.grain_orientation[i + 1 :]
        ]
        self.misorientation = max(mis) if mis else 0.0
        self.polycrystal = bool(
            f_o >= self.poly_ordered and len(big) >= 2 and self.misorientation >= self.misorientation_min
        )
        self.psi6_cg = cg
        self.order = order
        self.theta6 = theta
        self.ordered = ordered
        self.ordered_fraction = f_o
        self.ordered_domain_share = share_o
        self.disordered_domain_share = share_d
        self.interface_fraction = float(interface.mean())
        self.radius_used = R
        self.N = N
        return self
