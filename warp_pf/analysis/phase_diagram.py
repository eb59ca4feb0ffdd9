"""Figures of a sweep: ``python -m warp_pf.analysis.phase_diagram RESULTS_DIR [--points d,Pe ...]``.

Draws into RESULTS_DIR/figures (PNG and vector PDF):

* ``phase_diagram``: per N, the (d, Pe) points coloured by label (solid / liquid /
  SL, method A) over a heat map of ⟨|Ψ6|⟩, and a second row with the heat map of
  the standard error of |Ψ6| with the two thresholds of method A drawn on it (SM Figs. S3,
  S7); Pe = 0 points, where D̄_eff is undefined, are drawn by their structural label
  (⟨|Ψ6|⟩ > 0.5: solid) with a black edge, and ``phase_diagram_labels.csv`` records the
  label each point was drawn with;
* ``phase_diagram_sl``: the intermittent (SL) region by method A and by method B side by
  side, one column per N (SM Fig. S8);
* ``psi6_series``: |Ψ6|(t) and its PDF for chosen points (main text Fig. 3);
* ``msd``: replica-averaged MSD curves (SM Fig. S1);
* ``fss_collapse``: the finite-size-scaling collapse when several N share a d (SM Fig. S12),
  with the bootstrap over replicas (from replicas.csv) as its error and the SM's 1 %-rise errors
  beside it.

Heat-map tiles span midpoint to midpoint between grid values and stop at the first and
last sampled value (no tile reaches outside the sampled range), ticks sit at the grid's
values, and the colours are colour-blind safe (cividis/viridis maps, Okabe–Ito markers).
When RESULTS_DIR/config.json sets the label thresholds away from the paper's (a short run
scales them, see ensembles/demo.toml), the figures say so.  Everything is read from the
tables and the observables of the trajectories (MSD curves included), so a RESULTS_DIR
kept with ``run.keep = "series"`` (no positions, no fields) draws the same figures.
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
from matplotlib.colors import LogNorm  # noqa: E402

from .._version import add_version
from .fss import fit_fss, fit_fss_replicas
from .phases import Thresholds, min_run_samples, pdf, structural_label, undecided

# Okabe & Ito's palette (distinguishable with every common colour-vision deficiency), one
# marker shape per label as well, so the labels never rest on colour alone
LABEL_STYLE = {
    "solid": dict(marker="s", color="#0072B2", label="solid"),
    "liquid": dict(marker="o", color="#D55E00", label="liquid"),
    "SL": dict(marker="^", color="#E69F00", label="SL (intermittent)"),
    "undefined": dict(marker="x", color="#999999", label="Pe = 0 (D_eff undefined)"),
    "failed": dict(marker="X", color="#000000", label="failed"),
}
#: a ring around the marker of a point whose label its data cannot decide (phases.undecided)
UNDECIDED_STYLE = dict(
    s=150, facecolors="none", edgecolors="black", linewidths=1.1, linestyles="--", label="undecided (±2 s.e.)"
)
#: heat maps: cividis (designed for colour-vision deficiency) for ⟨|Ψ6|⟩, viridis for the standard error
PSI_CMAP, SEM_CMAP = "cividis", "viridis"
#: the label thresholds of the paper (warp_pf.analysis.phases.Thresholds defaults)
PAPER_THRESHOLDS = {"d_eff_threshold": 5e-4, "psi6_sem_threshold": 5e-4}


def save_figure(fig, figdir: Path, name: str) -> list[Path]:
    figdir.mkdir(parents=True, exist_ok=True)
    paths = [figdir / f"{name}.png", figdir / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def load_config(results: str | Path) -> dict | None:
    """The sweep's config.json of a RESULTS_DIR (None when absent or unreadable)."""
    p = Path(results) / "config.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def label_thresholds(config: dict | None) -> dict[str, float]:
    """``{"d_eff_threshold", "psi6_sem_threshold"}`` of a sweep's config (the paper's without one)."""
    an = (config or {}).get("analysis", {})
    return {k: float(an.get(k, v)) for k, v in PAPER_THRESHOLDS.items()}


def threshold_note(config: dict | None) -> str | None:
    """A line for the figure when the label thresholds differ from the paper's, else None."""
    th = label_thresholds(config)
    if th == PAPER_THRESHOLDS:
        return None
    return (
        f"thresholds scaled for a short run: D̄_eff > {th['d_eff_threshold']:g}, "
        f"s.e. of $|\\Psi_6|$ > {th['psi6_sem_threshold']:g} (paper: 5e-4 and 5e-4)"
    )


def log_axis(v: np.ndarray) -> bool:
    """Draw the grid values ``v`` on a log axis: all positive and spanning a factor ≥ 10.

    Our d grid over the paper's range, 0.1 … 4.0 with 0.25 and 0.3 beside 0.1, is unreadable on a
    linear axis.
    """
    v = np.asarray(v, dtype=np.float64)
    return bool(len(v) > 1 and v.min() > 0 and v.max() / v.min() >= 10)


def tile_edges(v: np.ndarray, log: bool = False) -> np.ndarray:
    """Edges of heat-map tiles centred on the sorted grid values ``v``, inside [v[0], v[-1]].

    Inner edges are the midpoints between neighbours (geometric means on a log axis); the
    outer edges are the first and last value themselves, so the end tiles are half tiles and
    nothing is drawn outside the sampled range (an extrapolated edge reached d < 0 on a coarse
    grid).  A single value gets a tile of ±5 % of its size (±0.05 at 0), the one case that must
    leave the range.
    """
    v = np.asarray(v, dtype=np.float64)
    if len(v) == 1:
        h = 0.05 * max(abs(v[0]), 1.0)
        return np.array([v[0] - h, v[0] + h])
    mid = np.sqrt(v[1:] * v[:-1]) if log else 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0]], mid, [v[-1]]])


def _grid(pts: pd.DataFrame, col: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d values, Pe values, (Pe, d) array of ``col``; NaN where the grid has no point)."""
    ds, pes = np.sort(pts["d"].unique()), np.sort(pts["Pe"].unique())
    grid = np.full((len(pes), len(ds)), np.nan)
    for _, r in pts.iterrows():
        grid[np.searchsorted(pes, r["Pe"]), np.searchsorted(ds, r["d"])] = r[col]
    return ds, pes, grid


def _heat(ax, pts: pd.DataFrame, col: str, cmap: str, vmin=None, vmax=None, norm=None):
    ds, pes, grid = _grid(pts, col)
    kw = dict(norm=norm) if norm is not None else dict(vmin=vmin, vmax=vmax)
    logx = log_axis(ds)
    m = ax.pcolormesh(
        tile_edges(ds, logx), tile_edges(pes), np.ma.masked_invalid(grid), cmap=cmap, shading="flat", **kw
    )
    _grid_axes(ax, ds, pes)
    return m


def _grid_axes(ax, ds: np.ndarray, pes: np.ndarray) -> None:
    """Ticks at the grid's values (d on a log axis when it spans a decade, with unlabelled minor
    ticks at 2…9 × each decade so the scale reads); limits a little beyond the outer points so
    their markers show."""
    from matplotlib.ticker import LogLocator, NullFormatter, NullLocator

    logx = log_axis(ds)
    if logx:
        ax.set_xscale("log")
    for axis, v, setlim, log in ((ax.xaxis, ds, ax.set_xlim, logx), (ax.yaxis, pes, ax.set_ylim, False)):
        axis.set_ticks(v)
        axis.set_ticklabels([f"{x:g}" for x in v])
        if log:
            axis.set_minor_locator(LogLocator(subs=np.arange(2, 10)))
            axis.set_minor_formatter(NullFormatter())
        else:
            axis.set_minor_locator(NullLocator())
        if len(v) == 1:
            setlim(*tile_edges(v))
        elif log:
            f = (v[-1] / v[0]) ** 0.04
            setlim(v[0] / f, v[-1] * f)
        else:
            span = v[-1] - v[0]
            setlim(v[0] - 0.04 * span, v[-1] + 0.04 * span)
    if len(ds) > 8:
        ax.tick_params(axis="x", labelrotation=90)
    ax.tick_params(labelsize=7)


#: edge of a marker drawn by its structural label (Pe = 0, where D̄_eff and so the dynamical label are undefined)
STRUCTURE_EDGE = dict(edgecolor="black", linewidth=1.6)


def undecided_for(points: pd.DataFrame, label_col: str, config: dict | None = None) -> np.ndarray:
    """(P,) whether each point's ``label_col`` label is undecided (:func:`warp_pf.analysis.phases.undecided`).

    From the errors in points.csv (``D_eff_se``, ``psi6_sem_se``) under the thresholds of ``config``,
    per method (method A also rests on SE(|Ψ6|)); from the ``undecided`` column where a table has only
    that; all False for a table from before either.
    """
    if {"D_eff_se", "psi6_sem_se"} <= set(points.columns):
        th = label_thresholds(config)
        t = Thresholds(d_eff=th["d_eff_threshold"], psi6_sem=th["psi6_sem_threshold"])
        cols = ("D_eff", "D_eff_se", "psi6_sem", "psi6_sem_se")
        return np.array([undecided(*(float(r[c]) for c in cols), t).method(label_col) for _, r in points.iterrows()])
    if "undecided" in points:
        return points["undecided"].astype(bool).to_numpy()
    return np.zeros(len(points), dtype=bool)


def display_labels(points: pd.DataFrame, label_col: str = "label_A", config: dict | None = None) -> pd.DataFrame:
    """The label each point is drawn with, whether it comes from structure, and whether it is undecided.

    Points whose ``label_col`` is 'undefined' (Pe = 0: D̄_eff is NaN, so neither the
    dynamical label nor method A/B apply) are drawn by ``label_structural``
    ('solid' if ⟨|Ψ6|⟩ > 0.5, else 'liquid'; recomputed from ``psi6_mean`` when the
    column is missing).  ``undecided``: :func:`undecided_for`.  Returns N, d, Pe, label,
    by_structure, undecided.
    """

    out = points[["N", "d", "Pe"]].copy()
    lab = points[label_col].astype(str).to_numpy()
    if "label_structural" in points:
        struct = points["label_structural"].astype(str).to_numpy()
    else:
        struct = np.array([structural_label(v) for v in points["psi6_mean"]])
    undefined = lab == "undefined"
    out["label"] = np.where(undefined, struct, lab)
    out["by_structure"] = undefined & (struct != "undefined")
    out["undecided"] = undecided_for(points, label_col, config)
    return out


def _label_markers(ax, lab: pd.DataFrame) -> None:
    """The points of ``lab`` (display_labels rows of one N) as label markers, with a legend."""
    for (name, by_structure), g in lab.groupby(["label", "by_structure"], sort=True):
        st = dict(LABEL_STYLE.get(name, LABEL_STYLE["failed"]))
        edge = dict(edgecolor="white", linewidth=0.8)
        if by_structure:
            st["label"] = f"Pe = 0: by structure ({name})"
            edge = STRUCTURE_EDGE
        ax.scatter(g["d"], g["Pe"], s=40, zorder=3, **edge, **st)
    if "undecided" in lab and lab["undecided"].any():
        u = lab[lab["undecided"].astype(bool)]
        ax.scatter(u["d"], u["Pe"], zorder=4, **UNDECIDED_STYLE)
    # inside its panel, in a band of headroom above the highest Pe, so it covers no point
    lo, hi = ax.get_ylim()
    rows = (lab.groupby(["label", "by_structure"]).ngroups + bool(lab.get("undecided", pd.Series()).any()) + 1) // 2
    ax.set_ylim(lo, hi + (0.07 + 0.06 * rows) * (hi - lo))
    ax.legend(fontsize=7, loc="upper center", ncol=2, framealpha=0.9, borderaxespad=0.3, handletextpad=0.3)


def method_b_note(config: dict | None) -> str | None:
    """A line for method B's panels when the run is too short for it to return SL at all, else None.

    ``min_jumps`` jumps need ``min_jumps + 1`` dwells of ``min_duration``/D_r (the config's
    protocol, numerics, model and analysis; :attr:`warp_pf.config.Sweep.method_b_reachable`).
    """
    try:
        pr, an = config["protocol"], config["analysis"]
        dt, Dr = config["numerics"]["dt"], config["model"]["Dr"]
        samples = pr["production_steps"] // pr["sample_every"]
        run = min_run_samples(an["min_duration"], Dr, pr["sample_every"] * dt)
        need = an["min_jumps"] + 1
    except (TypeError, KeyError):
        return None
    dwells = samples // max(run, 1)
    if dwells >= need:
        return None
    return f"cannot return SL here: {samples} samples hold {dwells} dwells of {an['min_duration']:g}/D_r, {need} needed"


def _note(fig, config: dict | None) -> None:
    note = threshold_note(config)
    if note:
        fig.text(0.5, -0.01, note, ha="center", va="top", fontsize=8, color="#CC79A7")


#: how the method-A thresholds are drawn on the standard-error panel (white with a black outline
#: reads on every colour of the map; dashed black for D̄_eff)
THRESHOLD_STYLE = {
    "psi6_sem_threshold": dict(colors="white", linestyles="solid", text=r"s.e. of $|\Psi_6|$"),
    "d_eff_threshold": dict(colors="black", linestyles="dashed", text="D̄_eff"),
}


def _threshold_lines(ax, pts: pd.DataFrame, th: dict[str, float]) -> list[str]:
    """Contours of the method-A thresholds on a (d, Pe) panel; returns the legend texts drawn.

    SL (method A) is the region above both.  A contour needs at least a 2 × 2 grid and a
    threshold inside the range of the values.
    """
    from matplotlib import patheffects
    from matplotlib.lines import Line2D

    ds, pes, sem = _grid(pts, "psi6_sem")
    drawn, handles = [], []
    if len(ds) < 2 or len(pes) < 2:
        return drawn
    de = _grid(pts, "D_eff")[2] if "D_eff" in pts else np.full_like(sem, np.nan)
    outline = [patheffects.withStroke(linewidth=2.6, foreground="black")]
    for key, z in (("psi6_sem_threshold", sem), ("d_eff_threshold", de)):
        st, level = THRESHOLD_STYLE[key], th[key]
        z = np.ma.masked_invalid(z)
        if z.count() and z.min() < level < z.max():
            cs = ax.contour(
                ds, pes, z, levels=[level], colors=st["colors"], linestyles=st["linestyles"], linewidths=1.4
            )
            effects = outline if st["colors"] == "white" else []
            cs.set(path_effects=effects)
            text = f"{st['text']} = {level:g}"
            drawn.append(f"{text} ({'solid white' if st['colors'] == 'white' else 'dashed black'})")
            handles.append(
                Line2D([], [], color=st["colors"], ls=st["linestyles"], lw=1.4, path_effects=effects, label=text)
            )
    if handles:
        ax.legend(
            handles=handles,
            title="SL (method A): above both",
            title_fontsize=7,
            fontsize=7,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.2),
            ncol=2,
            frameon=False,
        )
    return drawn


def draw_phase_diagram(
    points: pd.DataFrame, figdir: str | Path, label_col: str = "label_A", config: dict | None = None
) -> list[Path]:
    """Phase diagram panels, one column per N (labels over ⟨|Ψ6|⟩; |Ψ6| standard error below).

    The standard-error panel carries the method-A thresholds (read from ``config``, by
    default RESULTS_DIR/config.json beside ``figdir``) on its colour bar and as contours.
    Pe = 0 points carry their structural label, with a black edge and their own legend
    entry; the labels drawn are written to ``phase_diagram_labels.csv`` beside the figure.
    """
    figdir = Path(figdir)
    config = load_config(figdir.parent) if config is None else config
    th = label_thresholds(config)
    Ns = sorted(points["N"].unique())
    shown = display_labels(points, label_col, config)
    fig, axes = plt.subplots(2, len(Ns), figsize=(4.6 * len(Ns), 9.0), squeeze=False, constrained_layout=True)
    for k, N in enumerate(Ns):
        pts = points[points["N"] == N]
        ax = axes[0, k]
        m = _heat(ax, pts, "psi6_mean", PSI_CMAP, 0.0, 1.0)
        fig.colorbar(m, ax=ax, label=r"$\langle|\Psi_6|\rangle$")
        _label_markers(ax, shown[shown["N"] == N])
        ax.set_title(f"N = {N}: phases ({label_col.replace('label_', 'method ')})")
        ax.set_xlabel("deformability d = ε/α")
        ax.set_ylabel(r"Péclet number Pe = $v_0/(D_r R)$")
        ax2 = axes[1, k]
        sem = pts["psi6_sem"].to_numpy(float)
        pos = sem[np.isfinite(sem) & (sem > 0)]
        # the standard error spans decades between solid and SL points: a log scale shows both
        norm = (
            LogNorm(min(pos.min(), th["psi6_sem_threshold"]), max(pos.max(), th["psi6_sem_threshold"]))
            if len(pos)
            else None
        )
        m2 = _heat(ax2, pts, "psi6_sem", SEM_CMAP, norm=norm)
        cb = fig.colorbar(m2, ax=ax2, label=r"standard error of $|\Psi_6|$")
        cb.ax.axhline(th["psi6_sem_threshold"], color="white", lw=2)
        cb.ax.axhline(th["psi6_sem_threshold"], color="black", lw=0.8)
        ax2.scatter(pts["d"], pts["Pe"], s=8, color="white", edgecolor="black", linewidth=0.4, zorder=3)
        ax2.set_xlabel("deformability d = ε/α")
        lines = _threshold_lines(ax2, pts, th)
        ax2.set_ylabel("Pe")
        ax2.set_title(f"N = {N}: fluctuations of " + r"$|\Psi_6|$", fontsize=10)
        if not lines:
            ax2.set_xlabel("deformability d = ε/α   (thresholds: on the colour bar)")
    _note(fig, config)
    figdir.mkdir(parents=True, exist_ok=True)
    shown.to_csv(figdir / "phase_diagram_labels.csv", index=False)
    return save_figure(fig, figdir, "phase_diagram")


def draw_sl_methods(points: pd.DataFrame, figdir: str | Path, config: dict | None = None) -> list[Path]:
    """The SL region by method A (standard error of |Ψ6|) and by method B (defect jumps), SM Fig. S8.

    One column per N, method A above method B, the labels over the ⟨|Ψ6|⟩ heat map; Pe = 0
    points by structure as in :func:`draw_phase_diagram`.  Points without a ``label_B``
    column are not drawn by method B (the figure says so).
    """
    figdir = Path(figdir)
    config = load_config(figdir.parent) if config is None else config
    Ns = sorted(points["N"].unique())
    methods = [c for c in ("label_A", "label_B") if c in points]
    fig, axes = plt.subplots(
        len(methods), len(Ns), figsize=(4.6 * len(Ns), 4.6 * len(methods)), squeeze=False, constrained_layout=True
    )
    what = {"label_A": "method A: s.e. of |Ψ6| and D̄_eff", "label_B": "method B: jumps of ⟨|ΔN_nn|⟩ and D̄_eff"}
    cannot = method_b_note(config)
    if cannot:
        what["label_B"] += f"\n{cannot}"
    for r, col in enumerate(methods):
        shown = display_labels(points, col, config)
        for k, N in enumerate(Ns):
            ax = axes[r, k]
            m = _heat(ax, points[points["N"] == N], "psi6_mean", PSI_CMAP, 0.0, 1.0)
            _label_markers(ax, shown[shown["N"] == N])
            ax.set_title(f"N = {N}, {what[col]}", fontsize=9)
            ax.set_xlabel("deformability d")
            ax.set_ylabel("Pe")
        fig.colorbar(m, ax=axes[r, -1], label=r"$\langle|\Psi_6|\rangle$")
    _note(fig, config)
    return save_figure(fig, figdir, "phase_diagram_sl")


def _load_batches(results: Path):
    """Per batch: (parameters, time, |Ψ6|(t), ⟨|ΔN_nn|⟩(t), config, MSD curves or None).

    Only the observables (the MSD curves among them, ``observables/msd``) and parameters of the
    trajectory are read: present whatever run.keep.
    """
    import h5py

    out = []
    for f in sorted((results / "trajectories").glob("batch_*.h5")):
        with h5py.File(f, "r") as h:
            par = {k: h["parameters"][k][()] for k in h["parameters"]}
            t = h["observables/psi6/time"][()]
            psi6 = h["observables/psi6/value"][()]
            defects = h["observables/defects/value"][()]
            cfg = json.loads(h["parameters"].attrs["config"])
            msd = None
            if "observables/msd" in h:
                v = h["observables/msd/value"][()]
                msd = {"lag_time": h["observables/msd/lag_time"][()], "value": [v[:, b] for b in range(v.shape[1])]}
        out.append((par, t, psi6, defects, cfg, msd))
    return out


def _unique_points(chosen) -> list[tuple[float, float]]:
    """``chosen`` without repeats (to 1e-9), in order."""
    out: list[tuple[float, float]] = []
    for d, pe in chosen:
        if not any(abs(d - a) < 1e-9 and abs(pe - b) < 1e-9 for a, b in out):
            out.append((float(d), float(pe)))
    return out


def default_series_points(points: pd.DataFrame, most_sl: int = 2) -> list[tuple[float, float]]:
    """The most solid point (highest ⟨|Ψ6|⟩), the most liquid (lowest) and the SL points by method A or B
    (the ``most_sl`` with the largest SE(|Ψ6|)), each once, motile points first (Pe = 0 has no dynamics)."""
    pts = points[np.isfinite(points["psi6_mean"].astype(float))]
    if not len(pts):
        return []
    motile = pts[pts["Pe"] > 0] if (pts["Pe"] > 0).any() else pts
    chosen = [motile.loc[motile["psi6_mean"].idxmax()], motile.loc[motile["psi6_mean"].idxmin()]]
    sl = pts[(pts.get("label_A") == "SL") | (pts.get("label_B") == "SL")] if "label_A" in pts else pts.iloc[:0]
    chosen += [r for _, r in sl.sort_values("psi6_sem", ascending=False).head(most_sl).iterrows()]
    return _unique_points([(float(r["d"]), float(r["Pe"])) for r in chosen])


def draw_series(results: Path, chosen: list[tuple[float, float]]) -> list[Path]:
    """|Ψ6|(t), ⟨|ΔN_nn|⟩(t) and the PDF of |Ψ6| for chosen (d, Pe), first healthy replica of each.

    Repeated points are drawn once; a point not in the sweep gets an empty row saying so.
    """

    data = _load_batches(results)
    chosen = _unique_points(chosen)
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
        found, seen = False, False
        for par, t, psi6, defects, cfg, _ in data:
            seen = seen or bool(np.any(np.isclose(par["d"], d) & np.isclose(par["Pe"], pe)))
            ok = np.array([s in (b"ok", "ok") for s in par["status"]])
            hit = np.flatnonzero(np.isclose(par["d"], d) & np.isclose(par["Pe"], pe) & ok)
            if hit.size:
                b, Dr = hit[0], cfg["model"]["Dr"]
                (l1,) = ax.plot(Dr * t, psi6[:, b], lw=0.8, color="#0072B2", label=r"$|\Psi_6|$ (left)")
                # the defect fraction is 0 … ~0.5: on its own axis it is not flattened against |Ψ6|'s 0 … 1
                axd = ax.twinx()
                (l2,) = axd.plot(
                    Dr * t, defects[:, b], lw=0.8, color="#D55E00", label=r"$\langle|\Delta N_{nn}|\rangle$ (right)"
                )
                axd.set_ylim(0, max(0.1, 1.1 * float(np.nanmax(defects[:, b]))))
                axd.set_ylabel(r"$\langle|\Delta N_{nn}|\rangle$", color="#D55E00", fontsize=8)
                axd.tick_params(axis="y", colors="#D55E00", labelsize=7)
                c, h = pdf(psi6[:, b])
                axp.plot(h, c, color="#0072B2")
                ax.legend(handles=[l1, l2], fontsize=7, loc="lower left", framealpha=0.85)
                found = True
                break
        if not found:
            why = (
                "no trajectories here (a merged directory: draw from its shards)"
                if not data
                else "no healthy replica at this point"
                if seen
                else "not a point of this sweep"
            )
            ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes)
        ax.set_ylim(0, 1)
        ax.set_ylabel(f"d = {d:g}, Pe = {pe:g}\n" + r"$|\Psi_6|$", fontsize=8)
        axp.set_xlabel(r"PDF of $|\Psi_6|$")
        axp.set_ylabel(r"$|\Psi_6|$", fontsize=8)
        axp.set_ylim(0, 1)
    axes[-1, 0].set_xlabel(r"time $D_r t$")
    return save_figure(fig, results / "figures", "psi6_series")


def draw_msd(results: Path) -> list[Path]:
    """Replica-averaged MSD(t)/R² against D_r t, one curve per (d, Pe), from the stored MSD curves."""
    data = _load_batches(results)
    curves: dict[tuple[float, float], list[np.ndarray]] = {}
    lag = None
    Dr, R = 1e-4, 12.0
    for par, _, _, _, cfg, msd in data:
        if msd is None:
            continue
        Dr, R = cfg["model"]["Dr"], cfg["model"]["R"]
        lag = np.asarray(msd["lag_time"])
        for b, m in enumerate(msd["value"]):
            if par["status"][b] in (b"ok", "ok"):
                curves.setdefault((float(par["d"][b]), float(par["Pe"][b])), []).append(np.asarray(m))
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    keys = sorted(curves)
    lo_hi = []
    for i, key in enumerate(keys):
        c = np.asarray(curves[key])
        m = c.mean(axis=0)
        colour = cmap(i / max(len(keys) - 1, 1))
        x, y = Dr * lag[1:], m[1:] / R**2
        ax.loglog(x, y, color=colour, lw=1, label=f"d = {key[0]:g}, Pe = {key[1]:g}")
        if len(c) > 1:  # the standard error over the replicas, where there are several
            se = c.std(axis=0, ddof=1)[1:] / np.sqrt(len(c)) / R**2
            ax.fill_between(x, np.maximum(y - se, y * 1e-3), y + se, color=colour, alpha=0.25, lw=0)
        lo_hi.append((y[0], y[-1]))
    if keys:
        cfg = data[0][4]
        w = cfg.get("analysis", {}).get("deff_window", [0.25, 0.75])
        T = Dr * lag[-1]
        ax.axvspan(w[0] * T, w[1] * T, color="#999999", alpha=0.15, lw=0, label=r"$D_{\rm eff}$ fit window")
        # guides through the lowest curve's first point: ballistic ∝ t², diffusive ∝ t
        x0, y0 = Dr * lag[1], min(a for a, _ in lo_hi) / 2
        xs = np.array([x0, T])
        ax.loglog(xs, y0 * (xs / x0) ** 2, "k:", lw=0.8, label=r"$\propto t^2$")
        ax.loglog(xs, y0 * (xs / x0), "k--", lw=0.8, label=r"$\propto t$")
        ax.set_ylim(min(a for a, _ in lo_hi) / 4, 2 * max(b for _, b in lo_hi))
    if not keys:
        ax.text(0.5, 0.5, "no MSD curves (observables/msd)", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(r"lag $D_r t$")
    ax.set_ylabel(r"MSD / $R^2$ (rest frame)")
    if 0 < len(keys) <= 12:
        ax.legend(fontsize=6, loc="upper left", framealpha=0.85)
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

    The residual is :func:`warp_pf.analysis.fss.fit_fss`'s default (the SM's, normalised).  The title
    gives the SM's 1 % residual-rise errors and, with the per-replica table (replicas.csv), the
    bootstrap over replicas (:func:`warp_pf.analysis.fss.fit_fss_replicas`) beside them.
    """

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
        else:
            fit = fit_fss(sizes, pe, psi)
        e, b = fit.errors, fit.errors_bootstrap
        lines = [f"d = {d:g}: Pe* = {fit.pe_star:.3f}, ν = {fit.nu:.2f}, ζ = {fit.zeta:.3f}  ({fit.kind} residual)"]
        # the bootstrap is the error; the SM's 1 % rise (a few times smaller on synthetic data) beside it
        if np.all(np.isfinite(b)):
            lines.append(f"error, bootstrap over replicas ({n_boot}×): ±{b[0]:.3f}, ±{b[1]:.2f}, ±{b[2]:.3f}")
        lines.append(f"beside it, the SM's 1 % residual rise: ±{e[0]:.3f}, ±{e[1]:.3f}, ±{e[2]:.3f}")
        if fit.at_bound:
            lines.append("ζ is on its bound: no interior minimum of the residual")
        fig, ax = plt.subplots(figsize=(5, 4), constrained_layout=True)
        # the replicas' standard error of ⟨|Ψ6|⟩ where the table has it (a table of one replica per point has not)
        spread = [
            s["psi6_replica_spread"].to_numpy(float) if "psi6_replica_spread" in s else np.full(len(s), np.nan)
            for _, s in sets
        ]
        for N, (x, y), ps, sp in zip(sizes, fit.collapse(sizes, pe, psi), psi, spread, strict=True):
            # scaled as the point is
            yerr = np.where(np.isfinite(sp), sp * y / ps, 0.0)
            ax.errorbar(x, y, yerr=yerr, fmt="o-", ms=3, capsize=2, lw=1, label=f"N = {N}")
        ax.set_xlabel(r"$p N^{\nu}$, $p = Pe/Pe^* - 1$")
        ax.set_ylabel(r"$|\Psi_6| N^{-\zeta}$")
        ax.set_title("\n".join(lines), fontsize=7.5)
        ax.legend(fontsize=7)
        paths += save_figure(fig, results / "figures", f"fss_collapse_d{d:g}")
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.analysis.phase_diagram",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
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
    config = load_config(res)
    made = draw_phase_diagram(points, res / "figures", a.labels, config=config)
    made += draw_sl_methods(points, res / "figures", config=config)
    if a.points is None:
        chosen = default_series_points(points)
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
