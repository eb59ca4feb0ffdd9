"""Hexatic order and defect percolation: g6(r), C_G(r) and their decay, χ6 and U6, defect clusters.

The observables of two-dimensional melting in their standard forms (Bernard & Krauth, PRL 107,
155704 (2011); Digregorio et al., PRL 121, 098003 (2018)); definitions in docs/model.md §10,
choices, test configurations and results in docs/hexatic.md.  Everything takes positions [δx] in a
periodic box (Lx, Ly) [δx] and plain arrays, and returns plain NumPy results:

* :class:`Correlations` — the bond-orientational correlation g6(r) = ⟨ψ6(r_j) ψ6*(r_k)⟩ and the
  translational correlation C_G(r) = ⟨exp(iG·(r_j − r_k))⟩ over pairs at distance r (minimum
  image, r ≤ min(Lx, Ly)/2), with G at the peaks of S(q) (:func:`bragg_peaks`), and g(r);
* :func:`fit_decay` — exponential, algebraic or constant, and :func:`kthny_phase`, the phase the
  pair of decays implies (solid, hexatic, liquid);
* :func:`order_statistics` — χ6 = N(⟨|Ψ6|²⟩ − ⟨|Ψ6|⟩²) and the Binder cumulant of a |Ψ6| series,
  :func:`size_exponent` — how a quantity grows with N;
* :class:`DefectClusters` — connected components of non-six-fold cells over Delaunay bonds,
  their size distribution, topological charge and whether they wrap around the periodic box.

* :func:`size_dependence` — per d, the largest χ6 over Pe at each N of a table and its exponent.

``python -m warp_pf.reports.hexatic RESULTS_DIR`` applies all of it to a sweep
(:mod:`warp_pf.reports.hexatic`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from .neighbors import BondOrder, minimum_image, periodic_delaunay_bonds

#: KTHNY bounds: the hexatic phase has η6 ≤ 1/4 (η6 = 1/4 at the hexatic–liquid transition), the
#: solid η_G ≤ 1/3 (at the solid–hexatic transition, for the first Bragg peak)
ETA6_MAX = 0.25
ETAG_MAX = 1.0 / 3.0


def _box(box) -> np.ndarray:
    L = np.asarray(box, dtype=np.float64).reshape(2)
    if np.any(L <= 0):
        raise ValueError(f"box {tuple(L)}: sides must be positive")
    return L


def _wrapped(points: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Points in [0, L) (cKDTree's periodic box refuses a coordinate equal to L)."""
    p = np.mod(np.asarray(points, dtype=np.float64), L)
    return np.where(p >= L, 0.0, p)


def mean_spacing(n_points: int, box) -> float:
    """Spacing a [δx] of the triangular lattice with ``n_points`` points in ``box``: area/point = √3 a²/2."""
    L = _box(box)
    return float(np.sqrt(2.0 * L[0] * L[1] / (np.sqrt(3.0) * n_points)))


# ---------------------------------------------------------------------- S(q) and its Bragg peaks
def _density_grid(p: np.ndarray, L: np.ndarray, h: float, weights=None) -> np.ndarray:
    """Σ_j w_j δ(x − x_j) on a periodic grid of cells ≤ h, nearest cell, (Mx, My)."""
    M = np.maximum(1, np.ceil(L / h)).astype(int)
    ij = np.floor(p / L * M).astype(np.int64) % M
    flat = ij[:, 0] * M[1] + ij[:, 1]
    w = np.ones(len(p)) if weights is None else weights
    if np.iscomplexobj(w):
        g = np.bincount(flat, w.real, M[0] * M[1]) + 1j * np.bincount(flat, w.imag, M[0] * M[1])
    else:
        g = np.bincount(flat, w, M[0] * M[1]).astype(np.float64)
    return g.reshape(M[0], M[1])


def _exact_s(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """S(q) = |Σ_j exp(i q·r_j)|² / N for a few wave vectors q (K, 2)."""
    rho = np.exp(1j * (p @ q.T)).sum(axis=0)
    return np.abs(rho) ** 2 / len(p)


@dataclass
class BraggPeaks:
    """The first Bragg peaks of one configuration.

    G : (3, 2) wave vectors [1/δx] at the S(q) maxima of the first shell, about 60° apart (the other
        three of the six are −G); allowed wave vectors of the box, q = 2π (m/Lx, n/Ly), so
        exp(iG·r) is periodic;
    S : (3,) S(G); q0 : |G| of the ideal triangular lattice of this density [1/δx].
    """

    G: np.ndarray
    S: np.ndarray
    q0: float


def bragg_peaks(points: np.ndarray, box, spacing: float | None = None, width: float = 0.2) -> BraggPeaks:
    """The three first-shell Bragg peaks of S(q) (SM's structure factor, docs/hexatic.md §2).

    S(q) is first computed on every allowed wave vector at once from the FFT of the density on a
    grid of cells ≤ a/8 (a the spacing; nearest-cell deposit, which damps S by < 4 % at the first
    shell but does not move its maxima), searched in the shell (1 ± ``width``) q0 with
    q0 = 4π/(√3 a); each maximum is then refined by the exact sum over the 5 × 5 allowed wave
    vectors around it.  The first peak is the largest in the shell, the second and third the
    largest within ±15° of it rotated by 60° and 120°.

    Parameters
    ----------
    points : (N, 2) positions [δx]
    box : (Lx, Ly) [δx]
    spacing : lattice spacing a [δx] (default: that of a triangular lattice of this density)
    """
    L = _box(box)
    p = _wrapped(points, L)
    N = len(p)
    a = mean_spacing(N, L) if spacing is None else float(spacing)
    q0 = 4.0 * np.pi / (np.sqrt(3.0) * a)
    rho = np.fft.fft2(_density_grid(p, L, a / 8.0))
    S = np.abs(rho) ** 2 / N
    M = np.array(S.shape)
    m = np.fft.fftfreq(M[0]) * M[0]
    n = np.fft.fftfreq(M[1]) * M[1]
    qx, qy = 2 * np.pi * m[:, None] / L[0], 2 * np.pi * n[None, :] / L[1]
    qx, qy = np.broadcast_to(qx, S.shape), np.broadcast_to(qy, S.shape)
    k = np.hypot(qx, qy)
    ang = np.arctan2(qy, qx)
    shell = (k >= (1 - width) * q0) & (k <= (1 + width) * q0)
    if not shell.any():
        raise ValueError(f"no allowed wave vector of box {tuple(L)} near the first shell |q| = {q0:.3g}")
    offs = np.array([(i, j) for i in range(-2, 3) for j in range(-2, 3)], float)
    Gs, Ss = [], []
    phi1 = None
    for rot in (0.0, np.pi / 3, 2 * np.pi / 3):
        mask = shell.copy()
        if phi1 is not None:
            dphi = np.angle(np.exp(1j * (ang - phi1 - rot)))
            # q and −q have the same S: accept either orientation of the sector
            dphi = np.minimum(np.abs(dphi), np.pi - np.abs(dphi))
            mask &= dphi <= np.radians(15.0)
            if not mask.any():
                mask = shell
        idx = np.unravel_index(np.argmax(np.where(mask, S, -1.0)), S.shape)
        c = np.array([m[idx[0]], n[idx[1]]])
        cand = (c + offs) * 2 * np.pi / L
        s = _exact_s(p, cand)
        best = int(np.argmax(s))
        Gs.append(cand[best])
        Ss.append(s[best])
        if phi1 is None:
            phi1 = float(np.arctan2(cand[best][1], cand[best][0]))
    return BraggPeaks(np.array(Gs), np.array(Ss), float(q0))


# ---------------------------------------------------------------------- pair sums
def _pair_sums_tree(p, L, weights, edges):
    """Σ over ordered pairs j ≠ k with r_jk in (edges[i-1], edges[i]] of w_j w_k*, per weight; and the count."""
    tree = cKDTree(p, boxsize=L)
    counts = tree.count_neighbors(tree, edges, cumulative=False)[1:].astype(np.float64)
    sums = []
    for w in weights:
        if np.iscomplexobj(w):
            re = tree.count_neighbors(tree, edges, weights=(w.real, w.real), cumulative=False)[1:]
            im = tree.count_neighbors(tree, edges, weights=(w.imag, w.imag), cumulative=False)[1:]
            sums.append(np.asarray(re, np.float64) + np.asarray(im, np.float64))
        else:
            sums.append(np.asarray(tree.count_neighbors(tree, edges, weights=(w, w), cumulative=False)[1:], float))
    return counts, sums


def _pair_sums_grid(p, L, weights, edges, h):
    """The same sums from FFT autocorrelations of the weights on a periodic grid of cells ≤ h.

    Pair separations are those of the grid cells the two points fall in (error < h√2 per pair);
    the self terms (separation 0) are removed exactly."""
    nb = len(edges) - 1
    dr = edges[1] - edges[0]
    fields = [None] + list(weights)
    out = []
    rbin = None
    for w in fields:
        g = _density_grid(p, L, h, w)
        F = np.fft.fft2(g)
        C = np.fft.ifft2(F * np.conj(F)).real
        C[0, 0] -= len(p) if w is None else float(np.sum(np.abs(w) ** 2))
        if rbin is None:
            M = np.array(g.shape)
            dx = np.fft.fftfreq(M[0]) * L[0]
            dy = np.fft.fftfreq(M[1]) * L[1]
            r = np.hypot(dx[:, None], dy[None, :])
            rbin = np.floor(r / dr).astype(np.int64).ravel()
            keep = rbin < nb
            rbin = rbin[keep]
        out.append(np.bincount(rbin, C.ravel()[keep], nb))
    # the counts are integers up to the FFT's rounding (≈ 1e-13): an empty bin must stay empty
    return np.rint(out[0]), out[1:]


@dataclass
class Correlations:
    """g(r), g6(r) and C_G(r) of one or several frames, freud-style.

    ``Correlations(box, dr=4.0).compute(points, psi6_local)`` with points (N, 2) or (T, N, 2)
    [δx] and local ψ6 (N,) or (T, N) complex (computed from the periodic Delaunay bonds when not
    given) fills, for bins of width ``dr`` [δx] up to ``r_max`` (default min(Lx, Ly)/2):

    * ``r`` (B,) bin centres [δx]; ``pair_counts`` (B,) ordered pairs per frame;
    * ``g`` (B,) the radial distribution, pairs / (N ρ × annulus area);
    * ``g6`` (B,) = Σ_{pairs in bin} Re ψ6,j ψ6,k* / pairs: 1 for a perfect lattice;
    * ``C_G`` (B,) = Σ_{pairs in bin} Re exp(iG·(r_j − r_k)) / pairs, averaged over the three
      first-shell peaks ``G`` of each frame (:func:`bragg_peaks`): 1 for a perfect lattice;
    * ``G`` (T, 3, 2) the peaks used, ``S_G`` (T, 3) their S(G).

    Frames are pooled pair by pair (the sums over all frames over the counts over all frames); each frame's
    own sums are kept, so :meth:`coarse` can pool any weighting of the frames (a bootstrap resample).

    The grid estimator rounds separations to its cells, which moves pairs between neighbouring fine bins
    of a crystal's shells (by up to 0.25 in g(r) against exact pairs); its windows of one spacing are
    accurate.  So below ``exact_range`` the fine bins are summed over exact pair distances by either
    method, and beyond it ``method="grid"`` leaves the fine ``g``, ``g6``, ``C_G`` and ``pair_counts`` NaN
    (their sums still feed the windows of :meth:`coarse`).

    Parameters
    ----------
    box : (Lx, Ly) [δx]
    dr : bin width [δx] (default a/4 of the first frame)
    r_max : largest distance [δx], at most min(Lx, Ly)/2 (beyond it the minimum image is not unique)
    method : ``"pairs"`` exact pair distances (scipy's periodic cKDTree, O(pairs)), ``"grid"`` FFT
        autocorrelations on a grid of cells ≤ ``grid`` (O(Lx Ly log), separations to < grid·√2),
        ``"auto"``: pairs up to 3000 points, grid beyond
    grid : grid cell [δx] for ``method="grid"`` (default a/16: 1 δx at the paper's spacing 16)
    translational : also compute C_G (needs the S(q) peak search)
    exact_range : distance [δx] below which the fine bins are exact pair sums whatever the method (default
        4.5 a: a window edge, where a liquid's g6 has long reached the noise; O(N × 73) pairs)
    """

    box: tuple
    dr: float | None = None
    r_max: float | None = None
    method: str = "auto"
    grid: float | None = None
    translational: bool = True
    exact_range: float | None = None
    r: np.ndarray = field(init=False, repr=False)

    def compute(self, points: np.ndarray, psi6_local: np.ndarray | None = None) -> Correlations:
        L = _box(self.box)
        P = np.asarray(points, dtype=np.float64)
        if P.ndim == 2:
            P = P[None]
        T, N = P.shape[:2]
        if psi6_local is None:
            psi6_local = BondOrder(tuple(L), workers=1).compute(P).psi6_local
        psi = np.asarray(psi6_local, dtype=np.complex128).reshape(T, N)
        a = mean_spacing(N, L)
        dr = self.dr if self.dr is not None else a / 4.0
        r_max = min(L) / 2.0 if self.r_max is None else float(self.r_max)
        if not 0 < r_max <= min(L) / 2.0 + 1e-9:
            raise ValueError(f"r_max = {r_max}: allowed (0, min(Lx, Ly)/2 = {min(L) / 2:g}]")
        nb = int(np.floor(r_max / dr + 1e-9))
        edges = dr * np.arange(nb + 1)
        method = self.method
        if method == "auto":
            method = "pairs" if N <= 3000 else "grid"
        if method not in ("pairs", "grid"):
            raise ValueError(f"method = {self.method!r}: allowed 'auto', 'pairs', 'grid'")
        h = a / 16.0 if self.grid is None else float(self.grid)
        # fine bins below this edge index are exact pair sums (a bin edge, so no bin is split)
        r_exact = 4.5 * a if self.exact_range is None else float(self.exact_range)
        n_exact = nb if method == "pairs" else min(nb, int(np.floor(r_exact / dr + 1e-9)))
        cnt = np.zeros((T, nb))
        s6 = np.zeros((T, nb))
        sG = np.zeros((T, nb))
        Gs, SG = [], []
        for t in range(T):
            p = _wrapped(P[t], L)
            weights = [psi[t]]
            if self.translational:
                pk = bragg_peaks(p, L)
                Gs.append(pk.G)
                SG.append(pk.S)
                weights += [np.exp(1j * (p @ g)) for g in pk.G]
            if method == "pairs":
                c, s = _pair_sums_tree(p, L, weights, edges)
            else:
                c, s = _pair_sums_grid(p, L, weights, edges, h)
                if n_exact > 0:
                    ce, se = _pair_sums_tree(p, L, weights, edges[: n_exact + 1])
                    c[:n_exact] = ce
                    for sk, sek in zip(s, se, strict=True):
                        sk[:n_exact] = sek
            cnt[t] = c
            s6[t] = s[0]
            if self.translational:
                sG[t] = sum(s[1:]) / len(pk.G)
        #: per-frame sums (T, B): pair counts, Σ Re ψ6ψ6*, Σ Re e^{iG·Δr} (None without C_G)
        self.frame_sums = (cnt, s6, sG if self.translational else None)
        tot = (cnt.sum(axis=0), s6.sum(axis=0), sG.sum(axis=0) if self.translational else None)
        self._sums = tot
        self.g6, self.C_G = self._ratios(*tot)
        self.r_edges = edges
        self.r = 0.5 * (edges[1:] + edges[:-1])
        self.pair_counts = tot[0] / T
        rho = N / (L[0] * L[1])
        self.g = self.pair_counts / (N * rho * np.pi * (edges[1:] ** 2 - edges[:-1] ** 2))
        self.n_exact = n_exact
        if n_exact < nb:  # the grid's fine bins: not to be read (their windows are fine)
            for arr in (self.g6, self.C_G, self.pair_counts, self.g):
                if arr is not None:
                    arr[n_exact:] = np.nan
        self.G = np.array(Gs) if Gs else None
        self.S_G = np.array(SG) if SG else None
        self.spacing = a
        self.r_max = float(edges[-1])
        self.frames = T
        self.method_used = method
        self.n_points = N
        return self

    @staticmethod
    def _ratios(cnt, s6, sG):
        with np.errstate(invalid="ignore", divide="ignore"):
            g6 = np.where(cnt > 0, s6 / cnt, np.nan)
            cg = None if sG is None else np.where(cnt > 0, sG / cnt, np.nan)
        return g6, cg

    def pooled(self, frame_weights: np.ndarray | None = None) -> tuple:
        """(counts, Σ g6 terms, Σ C_G terms) over the frames with weights ``frame_weights`` (T,) (default 1 each):
        a bootstrap resample is a weighting by how often each frame was drawn."""
        if frame_weights is None:
            return self._sums
        w = np.asarray(frame_weights, float)
        cnt, s6, sG = self.frame_sums
        return (w @ cnt, w @ s6, None if sG is None else w @ sG)

    def fine(self, frame_weights: np.ndarray | None = None, exact_only: bool = True) -> dict:
        """The fine bins pooled with ``frame_weights``: r, g6, C_G (or None), pair counts per frame; beyond the
        exact range NaN unless ``exact_only`` is False."""
        cnt, s6, sG = self.pooled(frame_weights)
        g6, cg = self._ratios(cnt, s6, sG)
        if exact_only and self.n_exact < len(cnt):
            g6 = g6.copy()
            g6[self.n_exact :] = np.nan
            if cg is not None:
                cg = cg.copy()
                cg[self.n_exact :] = np.nan
        nw = self.frames if frame_weights is None else float(np.sum(frame_weights))
        return {"r": self.r, "g6": g6, "C_G": cg, "pair_counts": cnt / max(nw, 1e-300)}

    def coarse(self, width: float | None = None, start: float | None = None, frame_weights=None) -> dict:
        """g6 and C_G re-binned, pair by pair, into windows of ``width`` [δx] (default one spacing a)
        starting at ``start`` (default a/2); a window that r_max would cut is left out.

        Binned by the pairs' actual distances, the correlations of a crystal ripple with the shells of
        g(r): a pair displaced into the gap between two shells is a pair whose separation moved, and its
        G·Δr with it.  Windows of one spacing average over the shells; the decay fits use them.
        Returns r (window centres, pair-weighted mean r), g6, C_G (or None) and pair counts (per frame);
        ``frame_weights`` (T,) pools the frames with those weights (:meth:`pooled`)."""
        a = self.spacing
        w = a if width is None else float(width)
        r0 = a / 2 if start is None else float(start)
        cnt, s6, sG = self.pooled(frame_weights)
        k = np.floor((self.r - r0) / w).astype(int)
        # whole windows only: a last window cut by r_max would average fewer shells than the others
        ok = (k >= 0) & (r0 + (k + 1) * w <= self.r_edges[-1] + 1e-9)
        nb = int(k[ok].max()) + 1 if ok.any() else 0
        kk = k[ok]
        c = np.bincount(kk, cnt[ok], nb)
        rm = np.bincount(kk, cnt[ok] * self.r[ok], nb)
        s6c = np.bincount(kk, s6[ok], nb)
        sGc = None if sG is None else np.bincount(kk, sG[ok], nb)
        g6, cg = self._ratios(c, s6c, sGc)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(c > 0, rm / c, r0 + (np.arange(nb) + 0.5) * w)
        nw = self.frames if frame_weights is None else float(np.sum(frame_weights))
        return {"r": r, "g6": g6, "C_G": cg, "pair_counts": c / max(nw, 1e-300)}


# ---------------------------------------------------------------------- decay of a correlation
@dataclass
class DecayFit:
    """How a correlation c(r) decays over [r_lo, r_hi], from fits of log c.

    kind : ``"exponential"`` (c ∝ exp(−r/ξ): short-range order), ``"algebraic"`` (c ∝ r^−η:
        quasi-long-range order), ``"constant"`` (the power fit's η below ``flat``: long-range order),
        or ``"undetermined"`` (no bin to fit: a box under about two spacings)
    eta : exponent of the power-law fit; xi : length of the exponential fit [δx]
    plateau : mean of c over the range
    rss_exponential, rss_algebraic : residual sums of squares of log c about each fit
    r_lo, r_hi : the range used [δx]; n_points : bins used
    floor_reached : c fell to ``floor`` inside the range (the fit stops there)
    """

    kind: str
    eta: float
    xi: float
    plateau: float
    rss_exponential: float
    rss_algebraic: float
    r_lo: float
    r_hi: float
    n_points: int
    floor_reached: bool

    def to_dict(self, prefix: str = "") -> dict:
        return {f"{prefix}{k}": v for k, v in self.__dict__.items()}


def fit_decay(
    r: np.ndarray,
    c: np.ndarray,
    r_min: float | None = None,
    r_max: float | None = None,
    floor: float = 0.02,
    flat: float = 0.02,
) -> DecayFit:
    """Classify the decay of a correlation c(r) (docs/hexatic.md §3).

    Over r ∈ [r_min, r_max] (bins with a value), up to the first bin where c ≤ ``floor`` (the noise
    of one frame's binned correlation: beyond it log c means nothing), two straight lines are fitted
    by least squares: log c against r (exponential, slope −1/ξ) and log c against log r (algebraic,
    slope −η).  The decay is constant if η < ``flat`` (over a decade of r it falls by < 5 %: within
    one frame's scatter); exponential if that line fits better and ξ is shorter than the range (a
    correlation length beyond the largest distance fitted cannot be told from a power law in this
    box); algebraic otherwise.  A curve that reaches the floor with fewer than three bins left is
    exponential (an algebraic decay with η ≤ 1/4 cannot fall to 2 % inside min(L)/2); one with fewer
    than three bins that does not is undetermined.

    Parameters
    ----------
    r : (B,) bin centres [δx]; c : (B,) correlation (NaN where a bin is empty)
    r_min, r_max : fit range [δx] (default: all bins with a value)
    floor : smallest value used; flat : η below which the decay is constant
    """
    r = np.asarray(r, float)
    c = np.asarray(c, float)
    ok = np.isfinite(c)
    nan = float("nan")
    if not ok.any():  # e.g. a box smaller than two spacings: no window to fit
        return DecayFit("undetermined", nan, nan, nan, nan, nan, nan, nan, 0, False)
    lo = r[ok].min() if r_min is None else float(r_min)
    hi = r[ok].max() if r_max is None else float(r_max)
    sel = ok & (r >= lo) & (r <= hi)
    rr, cc = r[sel], c[sel]
    below = np.flatnonzero(cc <= floor)
    floor_reached = below.size > 0
    if floor_reached:
        rr, cc = rr[: below[0]], cc[: below[0]]
    if len(rr) < 3:
        if not floor_reached:  # too few windows to tell anything (a box of two or three spacings)
            plateau = float(np.mean(cc)) if len(cc) else nan
            return DecayFit("undetermined", nan, nan, plateau, nan, nan, lo, hi, len(rr), False)
        xi = nan
        if len(rr) == 2:
            xi = float((rr[1] - rr[0]) / np.log(cc[0] / cc[1])) if cc[0] > cc[1] else nan
        return DecayFit("exponential", nan, xi, float(np.mean(cc)) if len(cc) else nan, nan, nan, lo, hi, len(rr), True)
    y = np.log(cc)
    pe = np.polyfit(rr, y, 1)
    pa = np.polyfit(np.log(rr), y, 1)
    rss_e = float(np.sum((np.polyval(pe, rr) - y) ** 2))
    rss_a = float(np.sum((np.polyval(pa, np.log(rr)) - y) ** 2))
    eta = float(-pa[0])
    xi = float(-1.0 / pe[0]) if pe[0] < 0 else float("inf")
    if eta < flat:
        kind = "constant"
    elif rss_e < rss_a and xi < rr[-1]:
        kind = "exponential"
    else:
        # an exponential whose ξ exceeds the range cannot be told from a power law in this box: quasi-long-range
        kind = "algebraic"
    return DecayFit(
        kind, eta, xi, float(np.mean(cc)), rss_e, rss_a, float(rr[0]), float(rr[-1]), len(rr), floor_reached
    )


def kthny_phase(g6: DecayFit, cg: DecayFit | None, eta6_max: float = ETA6_MAX, etag_max: float = ETAG_MAX) -> str:
    """The phase the two decays imply (KTHNY; Bernard & Krauth 2011, Digregorio et al. 2018).

    solid: C_G constant or algebraic with η_G ≤ 1/3 (quasi-long-range positional order) and g6
    long-ranged; hexatic: g6 constant or algebraic with η6 ≤ 1/4, C_G short-ranged; liquid: g6
    exponential, or algebraic with η6 > 1/4.  Without C_G the answer is ``"solid or hexatic"``
    where g6 is long-ranged.
    """
    if g6.kind == "undetermined" or (cg is not None and cg.kind == "undetermined"):
        return "undetermined"
    orient = g6.kind == "constant" or (g6.kind == "algebraic" and g6.eta <= eta6_max)
    if not orient:
        return "liquid"
    if cg is None:
        return "solid or hexatic"
    positional = cg.kind == "constant" or (cg.kind == "algebraic" and cg.eta <= etag_max)
    return "solid" if positional else "hexatic"


# ---------------------------------------------------------------------- χ6, Binder cumulant
@dataclass
class OrderStatistics:
    """Moments of the global |Ψ6| over samples (docs/hexatic.md §4).

    mean : ⟨|Ψ6|⟩; chi6 : N(⟨|Ψ6|²⟩ − ⟨|Ψ6|⟩²); binder : U6 = 1 − ⟨|Ψ6|⁴⟩/(2⟨|Ψ6|²⟩²) (1/2 for a
    constant order parameter, 0 for a complex Gaussian one: the disordered phase); samples.
    """

    mean: float
    chi6: float
    binder: float
    samples: int


def order_statistics(psi6: np.ndarray, N: int) -> OrderStatistics:
    """χ6 and U6 of the pooled samples of a |Ψ6| series (any shape: every finite value is one sample)."""
    x = np.asarray(psi6, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return OrderStatistics(np.nan, np.nan, np.nan, 0)
    m1, m2, m4 = x.mean(), np.mean(x**2), np.mean(x**4)
    binder = float(1.0 - m4 / (2.0 * m2**2)) if m2 > 0 else np.nan
    return OrderStatistics(float(m1), float(N * (m2 - m1**2)), binder, int(x.size))


@dataclass
class PowerLaw:
    """y = A N^κ fitted to log y against log N: ``exponent`` κ, its standard error, ``amplitude`` A."""

    exponent: float
    stderr: float
    amplitude: float


def size_exponent(N: np.ndarray, y: np.ndarray) -> PowerLaw:
    """The exponent κ of y ∝ N^κ by least squares on log–log (two sizes at least, y > 0).

    For χ6 at its maximum over Pe: κ = 1 at a first-order transition (coexistence: |Ψ6| bimodal,
    its variance O(1)), κ = 1 − η6/2 for algebraic order (χ6 ∝ L^{2−η6}), κ = 0 in a liquid.
    """
    N = np.asarray(N, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y) & (y > 0) & (N > 0)
    if ok.sum() < 2:
        return PowerLaw(np.nan, np.nan, np.nan)
    x, v = np.log(N[ok]), np.log(y[ok])
    A = np.vstack([x, np.ones_like(x)]).T
    coef, res, *_ = np.linalg.lstsq(A, v, rcond=None)
    dof = ok.sum() - 2
    if dof > 0:
        s2 = float(np.sum((A @ coef - v) ** 2)) / dof
        se = float(np.sqrt(s2 / np.sum((x - x.mean()) ** 2)))
    else:
        se = np.nan
    return PowerLaw(float(coef[0]), se, float(np.exp(coef[1])))


# ---------------------------------------------------------------------- defect clusters
@dataclass
class DefectClusters:
    """Clusters of coordination defects (N_nn ≠ 6) joined by Delaunay bonds, freud-style.

    ``DefectClusters(box).compute(points, n_nn, bonds)`` (the Delaunay bonds and coordination
    numbers are computed when not given) fills:

    * ``defect`` (N,) bool; ``cluster`` (N,) cluster index of each defective cell, −1 for six-fold;
    * ``sizes`` (K,) cells per cluster (largest first); ``charge`` (K,) Σ (6 − N_nn) over the cluster
      (0 for a dislocation, a 5–7 pair; ±1 for a free disclination);
    * ``winding`` list of (w, 2) integer winding vectors per cluster: each independent loop of the
      cluster that goes around the periodic box, in units of (Lx, Ly);
    * ``wraps`` (K, 2) bool: the cluster wraps along x / along y (a winding with that component ≠ 0);
    * ``percolating`` bool: some cluster wraps; ``largest`` cells in the largest cluster;
    * ``size_counts`` (s_max + 1,) number of clusters of each size s (index s).
    """

    box: tuple

    def compute(self, points: np.ndarray, n_nn: np.ndarray | None = None, bonds: np.ndarray | None = None):
        L = _box(self.box)
        p = np.asarray(points, dtype=np.float64)
        N = len(p)
        if bonds is None:
            bonds = periodic_delaunay_bonds(p, tuple(L))
        bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        if n_nn is None:
            n_nn = np.bincount(bonds[:, 0], minlength=N) + np.bincount(bonds[:, 1], minlength=N)
        n_nn = np.asarray(n_nn)
        defect = n_nn != 6
        db = bonds[defect[bonds[:, 0]] & defect[bonds[:, 1]]]
        vec = minimum_image(p[db[:, 1]] - p[db[:, 0]], tuple(L))
        adj: dict[int, list[tuple[int, np.ndarray]]] = {int(j): [] for j in np.flatnonzero(defect)}
        for (j, k), v in zip(db, vec, strict=True):
            adj[int(j)].append((int(k), v))
            adj[int(k)].append((int(j), -v))
        label = np.full(N, -1, dtype=np.int64)
        unwrapped = np.zeros((N, 2))
        members, windings = [], []
        for s in adj:
            if label[s] >= 0:
                continue
            cid = len(members)
            label[s] = cid
            unwrapped[s] = p[s]
            queue, mem, wind = deque([s]), [s], set()
            while queue:
                j = queue.popleft()
                for k, v in adj[j]:
                    cand = unwrapped[j] + v
                    if label[k] < 0:
                        label[k] = cid
                        unwrapped[k] = cand
                        mem.append(k)
                        queue.append(k)
                    else:
                        w = np.rint((cand - unwrapped[k]) / L).astype(int)
                        if w.any():
                            wind.add(tuple(w) if tuple(w) > tuple(-w) else tuple(-w))
            members.append(np.array(mem))
            windings.append(np.array(sorted(wind), dtype=int).reshape(-1, 2))
        sizes = np.array([len(m) for m in members], dtype=np.int64)
        order = np.argsort(-sizes, kind="stable")
        remap = np.empty(len(order), dtype=np.int64)
        remap[order] = np.arange(len(order))
        self.cluster = np.where(label >= 0, remap[np.maximum(label, 0)], -1) if len(order) else label
        self.sizes = sizes[order]
        self.members = [members[i] for i in order]
        self.winding = [windings[i] for i in order]
        self.charge = np.array([int(np.sum(6 - n_nn[m])) for m in self.members], dtype=np.int64)
        self.wraps = np.array([[bool(np.any(w[:, 0])), bool(np.any(w[:, 1]))] for w in self.winding], bool).reshape(
            -1, 2
        )
        self.percolating = bool(self.wraps.any())
        self.defect = defect
        self.n_nn = n_nn
        self.bonds = db
        self.largest = int(self.sizes[0]) if len(self.sizes) else 0
        self.size_counts = np.bincount(self.sizes) if len(self.sizes) else np.zeros(1, np.int64)
        self.N = N
        return self

    def mean_cluster_size(self) -> float:
        """Σ s² n_s / Σ s n_s over the clusters that do not wrap (percolation theory's mean size)."""
        s = self.sizes[~self.wraps.any(axis=1)] if len(self.sizes) else self.sizes
        return float(np.sum(s.astype(float) ** 2) / np.sum(s)) if s.size else 0.0


def size_dependence(table: pd.DataFrame) -> pd.DataFrame:
    """Per d: the largest χ6 over Pe at each N, where it sits, and the exponent κ of χ6,max ∝ N^κ."""
    out = []
    for d, g in table.groupby("d"):
        best = g.loc[g.groupby("N")["chi6"].idxmax()].sort_values("N")
        fit = size_exponent(best["N"].to_numpy(), best["chi6"].to_numpy())
        for _, r in best.iterrows():
            out.append(
                {
                    "d": d,
                    "N": int(r["N"]),
                    "Pe_at_max": r["Pe"],
                    "chi6_max": r["chi6"],
                    "kappa": fit.exponent,
                    "kappa_stderr": fit.stderr,
                }
            )
    return pd.DataFrame(out)
