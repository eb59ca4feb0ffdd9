"""Hexatic observables of a sweep: ``python -m warp_pf.analysis.hexatic RESULTS_DIR [RESULTS_DIR ...]``.

Per (N, d, Pe) point, from the kept trajectories (docs/hexatic.md §5):

* always (every RESULTS_DIR keeps the |Ψ6|(t) series, whatever ``run.keep``): ⟨|Ψ6|⟩, χ6 pooled over
  the point's healthy replicas and per replica, the Binder cumulant U6, ⟨|ΔN_nn|⟩;
* where positions are kept (``run.keep = "full"``): on ``--snapshots`` frames per replica, evenly
  spaced over the production and ending at its last sample, g6(r) and C_G(r) pooled over the frames
  and replicas, their decay fits and the KTHNY phase they imply; the defect clusters of every frame —
  defect fraction, largest cluster, mean cluster size, the fraction of frames with a wrapping cluster
  and the pooled cluster-size distribution.

Writes ``hexatic.csv`` (one row per point), ``hexatic_correlations.npz`` (the curves), with
``--cluster-series`` ``defect_clusters.csv`` (the clusters of every kept sample) and, with
``--figures``, into the first RESULTS_DIR's ``figures/``: ``hexatic_correlations`` (g6 and C_G on
log–log axes with their fits), ``chi6`` (χ6 and U6 against Pe, one curve per N, and the growth of
the largest χ6 with N), ``cluster_sizes`` and one ``defect_clusters_N…_d…_Pe…`` snapshot per point
(Voronoi cells filled by their number of neighbours, bonds between defects drawn, wrapping clusters
in red).  ``--out DIR`` writes elsewhere (e.g. for a RESULTS_DIR committed read-only).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .._version import add_version
from .hexatic import DefectClusters, mean_spacing, order_statistics, size_exponent
from .hexatic_phase import StructuralPhase
from .movie import nn_colour
from .neighbors import _padded, minimum_image, periodic_delaunay_bonds_many
from .neighbors import bond_order as _bond_order
from .phase_diagram import save_figure

NO_POSITIONS = (
    "{where}: no positions kept (run.keep = 'series'): g6, C_G and defect clusters need them; "
    "χ6 and U6 come from the |Ψ6| series"
)


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


@dataclass
class PositionSeries:
    """Where one replica's kept positions are: read only the snapshots asked for (a batch of 63 replicas
    of N = 900 over 600 samples holds 0.5 GB of them)."""

    path: str
    replica_index: int
    samples: int

    def __len__(self) -> int:
        return self.samples

    def read(self, idx: np.ndarray) -> np.ndarray:
        """Positions (len(idx), N, 2) [δx] at sample indices ``idx`` (increasing)."""
        import h5py

        with h5py.File(self.path, "r") as h:
            ds = h["particles/cells/position/value"]
            return np.asarray(ds[np.asarray(idx, dtype=np.int64), self.replica_index], dtype=np.float64)


def read_replicas(results: list[str | Path]) -> list[dict]:
    """Every healthy replica of the RESULTS_DIRs: N, d, Pe, replica, box, |Ψ6|(t), ⟨|ΔN_nn|⟩(t), its
    positions when kept (a :class:`PositionSeries`, else None), the sample steps and the sweep's config hash."""
    import h5py

    out = []
    for res in results:
        files = sorted(Path(res).glob("**/trajectories/batch_*.h5"))
        if not files:
            raise FileNotFoundError(f"no trajectories under {res} (run the sweep first)")
        for f in files:
            with h5py.File(f, "r") as h:
                man = json.loads(h.attrs["warp_pf_manifest"])
                N = int(man["n"]) ** 2
                par = {k: h["parameters"][k][()] for k in ("d", "Pe", "replica", "status")}
                psi = h["observables/psi6/value"][()]
                dfc = h["observables/defects/value"][()]
                step = h["observables/psi6/step"][()]
                box = tuple(float(v) for v in h["particles/cells/box/edges"][()])
                cfg = json.loads(h["parameters"].attrs["config"])
                has_pos = "position" in h["particles/cells"]
                for b in range(len(par["d"])):
                    if _text(par["status"][b]) != "ok":
                        continue
                    pos = PositionSeries(str(f), b, len(step)) if has_pos else None
                    out.append(
                        {
                            "N": N,
                            "d": float(par["d"][b]),
                            "Pe": float(par["Pe"][b]),
                            "replica": int(par["replica"][b]),
                            "box": box,
                            "psi6": psi[:, b],
                            "defects": dfc[:, b],
                            "step": step,
                            "position": pos,
                            "config": cfg,
                            "sweep": str(man.get("config_hash", "")),
                            "source": str(f),
                        }
                    )
    return out


def snapshot_indices(n_samples: int, k: int) -> np.ndarray:
    """``k`` sample indices evenly spaced over a series of ``n_samples``, ending at its last sample."""
    if n_samples <= 0:
        return np.zeros(0, int)
    k = max(1, min(int(k), n_samples))
    return np.unique(n_samples - 1 - np.floor(np.arange(k) * n_samples / k).astype(int))


def _last(y: np.ndarray) -> float:
    """The value at the largest distance with pairs (NaN if none)."""
    y = y[np.isfinite(y)]
    return float(y[-1]) if y.size else float("nan")


def point_analysis(reps: list[dict], snapshots: int = 20) -> tuple[dict, dict]:
    """One point's row and curves from its replicas (same N, d, Pe)."""
    N, box = reps[0]["N"], reps[0]["box"]
    psi = np.concatenate([r["psi6"] for r in reps])
    st = order_statistics(psi, N)
    per = [order_statistics(r["psi6"], N) for r in reps]
    chis = np.array([p.chi6 for p in per])
    row = {
        "N": N,
        "d": reps[0]["d"],
        "Pe": reps[0]["Pe"],
        "sweep": reps[0]["sweep"],
        "replicas": len(reps),
        "samples": st.samples,
        "psi6_mean": st.mean,
        "chi6": st.chi6,
        "chi6_replica_mean": float(chis.mean()),
        "chi6_replica_spread": float(chis.std(ddof=1) / np.sqrt(len(chis))) if len(chis) > 1 else np.nan,
        "binder": st.binder,
        "defects_mean": float(np.mean(np.concatenate([r["defects"] for r in reps]))),
    }
    curves: dict = {}
    if any(r["position"] is None for r in reps):
        row["snapshots"] = 0
        return row, curves
    frames = []
    for r in reps:
        idx = snapshot_indices(len(r["position"]), snapshots)
        frames.append(r["position"].read(idx))
    P = np.concatenate(frames)
    bonds = periodic_delaunay_bonds_many(P, box)
    bos = [_bond_order(p, box, b) for p, b in zip(P, bonds, strict=True)]
    psi_loc = np.stack([b.psi6_local for b in bos])
    # frames of one replica are a time series: the bootstrap resamples blocks of them (docs/hexatic.md §3)
    groups = np.concatenate([np.full(len(f), i) for i, f in enumerate(frames)])
    sp = StructuralPhase(box).compute(P, psi_loc, np.stack([b.n_nn for b in bos]), bonds, groups)
    cor = sp.correlations_
    co = cor.coarse()
    cls = sp.clusters
    smax = max(len(c.size_counts) for c in cls)
    ns = np.zeros(smax)
    for c in cls:
        ns[: len(c.size_counts)] += c.size_counts
    row["snapshots"] = len(P)
    row.update(sp.row())
    row.update(
        {
            "g6_far": _last(co["g6"]),
            "CG_far": _last(co["C_G"]),
            "defect_fraction": float(np.mean([c.defect.mean() for c in cls])),
            "largest_cluster_fraction": float(np.mean([c.largest / N for c in cls])),
            "mean_cluster_size": float(np.mean([c.mean_cluster_size() for c in cls])),
            "percolation_probability": float(np.mean([c.percolating for c in cls])),
            "r_max": cor.r_max,
        }
    )
    curves = {
        "r": cor.r,
        "g6": cor.g6,
        "C_G": cor.C_G,
        "g": cor.g,
        "r_coarse": co["r"],
        "g6_coarse": co["g6"],
        "C_G_coarse": co["C_G"],
        "cluster_size_counts": ns,
        "fits": (sp.g6, sp.C_G),
        "last": (P[-1], bos[-1].n_nn, bonds[-1], cls[-1], bos[-1].psi6_local),
        "box": box,
        "spacing": cor.spacing,
    }
    return row, curves


def analyse(results: list[str | Path], snapshots: int = 20, say=print) -> tuple[pd.DataFrame, dict]:
    """The table of all points and their curves, keyed by (N, d, Pe, sweep): the shards of one sweep (one
    config hash) pool, two sweeps that share a point give two rows."""
    reps = read_replicas(results)
    groups: dict[tuple, list[dict]] = {}
    for r in reps:
        # shards of one sweep share its config hash and pool; two sweeps at one point stay two rows
        groups.setdefault((r["N"], round(r["d"], 9), round(r["Pe"], 9), r["sweep"]), []).append(r)
    rows, curves = [], {}
    if any(r["position"] is None for r in reps):
        say(NO_POSITIONS.format(where=", ".join(str(x) for x in results)))
    for key in sorted(groups):
        t = time.perf_counter()
        row, cv = point_analysis(groups[key], snapshots)
        row["analysis_s"] = time.perf_counter() - t
        rows.append(row)
        curves[key] = cv
    return pd.DataFrame(rows), curves


def cluster_series(results: list[str | Path]) -> pd.DataFrame:
    """Defect clusters of every kept sample of every healthy replica: one row per (replica, sample) with
    its step, defect fraction, number of clusters, largest cluster, mean non-wrapping cluster size, the
    largest cluster's charge and whether any cluster wraps along x / y (how percolation comes and goes)."""
    rows = []
    for r in read_replicas(results):
        if r["position"] is None:
            continue
        P = r["position"].read(np.arange(len(r["position"])))
        bonds = periodic_delaunay_bonds_many(P, r["box"])
        for k, (p, b) in enumerate(zip(P, bonds, strict=True)):
            cl = DefectClusters(r["box"]).compute(p, None, b)
            rows.append(
                {
                    "N": r["N"],
                    "d": r["d"],
                    "Pe": r["Pe"],
                    "sweep": r["sweep"],
                    "replica": r["replica"],
                    "step": int(r["step"][k]),
                    "defect_fraction": float(cl.defect.mean()),
                    "clusters": len(cl.sizes),
                    "largest": cl.largest,
                    "largest_charge": int(cl.charge[0]) if len(cl.sizes) else 0,
                    "mean_cluster_size": cl.mean_cluster_size(),
                    "wraps_x": bool(cl.wraps[:, 0].any()) if len(cl.sizes) else False,
                    "wraps_y": bool(cl.wraps[:, 1].any()) if len(cl.sizes) else False,
                }
            )
    return pd.DataFrame(rows)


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


# ---------------------------------------------------------------------- figures
def voronoi_cells(points: np.ndarray, box) -> tuple[list[np.ndarray], np.ndarray]:
    """The Voronoi polygons of the points in the periodic box (images padded by three spacings), each
    repeated at ±Lx, ±Ly wherever a copy reaches into the box, so a cell across an edge is drawn on both
    sides; returns the polygons (K, 2) and the index of the point each belongs to."""
    from scipy.spatial import Voronoi

    L = np.asarray(box, float)
    p = np.mod(np.asarray(points, float), L)
    allp, _ = _padded(p, tuple(L), 3.0 * mean_spacing(len(p), L))
    vor = Voronoi(allp)
    cells, owner = [], []
    for i in range(len(p)):
        reg = vor.regions[vor.point_region[i]]
        poly = vor.vertices[[v for v in reg if v >= 0]]
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        for sx in (-L[0], 0.0, L[0]):
            for sy in (-L[1], 0.0, L[1]):
                if hi[0] + sx > 0 and lo[0] + sx < L[0] and hi[1] + sy > 0 and lo[1] + sy < L[1]:
                    cells.append(poly + [sx, sy])
                    owner.append(i)
    return cells, np.array(owner, dtype=np.int64)


def draw_defect_snapshot(ax, points, box, clusters: DefectClusters, title: str = "") -> None:
    """Voronoi cells filled by their number of Delaunay neighbours, the bonds between defects, wrapping
    clusters' bonds in red (drawn across the box edge: a bond leaving one side continues on the other)."""
    import matplotlib
    from matplotlib.collections import LineCollection, PolyCollection

    L = np.asarray(box, float)
    p = np.mod(np.asarray(points, float), L)
    cells, owner = voronoi_cells(p, L)
    face = [matplotlib.colors.to_rgba(nn_colour(clusters.n_nn[i]), 0.9) for i in owner]
    ax.add_collection(PolyCollection(cells, facecolors=face, edgecolors="0.6", linewidths=0.2))
    wrap = set(np.flatnonzero(clusters.wraps.any(axis=1)).tolist()) if len(clusters.sizes) else set()
    segs, segs_w = [], []
    for j, k in clusters.bonds:
        v = minimum_image(p[k] - p[j], tuple(L))
        s = [p[j], p[j] + v]
        s2 = [p[k] - v, p[k]]
        (segs_w if clusters.cluster[j] in wrap else segs).extend([s, s2])
    ax.add_collection(LineCollection(segs, colors="black", linewidths=0.8))
    ax.add_collection(LineCollection(segs_w, colors="#C00000", linewidths=1.4))
    ax.set_xlim(0, L[0])
    ax.set_ylim(0, L[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def draw_orientation(ax, points, box, psi6_local, clusters: DefectClusters | None = None):
    """Voronoi cells filled by the local bond angle θ6,j = arg(ψ6,j)/6 ∈ (−30°, 30°] on a cyclic map (a
    crystal is one colour, its grains and a hexatic's slowly turning orientation show as colour domains),
    defective cells outlined in black.  Returns the collection (for a colour bar)."""
    from matplotlib.collections import PolyCollection

    L = np.asarray(box, float)
    p = np.mod(np.asarray(points, float), L)
    cells, owner = voronoi_cells(p, L)
    theta = np.degrees(np.angle(np.asarray(psi6_local)) / 6.0)
    edge = ["black" if (clusters is not None and clusters.defect[i]) else "none" for i in owner]
    pc = PolyCollection(cells, array=theta[owner], cmap="twilight", edgecolors=edge, linewidths=0.6)
    pc.set_clim(-30.0, 30.0)
    ax.add_collection(pc)
    ax.set_xlim(0, L[0])
    ax.set_ylim(0, L[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("local bond orientation (defects outlined)", fontsize=8)
    return pc


def draw_figures(table: pd.DataFrame, curves: dict, figdir: Path, note: str = "") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    figdir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    keys = [k for k in sorted(curves) if curves[k]]
    sweeps = {k[3] for k in curves}
    colours = plt.cm.viridis(np.linspace(0, 0.9, max(len(keys), 1)))
    if keys:
        fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for c, key in zip(colours, keys, strict=False):
            cv = curves[key]
            a = cv["spacing"]
            e6, eg = cv["fits"]
            lab = f"N={key[0]}, d={key[1]:g}, Pe={key[2]:g}"
            for axi, name, est in ((ax[0], "g6", e6), (ax[1], "C_G", eg)):
                fit = est.fit
                r, y = cv["r"] / a, cv[name]
                ok = np.isfinite(y) & (y > 0)
                axi.loglog(r[ok], y[ok], ".", ms=2, color=c, alpha=0.35)
                rc, yc = cv["r_coarse"] / a, cv[f"{name}_coarse"]
                okc = np.isfinite(yc) & (yc > 0)
                axi.loglog(
                    rc[okc],
                    yc[okc],
                    "o-",
                    ms=3,
                    color=c,
                    label=f"{lab}: {fit.kind}"
                    + (
                        f", η = {fit.eta:.2f} ± {est.eta.err:.2f}"
                        if fit.kind == "algebraic"
                        else f", ξ {'≤' if est.xi_source == 'bound' else '='} {est.xi.value / a:.2g} a"
                        if fit.kind == "exponential" and np.isfinite(est.xi.value)
                        else ""
                    ),
                )
        rmax = max(curves[k]["r"][-1] / curves[k]["spacing"] for k in keys)
        for axi, name, eta in ((ax[0], r"$g_6(r)$", 0.25), (ax[1], r"$C_G(r)$", 1 / 3)):
            x = np.array([1.0, max(rmax, 2.0)])
            axi.loglog(x, 0.9 * x**-eta, "k:", lw=1, label=f"r^−{eta:.2g} (KTHNY bound)")
            axi.set_xlabel("r / a")
            axi.set_ylabel(name)
            axi.set_ylim(1e-2, 1.2)
            axi.legend(fontsize=6)
        ax[0].set_title("bond-orientational correlation", fontsize=9)
        ax[1].set_title("translational correlation at the S(q) peaks", fontsize=9)
        if note:
            fig.suptitle(note, fontsize=8)
        out += save_figure(fig, figdir, "hexatic_correlations")
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(5, 4), constrained_layout=True)
        for c, key in zip(colours, keys, strict=False):
            ns = curves[key]["cluster_size_counts"]
            s = np.flatnonzero(ns)
            s = s[s > 0]
            if s.size:
                ax.loglog(s, ns[s] / ns[s].sum(), "o-", ms=3, color=c, label=f"N={key[0]}, d={key[1]:g}, Pe={key[2]:g}")
        ax.set_xlabel("cluster size s (cells)")
        ax.set_ylabel("fraction of clusters of size s")
        ax.set_title("defect clusters (N_nn ≠ 6, Delaunay bonds)", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
        else:
            ax.text(0.5, 0.5, "no defects in the snapshots", ha="center", transform=ax.transAxes)
        if note:
            fig.suptitle(note, fontsize=7)
        out += save_figure(fig, figdir, "cluster_sizes")
        plt.close(fig)

        for key in keys:
            p, n_nn, _, cl, psi_loc = curves[key]["last"]
            box = curves[key]["box"]
            w = 6.0 if key[0] >= 400 else 4.2
            fig, ax = plt.subplots(1, 2, figsize=(2 * w, w * box[1] / box[0] + 1.3), constrained_layout=True)
            row = table[
                (table["N"] == key[0])
                & np.isclose(table["d"], key[1])
                & np.isclose(table["Pe"], key[2])
                & (table["sweep"] == key[3])
            ]
            perc = "wraps" if cl.percolating else "none wraps"
            draw_defect_snapshot(
                ax[0],
                p,
                box,
                cl,
                f"defects {cl.defect.mean():.1%}, {len(cl.sizes)} cluster{'s' if len(cl.sizes) != 1 else ''}, "
                f"largest {cl.largest} cells ({perc})",
            )
            mesh = draw_orientation(ax[1], p, box, psi_loc, cl)
            fig.colorbar(mesh, ax=ax[1], shrink=0.7, label="local bond angle arg(ψ6)/6 [°]")
            fig.suptitle(
                f"N = {key[0]}, d = {key[1]:g}, Pe = {key[2]:g}, last sample; "
                f"structural phase: {row['phase'].iloc[0]}" + (f"\n{note}" if note else ""),
                fontsize=8,
            )
            handles = [
                Patch(facecolor=nn_colour(n), edgecolor="0.5", label=lab)
                for n, lab in ((4, "≤ 4"), (5, "5"), (6, "6"), (7, "7"), (8, "≥ 8"))
            ]
            handles.append(Patch(facecolor="#C00000", label="wrapping cluster"))
            fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=7, title="N_nn", title_fontsize=7)
            name = f"defect_clusters_N{key[0]}_d{key[1]:g}_Pe{key[2]:g}" + (f"_{key[3]}" if len(sweeps) > 1 else "")
            out += save_figure(fig, figdir, name)
            plt.close(fig)

    if len(table) > 1:
        fig, ax = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
        for (N, d, sweep), g in table.groupby(["N", "d", "sweep"]):
            g = g.sort_values("Pe")
            lab = f"N = {N}, d = {d:g}" + (f" ({sweep})" if table["sweep"].nunique() > 1 else "")
            ax[0].errorbar(g["Pe"], g["chi6"], fmt="o-", ms=3, label=lab)
            ax[1].plot(g["Pe"], g["binder"], "o-", ms=3, label=lab)
        ax[0].set_yscale("log")
        ax[0].set_xlabel("Pe")
        ax[0].set_ylabel(r"$\chi_6 = N(\langle|\Psi_6|^2\rangle - \langle|\Psi_6|\rangle^2)$")
        ax[1].set_xlabel("Pe")
        ax[1].set_ylabel(r"$U_6 = 1 - \langle|\Psi_6|^4\rangle / 2\langle|\Psi_6|^2\rangle^2$")
        ax[1].axhline(0.5, color="0.6", lw=0.8, ls=":")
        ax[0].legend(fontsize=6)
        sd = size_dependence(table)
        if sd["N"].nunique() > 1:
            for d, g in sd.groupby("d"):
                ax[2].loglog(g["N"], g["chi6_max"], "s-", label=f"d = {d:g}: κ = {g['kappa'].iloc[0]:.2f}")
            x = np.array([sd["N"].min(), sd["N"].max()], float)
            ax[2].loglog(x, sd["chi6_max"].iloc[0] * x / x[0], "k:", lw=1, label="∝ N (first order)")
            ax[2].legend(fontsize=6)
        else:
            ax[2].text(0.5, 0.5, "one N: no size dependence", ha="center", va="center", transform=ax[2].transAxes)
        ax[2].set_xlabel("N")
        ax[2].set_ylabel(r"largest $\chi_6$ over Pe")
        if note:
            fig.suptitle(note, fontsize=8)
        out += save_figure(fig, figdir, "chi6")
        plt.close(fig)
    return out


def save_curves(curves: dict, path: Path) -> None:
    arrays = {}
    for (N, d, pe, sweep), cv in curves.items():
        if not cv:
            continue
        tag = f"N{N}_d{d:g}_Pe{pe:g}_{sweep}"
        for k in ("r", "g6", "C_G", "g", "r_coarse", "g6_coarse", "C_G_coarse", "cluster_size_counts"):
            arrays[f"{tag}/{k}"] = np.asarray(cv[k], dtype=np.float64)
    np.savez_compressed(path, **arrays)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.analysis.hexatic",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
    p.add_argument("results", nargs="+", help="RESULTS_DIR(s); shards of one sweep may be given together")
    p.add_argument("--snapshots", type=int, default=20, help="frames per replica for g6, C_G and clusters")
    p.add_argument("--figures", action="store_true", help="also draw the figures")
    p.add_argument("--out", help="where to write (default: the first RESULTS_DIR)")
    p.add_argument("--note", default="", help="a line printed on every figure (e.g. 'first look, D_r t = 4')")
    p.add_argument(
        "--cluster-series",
        action="store_true",
        help="also write defect_clusters.csv: the clusters of every kept sample (how percolation comes and goes)",
    )
    a = p.parse_args(argv)
    try:
        table, curves = analyse(a.results, a.snapshots)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out or a.results[0])
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "hexatic.csv", index=False)
    save_curves(curves, out / "hexatic_correlations.npz")
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(table.to_string(index=False))
        if table["N"].nunique() > 1:
            print(size_dependence(table).to_string(index=False))
    if a.cluster_series:
        cluster_series(a.results).to_csv(out / "defect_clusters.csv", index=False)
        print(f"wrote {out / 'defect_clusters.csv'}")
    if a.figures:
        for f in draw_figures(table, curves, out / "figures", a.note):
            print(f"wrote {f}")
    return 0
