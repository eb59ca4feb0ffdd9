"""Figures of a sweep: ``python -m analysis.phase_diagram RESULTS_DIR [--points d,Pe ...]``.

Draws into RESULTS_DIR/figures (PNG and PDF):

* ``phase_diagram``: per N, the (d, Pe) points coloured by label (solid / liquid /
  SL, method A) over a heat map of ⟨|Ψ6|⟩, and a second row with the heat map of
  the standard error of |Ψ6| (SM Figs. S3, S7, S8); Pe = 0 points, where D̄_eff is
  undefined, are drawn by their structural label (⟨|Ψ6|⟩ > 0.5: solid) with a black
  edge, and ``phase_diagram_labels.csv`` records the label each point was drawn with;
* ``psi6_series``: |Ψ6|(t) and its PDF for chosen points (main text Fig. 3);
* ``msd``: replica-averaged MSD curves (SM Fig. S1);
* ``fss_collapse``: the finite-size-scaling collapse when several N share a d (SM Fig. S12),
  errors by bootstrap over replicas (replicas.csv).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

LABEL_STYLE = {
    "solid": dict(marker="s", color="#2b6cb0", label="solid"),
    "liquid": dict(marker="o", color="#d53f8c", label="liquid"),
    "SL": dict(marker="^", color="#4a5568", label="SL (intermittent)"),
    "undefined": dict(marker="x", color="#718096", label="Pe = 0 (D_eff undefined)"),
    "failed": dict(marker="X", color="#e53e3e", label="failed"),
}


def save_figure(fig, figdir: Path, name: str) -> list[Path]:
    figdir.mkdir(parents=True, exist_ok=True)
    paths = [figdir / f"{name}.png", figdir / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def _heat(ax, pts: pd.DataFrame, col: str, cmap: str, vmin=None, vmax=None):
    ds, pes = np.sort(pts["d"].unique()), np.sort(pts["Pe"].unique())
    grid = np.full((len(pes), len(ds)), np.nan)
    for _, r in pts.iterrows():
        grid[np.searchsorted(pes, r["Pe"]), np.searchsorted(ds, r["d"])] = r[col]

    def edges(v):
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        m = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - m[0]], m, [2 * v[-1] - m[-1]]])

    return ax.pcolormesh(
        edges(ds), edges(pes), np.ma.masked_invalid(grid), cmap=cmap, vmin=vmin, vmax=vmax, shading="flat"
    )


#: edge of a marker drawn by its structural label (Pe = 0, where D̄_eff and so the dynamical label are undefined)
STRUCTURE_EDGE = dict(edgecolor="black", linewidth=1.6)


def display_labels(points: pd.DataFrame, label_col: str = "label_A") -> pd.DataFrame:
    """The label each point is drawn with, and whether it comes from structure.

    Points whose ``label_col`` is 'undefined' (Pe = 0: D̄_eff is NaN, so neither the
    dynamical label nor method A/B apply) are drawn by ``label_structural``
    ('solid' if ⟨|Ψ6|⟩ > 0.5, else 'liquid'; recomputed from ``psi6_mean`` when the
    column is missing).  Returns N, d, Pe, label, by_structure.
    """
    from .phases import structural_label

    out = points[["N", "d", "Pe"]].copy()
    lab = points[label_col].astype(str).to_numpy()
    if "label_structural" in points:
        struct = points["label_structural"].astype(str).to_numpy()
    else:
        struct = np.array([structural_label(v) for v in points["psi6_mean"]])
    undefined = lab == "undefined"
    out["label"] = np.where(undefined, struct, lab)
    out["by_structure"] = undefined & (struct != "undefined")
    return out


def draw_phase_diagram(points: pd.DataFrame, figdir: str | Path, label_col: str = "label_A") -> list[Path]:
    """Phase diagram panels, one column per N (labels over ⟨|Ψ6|⟩; |Ψ6| standard error below).

    Pe = 0 points carry their structural label, with a black edge and their own legend
    entry; the labels drawn are written to ``phase_diagram_labels.csv`` beside the figure.
    """
    figdir = Path(figdir)
    Ns = sorted(points["N"].unique())
    shown = display_labels(points, label_col)
    fig, axes = plt.subplots(2, len(Ns), figsize=(4.2 * len(Ns), 7.0), squeeze=False, constrained_layout=True)
    for k, N in enumerate(Ns):
        pts = points[points["N"] == N]
        lab = shown[shown["N"] == N]
        ax = axes[0, k]
        m = _heat(ax, pts, "psi6_mean", "viridis", 0.0, 1.0)
        fig.colorbar(m, ax=ax, label=r"$\langle|\Psi_6|\rangle$")
        for (name, by_structure), g in lab.groupby(["label", "by_structure"], sort=True):
            st = dict(LABEL_STYLE.get(name, LABEL_STYLE["failed"]))
            edge = dict(edgecolor="white", linewidth=0.8)
            if by_structure:
                st["label"] = f"Pe = 0: by structure ({name})"
                edge = STRUCTURE_EDGE
            ax.scatter(g["d"], g["Pe"], s=40, zorder=3, **edge, **st)
        ax.set_title(f"N = {N}: phases ({label_col.replace('label_', 'method ')})")
        ax.set_xlabel("deformability d = ε/α")
        ax.set_ylabel(r"Péclet number Pe = $v_0/(D_r R)$")
        ax.legend(fontsize=7, loc="upper right", framealpha=0.8)
        ax2 = axes[1, k]
        m2 = _heat(ax2, pts, "psi6_sem", "magma")
        fig.colorbar(m2, ax=ax2, label=r"standard error of $|\Psi_6|$")
        ax2.scatter(pts["d"], pts["Pe"], s=8, color="white", zorder=3)
        ax2.set_xlabel("deformability d = ε/α")
        ax2.set_ylabel("Pe")
        ax2.set_title(f"N = {N}: fluctuations of |Ψ6|")
    figdir.mkdir(parents=True, exist_ok=True)
    shown.to_csv(figdir / "phase_diagram_labels.csv", index=False)
    return save_figure(fig, figdir, "phase_diagram")


def _load_batches(results: Path):
    import h5py

    out = []
    for f in sorted((results / "trajectories").glob("batch_*.h5")):
        with h5py.File(f, "r") as h:
            par = {k: h["parameters"][k][()] for k in h["parameters"]}
            t = h["observables/psi6/time"][()]
            psi6 = h["observables/psi6/value"][()]
            defects = h["observables/defects/value"][()]
            Dr = json.loads(h["parameters"].attrs["config"])["model"]["Dr"]
        msd_path = f.with_name(f.stem + "_msd.json")
        msd = json.loads(msd_path.read_text()) if msd_path.exists() else None
        out.append((par, t, psi6, defects, Dr, msd))
    return out


def draw_series(results: Path, chosen: list[tuple[float, float]]) -> list[Path]:
    """|Ψ6|(t), ⟨|ΔN_nn|⟩(t) and the PDF of |Ψ6| for chosen (d, Pe), first replica of each."""
    from .phases import pdf

    data = _load_batches(results)
    if not chosen:
        return []
    fig, axes = plt.subplots(
        len(chosen),
        2,
        figsize=(9, 2.2 * len(chosen)),
        squeeze=False,
        constrained_layout=True,
        gridspec_kw={"width_ratios": [3, 1]},
    )
    for k, (d, pe) in enumerate(chosen):
        ax, axp = axes[k]
        for par, t, psi6, defects, Dr, _ in data:
            hit = np.flatnonzero(np.isclose(par["d"], d) & np.isclose(par["Pe"], pe))
            if hit.size:
                b = hit[0]
                ax.plot(Dr * t, psi6[:, b], lw=0.8, color="#2b6cb0", label=r"$|\Psi_6|$")
                ax.plot(Dr * t, defects[:, b], lw=0.8, color="#dd6b20", label=r"$\langle|\Delta N_{nn}|\rangle$")
                c, h = pdf(psi6[:, b])
                axp.plot(h, c, color="#2b6cb0")
                break
        ax.set_ylim(0, 1)
        ax.set_ylabel(f"d={d:g}, Pe={pe:g}")
        ax.legend(fontsize=7, loc="upper right")
        axp.set_xlabel(r"PDF of $|\Psi_6|$")
        axp.set_ylim(0, 1)
    axes[-1, 0].set_xlabel(r"time $D_r t$")
    return save_figure(fig, results / "figures", "psi6_series")


def draw_msd(results: Path) -> list[Path]:
    """Replica-averaged MSD(t)/R² against D_r t, one curve per (d, Pe)."""
    data = _load_batches(results)
    curves: dict[tuple[float, float], list[np.ndarray]] = {}
    lag = None
    Dr = 1e-4
    for par, _, _, _, dr_b, msd in data:
        if msd is None:
            continue
        Dr = dr_b
        lag = np.asarray(msd["lag_time"])
        for b, m in enumerate(msd["value"]):
            if par["status"][b] in (b"ok", "ok"):
                curves.setdefault((float(par["d"][b]), float(par["Pe"][b])), []).append(np.asarray(m))
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    cmap = plt.get_cmap("plasma")
    keys = sorted(curves)
    for i, key in enumerate(keys):
        m = np.mean(curves[key], axis=0)
        ax.loglog(
            Dr * lag[1:],
            m[1:] / 144.0,
            color=cmap(i / max(len(keys) - 1, 1)),
            lw=1,
            label=f"d={key[0]:g}, Pe={key[1]:g}",
        )
    ax.set_xlabel(r"lag $D_r t$")
    ax.set_ylabel(r"MSD / $R^2$ (rest frame)")
    if len(keys) <= 12:
        ax.legend(fontsize=6)
    return save_figure(fig, results / "figures", "msd")


def _replica_matrix(replicas: pd.DataFrame, N: int, d: float, pe: np.ndarray) -> np.ndarray:
    """(P, R) time-averaged |Ψ6| of the healthy replicas of each Pe at (N, d); NaN where missing."""
    r = replicas[(replicas["N"] == N) & np.isclose(replicas["d"], d) & (replicas["status"] == "ok")]
    R = max(int(r.groupby("Pe").size().max()) if len(r) else 1, 1)
    out = np.full((len(pe), R), np.nan)
    for k, p in enumerate(pe):
        v = r[np.isclose(r["Pe"], p)]["psi6_mean"].to_numpy(float)
        out[k, : len(v)] = v
    return out


def draw_fss(
    points: pd.DataFrame, results: Path, replicas: pd.DataFrame | None = None, n_boot: int = 200
) -> list[Path]:
    """FSS collapse at every d that has at least two N with at least four Pe each.

    With the per-replica table (replicas.csv), errors are the bootstrap over replicas
    (:func:`analysis.fss.fit_fss_replicas`); without it, the 1 % residual rise.
    """
    from .fss import fit_fss, fit_fss_replicas

    paths = []
    for d, g in points.groupby("d"):
        sets = [(N, s.sort_values("Pe")) for N, s in g.groupby("N") if len(s) >= 4]
        if len(sets) < 2:
            continue
        sizes = [N for N, _ in sets]
        pe = [s["Pe"].to_numpy() for _, s in sets]
        psi = [s["psi6_mean"].to_numpy() for _, s in sets]
        if any(np.any(~np.isfinite(p)) or np.any(p <= 0) for p in psi):
            continue
        if replicas is not None and len(replicas):
            reps = [_replica_matrix(replicas, N, d, p) for N, p in zip(sizes, pe, strict=True)]
            fit = fit_fss_replicas(sizes, pe, reps, n_boot=n_boot)
            err, how = fit.errors_bootstrap, f"bootstrap over replicas, {n_boot}×"
        else:
            fit = fit_fss(sizes, pe, psi)
            err, how = fit.errors, "1 % residual rise"
        fig, ax = plt.subplots(figsize=(5, 4), constrained_layout=True)
        for N, (x, y) in zip(sizes, fit.collapse(sizes, pe, psi), strict=True):
            ax.plot(x, y, "o-", ms=3, label=f"N = {N}")
        ax.set_xlabel(r"$p N^{\nu}$, $p = Pe/Pe^* - 1$")
        ax.set_ylabel(r"$|\Psi_6| N^{-\zeta}$")
        ax.set_title(
            f"d = {d:g}: Pe* = {fit.pe_star:.3f}({err[0]:.3f}), ν = {fit.nu:.2f}({err[1]:.2f}), "
            f"ζ = {fit.zeta:.3f}({err[2]:.3f})\nerrors: {how}",
            fontsize=8,
        )
        ax.legend(fontsize=7)
        paths += save_figure(fig, results / "figures", f"fss_collapse_d{d:g}")
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m analysis.phase_diagram",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("results", help="a sweep's output directory (holds points.csv)")
    p.add_argument("--points", nargs="*", default=None, metavar="d,Pe", help="points for the |Ψ6| series figure")
    p.add_argument("--labels", default="label_A", choices=["label_A", "label_B", "label_dynamical"])
    a = p.parse_args(argv)
    res = Path(a.results)
    pts_file = res / "points.csv"
    if not pts_file.exists():
        print(f"error: {pts_file} not found (run the sweep first)", file=sys.stderr)
        return 2
    points = pd.read_csv(pts_file)
    made = draw_phase_diagram(points, res / "figures", a.labels)
    if a.points is None:
        # default: the lowest, middle and highest Pe at the smallest d
        d0 = points["d"].min()
        pes = np.sort(points[points["d"] == d0]["Pe"].unique())
        chosen = [(d0, pes[0]), (d0, pes[len(pes) // 2]), (d0, pes[-1])]
    else:
        chosen = [tuple(float(v) for v in s.split(",")) for s in a.points]
    made += draw_series(res, chosen)
    made += draw_msd(res)
    rep_file = res / "replicas.csv"
    made += draw_fss(points, res, pd.read_csv(rep_file) if rep_file.exists() else None)
    for m in made:
        print(m)
    return 0


if __name__ == "__main__":
    sys.exit(main())
