"""The figures of the hexatic report (:mod:`warp_pf.reports.hexatic`), into a RESULTS_DIR's ``figures/``:
``hexatic_correlations`` (g6 and C_G on log–log axes with their fits), ``chi6`` (χ6 and U6 against Pe,
one curve per N, and the growth of the largest χ6 with N), ``cluster_sizes`` and one
``defect_clusters_N…_d…_Pe…`` snapshot per point (Voronoi cells filled by their number of neighbours,
bonds between defects drawn, wrapping clusters in red), beside the local bond orientation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.hexatic import DefectClusters, mean_spacing, size_dependence
from ..analysis.neighbors import _padded, minimum_image
from .figures import save_figure
from .movie import nn_colour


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
