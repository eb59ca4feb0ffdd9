"""Burgers vectors of defect clusters, and which dislocations are bound in pairs (docs/hexatic.md §5).

KTHNY's hexatic needs *free* dislocations: a crystal's thermal defects come as bound pairs (a 5–7–5–7
quartet, two dislocations of opposite Burgers vectors side by side, or two 5–7 pairs a few spacings apart),
which soften the crystal but leave its positional order quasi-long-ranged.  The coordination charge
Σ(6 − N_nn) of a cluster cannot tell them apart (a single 5–7 dislocation is as neutral as a quartet); its
Burgers vector can:

* each Delaunay triangle with a defective corner belongs to the cluster of that corner (the first, where
  two clusters meet); a cluster's triangles cover it and the ring of six-fold cells around it;
* each of their edges is mapped onto the ideal lattice vector nearest its direction, a (cos, sin)(θ + nπ/3),
  with a the spacing and θ the cluster's reference orientation, arg Σ ψ̄6/6 over its cells of the
  coarse-grained ψ6 (:class:`~warp_pf.analysis.local_order.LocalOrder`): one reference for the whole
  cluster, so that every mapped vector is a vector of one ideal lattice (the lattice near a core turns by
  b/(2π r), 9° one spacing away, which per-bond references would add up as a closure error);
* a triangle's *Burgers content* is minus the sum of its three mapped edges, counterclockwise (0 for a
  triangle of the ideal lattice); inner edges cancel, so a cluster's Burgers vector, the sum of its
  triangles' contents, is the closure failure of the Burgers circuit through the ring around it (FS/RH:
  b = start − finish of the circuit mapped onto the ideal lattice), an integer combination of lattice vectors;
* clusters with |b| ≥ a/2 are dislocations (or groups of them); a dislocation is *bound* where a Burgers
  circuit around a disk about its centre closes, for a radius of 1.5 a, 2 a, … up to ``bind_range``
  (default 3 a): the content of all triangles whose centroids lie in the disk, mapped at the cluster's
  reference, is below a/2 (a circuit through another core may fail to close where a smaller one did): its
  opposite is within 3 a, as another cluster or as strain that no coordination defect marks (a 5–7 pair
  whose partner is a sheared patch of six-fold cells); otherwise it is *free*.

A cluster whose content is below a/2 (a quartet, any neutral group) holds no net dislocation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from .hexatic import DefectClusters
from .local_order import LocalOrder
from .neighbors import _padded, _reach, minimum_image

BIND_RANGE = 3.0  # [spacings]


def periodic_triangles(points: np.ndarray, box) -> tuple[np.ndarray, np.ndarray]:
    """The faces of the periodic Delaunay triangulation, each once: vertex indices (M, 3), counterclockwise,
    and the edge vectors (M, 3, 2) [δx] v1 − v0, v2 − v1, v0 − v2 as they lie in the plane (no minimum-image
    ambiguity, whatever the triangle's size).

    As :func:`~warp_pf.analysis.neighbors.periodic_delaunay_bonds`: the points padded with their images within
    a margin (1.5 spacings, doubled until no kept circumcircle reaches past it); a face is kept in the one
    image whose centroid lies in the box."""
    L = np.asarray(box, dtype=np.float64).reshape(2)
    p = np.mod(np.asarray(points, dtype=np.float64), L)
    N = len(p)
    m = min(1.5 * np.sqrt(L[0] * L[1] / max(N, 1)), L[0], L[1])
    while True:
        ap, ai = _padded(p, (L[0], L[1]), m)
        s = Delaunay(ap).simplices
        s = s[(s < N).any(axis=1)]
        if _reach(ap, s, (L[0], L[1])) <= m or m >= max(L):
            break
        m = min(2.0 * m, max(L))
    c = ap[s].mean(axis=1)
    s = s[np.all((c >= 0) & (c < L), axis=1)]
    v = ap[s]
    e = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)
    cross = e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0]
    flip = cross < 0
    s[flip] = s[flip][:, ::-1]
    v = ap[s]
    e = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)
    return ai[s], e


def burgers_content(edges: np.ndarray, ref: np.ndarray, spacing: float) -> np.ndarray:
    """Burgers content (M, 2) [δx] of each triangle: −Σ of its counterclockwise edges (M, 3, 2) mapped onto
    the ideal lattice of spacing ``spacing`` [δx] turned by ``ref`` (M,) [rad]."""
    ref = np.asarray(ref, float)[:, None]
    phi = np.arctan2(edges[..., 1], edges[..., 0])
    n = np.rint((phi - ref) / (np.pi / 3.0))
    ang = ref + n * np.pi / 3.0
    ideal = spacing * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    return -ideal.sum(axis=1)


def _centroids(tri: np.ndarray, edges: np.ndarray, p: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Centroids (M, 2) of the triangles, from their first corner and their edges (so a triangle across the
    box edge has its centroid where it lies, then wrapped)."""
    return np.mod(p[tri[:, 0]] + (2.0 * edges[:, 0] + edges[:, 1]) / 3.0, L)


@dataclass
class Dislocations:
    """Burgers vectors of a frame's defect clusters and their pairing, freud-style.

    ``Dislocations(box).compute(points, clusters, local)`` with the frame's :class:`DefectClusters` and
    :class:`LocalOrder` (computed when not given) fills:

    * ``burgers`` (K, 2) [δx] per cluster (the clusters' order); ``dislocation`` (K,) |b| ≥ a/2;
    * ``screened`` (K, 2) [δx] the content within ``bind_range`` of each cluster; ``bound``, ``free`` (K,) bool;
    * ``n_dislocations``, ``n_bound``, ``n_free``; ``n_neutral`` clusters without net b;
    * ``n_disclinations`` clusters of non-zero charge Σ(6 − N_nn);
    * ``centre`` (K, 2) each cluster's centre [δx] (mean of its cells, unwrapped about its first cell);
    * ``reference`` (K,) each cluster's reference orientation [rad].

    Parameters
    ----------
    box : (Lx, Ly) [δx]
    bind_range : largest separation [δx] of a bound pair (default 3 a)
    spacing : a [δx] (default: the triangular lattice's of this density)
    """

    box: tuple
    bind_range: float | None = None
    spacing: float | None = None

    def compute(self, points, clusters: DefectClusters | None = None, local: LocalOrder | None = None) -> Dislocations:
        L = np.asarray(self.box, dtype=np.float64).reshape(2)
        p = np.mod(np.asarray(points, dtype=np.float64), L)
        N = len(p)
        a = float(np.sqrt(2.0 * L[0] * L[1] / (np.sqrt(3.0) * N))) if self.spacing is None else float(self.spacing)
        if clusters is None:
            clusters = DefectClusters(tuple(L)).compute(p)
        if local is None:
            local = LocalOrder(tuple(L), spacing=a).compute(p, n_nn=clusters.n_nn)
        tri, edges = periodic_triangles(p, L)
        K = len(clusters.sizes)
        cl = clusters.cluster[tri]  # (M, 3), −1 for six-fold corners
        first = np.where(cl >= 0, cl, K).min(axis=1)
        own = first < K
        ref = np.array([np.angle(local.psi6_cg[m].sum()) / 6.0 for m in clusters.members])
        burgers = np.zeros((K, 2))
        if own.any():
            np.add.at(burgers, first[own], burgers_content(edges[own], ref[first[own]], a))
        centre = np.zeros((K, 2))
        for i, m in enumerate(clusters.members):
            d = minimum_image(p[m] - p[m[0]], tuple(L))
            centre[i] = np.mod(p[m[0]] + d.mean(axis=0), L)
        mag = np.hypot(burgers[:, 0], burgers[:, 1])
        disl = mag >= 0.5 * a
        R = BIND_RANGE * a if self.bind_range is None else float(self.bind_range)
        screened = np.zeros((K, 2))
        if disl.any():
            cen = _centroids(tri, edges, p, L)
            tree = cKDTree(np.where(cen >= L, 0.0, cen), boxsize=L)
            for i in np.flatnonzero(disl):
                # circuits of growing radius up to R: the first that closes binds (one that passes through
                # another core may not close at R itself)
                for rad in np.arange(1.5 * a, R + 1e-9 * a, 0.5 * a) if R >= 1.5 * a else [R]:
                    sel = tree.query_ball_point(centre[i], rad)
                    screened[i] = burgers_content(edges[sel], np.full(len(sel), ref[i]), a).sum(axis=0)
                    if np.hypot(*screened[i]) < 0.5 * a:
                        break
        closed = np.hypot(screened[:, 0], screened[:, 1]) < 0.5 * a
        self.burgers = burgers
        self.dislocation = disl
        self.screened = screened
        self.bound = disl & closed
        self.free = disl & ~closed
        self.centre = centre
        self.reference = ref
        self.n_dislocations = int(disl.sum())
        self.n_bound = int(self.bound.sum())
        self.n_free = int(self.free.sum())
        self.n_neutral = int(np.sum(~disl))
        self.n_disclinations = int(np.sum(clusters.charge != 0))
        self.spacing_used = a
        return self
