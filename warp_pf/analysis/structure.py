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

from .._version import add_version
from ..h5md import read_h5md
from .neighbors import BondOrder, minimum_image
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


def _replica_structure(t: dict, b: int) -> dict:
    """Per-frame, per-cell observables of replica ``b`` of one H5MD batch at its field snapshots."""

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
    }


#: what a RESULTS_DIR without field snapshots lacks, for the error messages of structure and movie
NO_FIELDS = (
    "no field snapshots in {results}/trajectories: the sweep ran with protocol.fields_every = 0, "
    "or with run.keep = 'series', which keeps the observables only; rerun with fields_every > 0 "
    "and run.keep = 'full'"
)
#: what a RESULTS_DIR without snapshots of either kind lacks, for the structure table
NO_SNAPSHOTS = (
    "no field snapshots and no structure rows in {results}/trajectories: the sweep ran with "
    "protocol.fields_every = 0; rerun with fields_every > 0 (run.keep = 'series' keeps the structure rows)"
)


def structure_table(
    results, runs: int | None = None, permutations: int = 999, boot: int = 500, seed: int = 0, null: str = "lattice"
):
    """One row per (N, d, Pe) point: shape, and χ, A, d_nn by defect class with the KS tests of SM Table S2.

    Replicas with status 'ok' are pooled by stacking their frames (frames are selected
    per run, so a defect in one replica never admits a defect-free frame of another);
    ``runs`` keeps only the first ``runs`` healthy replicas by replica index (the SM's KS
    table pools two runs).  Class means and the KS tests use the frames in which defects
    exist; shape index and eccentricity average all frames.  The KS tests are run at every
    point, whatever its label; the labels (method A and, if present, B, from points.csv) stand
    beside them ('unknown' without points.csv), so a point the paper calls liquid but we label
    solid still gets its D and p.  Per comparison of :data:`KS_PAIRS`: ``ks_chi_<pair>_D``, its
    bootstrap interval ``_D_lo`` … ``_D_hi``, the randomisation p-value ``_p`` (resolution
    1/(permutations + 1); its null ``ks_null``, :func:`defect_ks`), the null's median D ``_D_null``,
    the sample sizes ``_n`` and, for comparison only, the p-value of a test that takes every sample as
    independent ``_p_iid``.
    """
    from pathlib import Path

    import h5py
    import pandas as pd

    results = Path(results)
    labels: dict = {}
    pts = results / "points.csv"
    if pts.exists():
        for _, r in pd.read_csv(pts).iterrows():
            key = (int(r["N"]), round(float(r["d"]), 9), round(float(r["Pe"]), 9))
            labels[key] = {c: r[c] for c in ("label_A", "label_B") if c in r}

    # first the parameters only (cheap), to choose the replicas of every point …
    groups: dict = {}
    for f in sorted((results / "trajectories").glob("batch_*.h5")):
        with h5py.File(f, "r") as h:
            # the fields (run.keep = "full"), or the per-cell rows made from them as the run went ("series")
            src = "fields/value" if "fields" in h else "structure/n_nn" if "structure" in h else None
            if src is None:
                continue
            par = {k: h["parameters"][k][()] for k in ("d", "Pe", "replica", "status")}
            N = int(h[src].shape[2])
        for b, st in enumerate(par["status"]):
            if (st.decode() if isinstance(st, bytes) else str(st)) != "ok":
                continue
            key = (N, round(float(par["d"][b]), 9), round(float(par["Pe"][b]), 9))
            groups.setdefault(key, []).append((int(par["replica"][b]), f, b))
    chosen = {key: sorted(v, key=lambda e: e[0])[: runs if runs else None] for key, v in groups.items()}
    # … then each file once, for the replicas chosen from it
    per_file: dict = {}
    for key, v in chosen.items():
        for rep, f, b in v:
            per_file.setdefault(f, []).append((key, rep, b))
    measured: dict = {}
    for f, todo in sorted(per_file.items()):
        t = read_h5md(f)
        for key, rep, b in todo:
            if "fields" in t:
                measured[(key, rep)] = _replica_structure(t, b)
            else:
                measured[(key, rep)] = {k: np.asarray(t["structure"][k][:, b]) for k in STRUCTURE_COLUMNS}
        del t
    rows = []
    for key in sorted(chosen):
        reps = [measured[(key, rep)] for rep, _, _ in chosen[key]]
        cat = {k: np.concatenate([r[k] for r in reps]) for k in reps[0]}
        group = np.concatenate([np.full(len(r["n_nn"]), k) for k, r in enumerate(reps)])
        lab = labels.get(key, {})
        keep = defect_frames(cat["n_nn"])
        row = {
            "N": key[0],
            "d": key[1],
            "Pe": key[2],
            "label_A": lab.get("label_A", "unknown"),
            **({"label_B": lab["label_B"]} if "label_B" in lab else {}),
            "replicas": len(reps),
            "frames": int(keep.size),
            "defect_frames": int(keep.sum()),
            "shape_index": float(np.nanmean(cat["q"])) if np.isfinite(cat["q"]).any() else np.nan,
            "eccentricity": float(np.nanmean(cat["ecc"])) if np.isfinite(cat["ecc"]).any() else np.nan,
        }
        for name in ("chi", "area", "d_nn"):
            g = by_defect(cat[name][keep], cat["n_nn"][keep])
            m = {c: float(np.nanmean(g[c])) if np.isfinite(g[c]).any() else np.nan for c in g}
            for c in ("negative", "positive", "all"):
                row[f"{name}_{c}"] = m[c]
            # the SM's relative differences between defect types (≈ 1 % for A, ≈ 12 % for d_nn)
            row[f"{name}_neg_pos_rel"] = (m["negative"] - m["positive"]) / m["all"] if m["all"] else np.nan
        ks = defect_ks(cat["chi"], cat["n_nn"], group, permutations=permutations, boot=boot, seed=seed, null=null)
        row["ks_permutations"] = permutations
        row["ks_null"] = null
        for pair, _, _ in KS_PAIRS:
            r = ks[pair]
            row[f"ks_chi_{pair}_D"] = r.statistic
            row[f"ks_chi_{pair}_D_lo"], row[f"ks_chi_{pair}_D_hi"] = r.ci
            row[f"ks_chi_{pair}_D_null"] = r.null_median
            row[f"ks_chi_{pair}_p"] = r.pvalue
            row[f"ks_chi_{pair}_p_iid"] = r.pvalue_iid
            row[f"ks_chi_{pair}_n"] = f"{r.n1}/{r.n2}"
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    """Shape index, eccentricity; overlap χ, contour area, neighbour distance by defect class (field snapshots)."""
    import argparse
    import sys
    from pathlib import Path

    import pandas as pd

    p = argparse.ArgumentParser(prog="python -m warp_pf.analysis.structure", description=main.__doc__)
    add_version(p)
    p.add_argument("results")
    p.add_argument(
        "--runs", type=int, default=None, help="pool only the first RUNS healthy replicas per point (the SM: 2)"
    )
    p.add_argument(
        "--permutations",
        type=int,
        default=999,
        help="permutations of the KS tests' null (p-values down to 1/(PERMUTATIONS + 1); default 999)",
    )
    p.add_argument("--boot", type=int, default=500, help="bootstrap resamples of the KS distances' intervals")
    p.add_argument(
        "--null",
        choices=KS_NULLS,
        default="lattice",
        help="the KS tests' null: the class tracks moved by the lattice's translations and reflections (default; "
        "holds under spatial correlation) or by any permutation (exact only for exchangeable cells)",
    )
    a = p.parse_args(argv)
    if a.runs is not None and a.runs < 1:
        print("error: --runs must be at least 1", file=sys.stderr)
        return 2
    if a.permutations < 0 or a.boot < 0:
        print("error: --permutations and --boot must be at least 0", file=sys.stderr)
        return 2
    df = structure_table(a.results, a.runs, a.permutations, a.boot, null=a.null)
    if df.empty:
        print("error: " + NO_SNAPSHOTS.format(results=a.results), file=sys.stderr)
        return 2
    out = Path(a.results) / "structure.csv"
    df.to_csv(out, index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(df.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(out)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
