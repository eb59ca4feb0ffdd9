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

from .neighbors import BondOrder, minimum_image
from .shape import smoothed_shape
from .stats import LatticeSymmetry, class_ks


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
    """Eccentricity |λ+ − λ−|/(λ+ + λ−) of the gyration tensor of one cell (SM, "Cell shape index").

    G_αβ = (1/A_i) ∫_{Ω_i} (r_α − R^cm_α)(r_β − R^cm_β), Ω_i = {φ_i > ``level``}, with the
    centre of mass R^cm = ∫ r φ_i / ∫ φ_i of the whole field, as the SM writes it (not
    the centroid of Ω_i; the two coincide for symmetric cells).  0 for a disk, → 1 for a rod.

    phi : (L, L) one cell's subdomain field, indexed [y, x]; NaN if Ω_i has < 3 sites.
    """
    f = np.asarray(phi, dtype=np.float64)
    m = f > level
    if m.sum() < 3:
        return np.nan
    yy, xx = np.mgrid[0 : f.shape[0], 0 : f.shape[1]]
    cm = np.array([(xx * f).sum(), (yy * f).sum()]) / f.sum()
    r = np.stack([xx[m], yy[m]], axis=1).astype(np.float64) - cm
    G = r.T @ r / len(r)
    lam = np.linalg.eigvalsh(G)
    return float(abs(lam[1] - lam[0]) / (lam[1] + lam[0]))


def local_overlap(fields: np.ndarray, offsets: np.ndarray, box: tuple[int, int], level: float = 1.0) -> np.ndarray:
    """Local overlap χ_i of every cell of one replica's snapshot (SM, "Local overlap").

    The SM defines the overlap field χ_i(r) = Σ_{j≠i} H(φ_i(r) − 1) H(φ_j(r) − 1) and
    its area fraction

        χ_i = (1/A_i) ∫_{Ω_i} d²r χ_i(r),   Ω_i = {r : φ_i(r) > 1},  A_i = |Ω_i|.

    The sum runs over the *other* cells (the SM writes j = 1 … N but says the field is
    "unity where the cell overlaps with another cell and zero otherwise"), and it is a
    sum, not a union: a site of Ω_i covered by two other cells counts twice, so χ_i can
    exceed 1 ("it can exceed unity when there are multiple pairwise overlaps").  On the
    lattice both integrals are site counts (δx² cancels): χ_i = Σ_{r∈Ω_i} #{j≠i : φ_j(r) > 1} / #Ω_i.

    Parameters
    ----------
    fields : (N, L, L) per-cell subdomain fields φ_i; a cell is zero outside its subdomain
    offsets : (N, 2) integer (x, y) of each subdomain's site (0, 0) on the box [δx]
    box : (Lx, Ly) integer box [δx]; the overlap is assembled periodically
    level : the threshold of H (the paper's 1)

    Returns
    -------
    (N,) χ_i, dimensionless; NaN for a cell whose φ > ``level`` region is empty.
    """
    Lx, Ly = int(box[0]), int(box[1])
    N, L, _ = fields.shape
    inside = np.asarray(fields) > level
    # count(r) = Σ_j H(φ_j(r) − 1) on the periodic box
    count = np.zeros((Ly, Lx), dtype=np.int32)
    ar = np.arange(L)
    idx = []
    for n in range(N):
        ys = (offsets[n, 1] + ar) % Ly
        xs = (offsets[n, 0] + ar) % Lx
        idx.append((ys, xs))
        np.add.at(count, (ys[:, None], xs[None, :]), inside[n].astype(np.int32))
    chi = np.full(N, np.nan)
    for n, (ys, xs) in enumerate(idx):
        area = int(inside[n].sum())
        if area == 0:
            continue
        c = count[np.ix_(ys, xs)]
        # on Ω_i, count − 1 is the number of *other* cells with φ_j > 1 there
        chi[n] = float(((c - 1) * inside[n]).sum()) / area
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


def defect_frames(n_nn: np.ndarray) -> np.ndarray:
    """(F,) True for frames in which at least one cell is a defect (N_nn ≠ 6)."""
    return np.any(np.asarray(n_nn) != 6, axis=1)


def by_defect(values: np.ndarray, n_nn: np.ndarray) -> dict:
    """Split per-cell samples (F, N) by topological charge ΔN_nn = N_nn − 6 (SM, "Intermittent state").

    'negative': ΔN_nn < 0 (5-fold and fewer), 'positive': ΔN_nn > 0 (7-fold and more),
    'all': every cell.  Entries outside a class are NaN; nothing is dropped here.
    """
    v = np.asarray(values, dtype=np.float64)
    n = np.asarray(n_nn)
    return {"negative": np.where(n < 6, v, np.nan), "positive": np.where(n > 6, v, np.nan), "all": v}


#: the comparisons of the KS table: the SM's three (its Table S2; Table S1 is the parameter list) and each
#: defect class against the six-fold cells, which do not contain it as "all cells" does; as (name, first,
#: second class), a class being the sign of ΔN_nn (−1 negative, 0 six-fold, +1 positive; None every cell)
KS_PAIRS = (
    ("all_vs_positive", None, 1),
    ("all_vs_negative", None, -1),
    ("positive_vs_negative", 1, -1),
    ("six_vs_positive", 0, 1),
    ("six_vs_negative", 0, -1),
)

#: the nulls of :func:`defect_ks`: the lattice's symmetries (the default, valid under spatial correlation)
#: and every permutation of the cells (exact only for exchangeable cells; the code's earlier default)
KS_NULLS = ("lattice", "tracks")


def defect_ks(
    values: np.ndarray,
    n_nn: np.ndarray,
    groups: np.ndarray | None = None,
    permutations: int = 999,
    boot: int = 500,
    seed: int = 0,
    null: str = "lattice",
) -> dict:
    """KS tests of a per-cell observable (the overlap χ) between defect classes, as SM Table S2.

    The SM "looks at time frames in which defects exist" and compares the distribution of χ of
    negative defects (ΔN_nn < 0), positive defects (ΔN_nn > 0) and all cells; this also compares
    each defect class with the six-fold cells (:data:`KS_PAIRS`).  So: (1) keep only frames with at
    least one defect (:func:`defect_frames`), all classes, "all cells" included; (2) run the
    comparisons of :func:`warp_pf.analysis.stats.class_ks` on every sample of those frames.  Its
    p-values move whole neighbour-number tracks among the cells of each replica, so they hold
    although a cell's χ is correlated in time, carries a static offset, and a defect lives for many
    frames; D has a bootstrap interval over resampled cell tracks.  No frames are thinned: the null
    distribution accounts for the correlations instead.  ``null = "lattice"`` (the default) moves
    the tracks by a symmetry of the n × n lattice the cells start on (a translation, a reflection:
    :class:`warp_pf.analysis.stats.LatticeSymmetry`), which keeps their spatial arrangement, so the
    null holds although χ is correlated between neighbours and defects sit in clusters or pairs;
    ``"tracks"`` permutes them arbitrarily, exact only for exchangeable cells (docs/model.md §5).

    Which regime the frames come from (intermittent or liquid, as in the SM) is the caller's choice.

    Parameters
    ----------
    values : (F, N) per-cell observable, one row per frame
    n_nn : (F, N) coordination numbers (Delaunay) of the same cells
    groups : (F,) replica of each frame (replicas stacked along the frames); default one replica
    permutations, boot, seed : as :func:`warp_pf.analysis.stats.class_ks`
    null : one of :data:`KS_NULLS`; "lattice" needs N = n² cells in the simulator's order

    Returns
    -------
    dict of :class:`warp_pf.analysis.stats.ClassKS` keyed by the names of :data:`KS_PAIRS`, plus
    'frames' (frames with defects).
    """
    v = np.asarray(values, dtype=np.float64)
    n = np.asarray(n_nn)
    if null not in KS_NULLS:
        raise ValueError(f"defect_ks: null = {null!r}, not one of {KS_NULLS}")
    sym = LatticeSymmetry.for_cells(v.shape[1]) if null == "lattice" else None
    keep = defect_frames(n)
    g = np.zeros(len(v), dtype=np.int64) if groups is None else np.asarray(groups)
    out: dict = {"frames": int(keep.sum())}
    out.update(
        class_ks(
            v[keep],
            np.sign(n[keep] - 6),
            KS_PAIRS,
            g[keep],
            permutations=permutations,
            boot=boot,
            seed=seed,
            symmetry=sym,
        )
    )
    return out


def field_centres(value: np.ndarray, offsets: np.ndarray, box: tuple[float, float]) -> np.ndarray:
    """Centres R_i = offset_i + ∫ r φ_i / ∫ φ_i of field snapshots, wrapped into the box [δx].

    value : (..., N, L, L) subdomain fields, indexed [y, x]; offsets : (..., N, 2) integer (x, y)
    of each subdomain's site (0, 0).  The simulator's own centres use the same weight φ; this
    is the fallback where a trajectory keeps the fields but not the positions.
    """
    f = np.asarray(value, dtype=np.float64)
    L = f.shape[-1]
    r = np.arange(L, dtype=np.float64)
    m = f.sum(axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (f.sum(axis=-2) * r).sum(axis=-1) / m
        cy = (f.sum(axis=-1) * r).sum(axis=-1) / m
    c = np.stack([cx, cy], axis=-1) + np.asarray(offsets, dtype=np.float64)
    return np.mod(c, np.asarray(box, dtype=np.float64))


def snapshot_centres(t: dict, b: int) -> np.ndarray:
    """(F, N, 2) centres of replica ``b`` at the field snapshots of a read_h5md dict.

    The sampled positions at the snapshot steps where the trajectory has them (run.keep =
    "full"), else :func:`field_centres`.
    """
    fs = t["fields"]
    if "position" in t:
        idx = np.searchsorted(t["step"], fs["step"])
        if np.all(idx < len(t["step"])) and np.array_equal(t["step"][idx], fs["step"]):
            return np.asarray(t["position"][idx, b])
    return field_centres(fs["value"][:, b], fs["offsets"][:, b], tuple(t["box"]))


#: the per-cell quantities of a snapshot (F, N) that the table uses; run.keep = "series" keeps exactly these
STRUCTURE_COLUMNS = ("n_nn", "d_nn", "chi", "area", "q", "ecc")


def replica_structure(t: dict, b: int, smoothed: bool = False) -> dict:
    """Per-frame, per-cell observables of replica ``b`` of one H5MD batch at its field snapshots; with
    ``smoothed`` also ``asph_smoothed``, the asphericity of the authors' smoothed contour
    (:func:`warp_pf.analysis.shape.smoothed_shape`, ≈ 7 ms a cell)."""

    box = tuple(t["box"])
    fs = t["fields"]
    bo = BondOrder(box, workers=1).compute(snapshot_centres(t, b))
    F, N = bo.n_nn.shape
    shapes = [[shape_index(fs["value"][k, b, n]) for n in range(N)] for k in range(F)]
    return {
        "n_nn": bo.n_nn,
        "d_nn": bo.d_nn,
        "chi": np.stack([local_overlap(fs["value"][k, b], fs["offsets"][k, b], box) for k in range(F)]),
        # contour area A of the φ = 1 line (SM Fig. S15), not the ∫φ² area ratio of the trajectories
        "area": np.array([[sh.area if sh.closed else np.nan for sh in row] for row in shapes]),
        "q": np.array([[sh.shape_index for sh in row] for row in shapes]),
        "ecc": np.array([[eccentricity(fs["value"][k, b, n]) for n in range(N)] for k in range(F)]),
        **(
            {
                "asph_smoothed": np.array(
                    [[smoothed_shape(fs["value"][k, b, n]).asphericity for n in range(N)] for k in range(F)]
                )
            }
            if smoothed
            else {}
        ),
    }
