"""The figures of a sweep's tables (PNG and vector PDF, into RESULTS_DIR/figures):

* ``phase_diagram``: per N, the (d, Pe) points coloured by label (solid / liquid /
  SL, method A) over a heat map of ⟨|Ψ6|⟩, and a second row with the heat map of
  the standard error of |Ψ6| with the two thresholds of method A drawn on it (SM Figs. S3,
  S7); Pe = 0 points, where D̄_eff is undefined, are drawn by their structural label
  (⟨|Ψ6|⟩ > 0.5: solid) with a black edge, and ``phase_diagram_labels.csv`` records the
  label each point was drawn with;
* ``phase_diagram_sl``: the intermittent (SL) region by method A and by method B side by
  side, one column per N (SM Fig. S8).

The curves (|Ψ6|(t), MSD, the FSS collapse) are :mod:`warp_pf.reports.curves`; the command line
that draws them all is :mod:`warp_pf.reports.phase_diagram`.  Heat-map tiles span midpoint to
midpoint between grid values and stop at the first and last sampled value (no tile reaches outside
the sampled range), ticks sit at the grid's values, and the colours are colour-blind safe
(cividis/viridis maps, Okabe–Ito markers).  When the sweep sets the label thresholds away from the
paper's (a short run scales them, see ensembles/demo.toml), the figures say so.

Importing this module switches matplotlib to its file backend (Agg): the runner's modules import it
only where they draw.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from ..analysis.phases import Thresholds, structural_label, undecided  # noqa: E402
from ..config import SCHEMA, Sweep  # noqa: E402
from ..results import ResultsDir  # noqa: E402
from .axes import TICK_SIZE, log_ticks, marker_margin  # noqa: E402

# Okabe & Ito's palette (distinguishable with every common colour-vision deficiency), one
# marker shape per label as well, so the labels never rest on colour alone
LABEL_STYLE = {
    "solid": dict(marker="s", color="#0072B2", label="solid"),
    "liquid": dict(marker="o", color="#D55E00", label="liquid"),
    "SL": dict(marker="^", color="#E69F00", label="SL (intermittent)"),
    "undefined": dict(marker="x", color="#999999", label="Pe = 0 (D_eff undefined)"),
    "failed": dict(marker="X", color="#000000", label="failed"),
    "undecided": dict(marker="D", color="#BBBBBB", label="undecided: the run cannot decide"),
}
#: a ring around the marker of a point whose label its data cannot decide (phases.undecided)
UNDECIDED_STYLE = dict(
    s=150, facecolors="none", edgecolors="black", linewidths=1.1, linestyles="--", label="undecided (note below)"
)
#: heat maps: cividis (designed for colour-vision deficiency) for ⟨|Ψ6|⟩, viridis for the standard error
PSI_CMAP, SEM_CMAP = "cividis", "viridis"
#: the label thresholds of the paper: the schema's defaults
PAPER_THRESHOLDS = {k: SCHEMA["analysis"][k][1] for k in ("d_eff_threshold", "psi6_sem_threshold")}


def save_figure(fig, figdir: Path, name: str) -> list[Path]:
    figdir.mkdir(parents=True, exist_ok=True)
    paths = [figdir / f"{name}.png", figdir / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def label_thresholds(sweep: Sweep | None) -> dict[str, float]:
    """``{"d_eff_threshold", "psi6_sem_threshold"}`` of a sweep (the paper's without one)."""
    if sweep is None:
        return dict(PAPER_THRESHOLDS)
    return {k: float(getattr(sweep.analysis, k)) for k in PAPER_THRESHOLDS}


def threshold_note(sweep: Sweep | None) -> str | None:
    """A line for the figure when the label thresholds differ from the paper's, else None."""
    th = label_thresholds(sweep)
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
    """Ticks at the grid's values, labelled at :data:`TICK_SIZE` (d on a log axis when it spans a decade,
    with unlabelled minor ticks at 2…9 × each decade so the scale reads); limits beyond the outer points
    so their markers never sit on the frame (:func:`marker_margin`)."""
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
        setlim(*marker_margin(v, log))
    if len(ds) > 8:
        ax.tick_params(axis="x", labelrotation=90)
    ax.tick_params(labelsize=TICK_SIZE)


#: edge of a marker drawn by its structural label (Pe = 0, where D̄_eff and so the dynamical label are undefined)
STRUCTURE_EDGE = dict(edgecolor="black", linewidth=1.6)


def undecided_for(points: pd.DataFrame, label_col: str, sweep: Sweep | None = None) -> np.ndarray:
    """(P,) whether each point's ``label_col`` label is undecided: the label reads 'undecided' (the run
    cannot decide it), or its numbers lie within two errors of their thresholds
    (:func:`warp_pf.analysis.phases.undecided`).

    The latter from the errors in points.csv (``D_eff_se``, ``psi6_sem_se``) under the thresholds of
    ``sweep``, per method (method A also rests on SE(|Ψ6|)); from the ``undecided`` column where a table
    has only that; all False for a table from before either.
    """
    said = (points[label_col].astype(str) == "undecided").to_numpy() if label_col in points else False
    return said | _close_to_thresholds(points, label_col, sweep)


def _close_to_thresholds(points: pd.DataFrame, label_col: str, sweep: Sweep | None) -> np.ndarray:
    if {"D_eff_se", "psi6_sem_se"} <= set(points.columns):
        th = label_thresholds(sweep)
        t = Thresholds(d_eff=th["d_eff_threshold"], psi6_sem=th["psi6_sem_threshold"])
        cols = ("D_eff", "D_eff_se", "psi6_sem", "psi6_sem_se")
        return np.array([undecided(*(float(r[c]) for c in cols), t).method(label_col) for _, r in points.iterrows()])
    if "undecided" in points:
        return points["undecided"].astype(bool).to_numpy()
    return np.zeros(len(points), dtype=bool)


def display_labels(points: pd.DataFrame, label_col: str = "label_A", sweep: Sweep | None = None) -> pd.DataFrame:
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
    out["undecided"] = undecided_for(points, label_col, sweep)
    if "why_undecided" in points:
        out["why_undecided"] = points["why_undecided"].fillna("").astype(str).to_numpy()
    return out


def undecided_note(points: pd.DataFrame, most: int = 6) -> str | None:
    """A figure's footnote: each undecided point with the head of each reason (``why_undecided`` up to its
    explanation), at most ``most`` points; None where none is undecided or the table has no reasons."""
    if "why_undecided" not in points:
        return None
    und = points[points["why_undecided"].fillna("").astype(str) != ""]
    if und.empty:
        return None
    lines = []
    for _, r in und.head(most).iterrows():
        heads = [": ".join(w.split(": ")[:2]) for w in str(r["why_undecided"]).split("; ")]
        text = f"N = {r['N']}, (d, Pe) = ({r['d']:g}, {r['Pe']:g}): " + "; ".join(heads)
        lines += textwrap.wrap(text, 110, subsequent_indent="    ")
    if len(und) > most:
        lines.append(f"… and {len(und) - most} more undecided point(s): why_undecided in points.csv")
    return "\n".join(lines)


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


def method_b_note(sweep: Sweep | None) -> str | None:
    """A line for method B's panels when the run is too short for it to return SL at all, else None
    (:attr:`warp_pf.config.Sweep.method_b_reachable`)."""
    if sweep is None or sweep.method_b_reachable:
        return None
    an = sweep.analysis
    return (
        f"cannot return SL here: {sweep.protocol.samples} samples hold at most {sweep.method_b_jumps[0]} jump(s) "
        f"of dwells of {an.min_duration:g}/D_r, {an.min_jumps} needed"
    )


def _note(fig, sweep: Sweep | None, points: pd.DataFrame | None = None) -> None:
    notes = [n for n in (threshold_note(sweep), None if points is None else undecided_note(points)) if n]
    if notes:
        fig.text(0.5, -0.01, "\n".join(notes), ha="center", va="top", fontsize=7, color="#CC79A7")


#: how the method-A thresholds are drawn on the standard-error panel (white with a black outline
#: reads on every colour of the map; dashed black for D̄_eff)
THRESHOLD_STYLE = {
    "psi6_sem_threshold": dict(colors="white", linestyles="solid", text=r"s.e."),
    "d_eff_threshold": dict(colors="black", linestyles="dashed", text="D̄_eff"),
}
#: the standard-error panel's point markers say on which side of the D̄_eff threshold each point lies, so
#: that threshold is drawn even where no contour crosses the grid
D_EFF_SIDE = {True: dict(color="white", label="above"), False: dict(color="black", label="below")}


def _side(z: np.ma.MaskedArray, level: float) -> str:
    """Where the finite values ``z`` lie against ``level``: 'crossed', 'no point above', 'every point above' or
    'no value'."""
    if not z.count():
        return "no value"
    if z.min() < level < z.max():
        return "crossed"
    return "no point above" if level >= z.max() else "every point above"


def _threshold_lines(ax, pts: pd.DataFrame, th: dict[str, float]) -> list[str]:
    """The method-A thresholds on a (d, Pe) panel, with a legend entry for each; returns the entries' texts.

    SL (method A) is the region above both, so both are always drawn and named: the SE(|Ψ6|) threshold
    as a contour where it crosses the grid and always as the colour bar's white line (:func:`_sem_norm`
    keeps it inside the bar); D̄_eff's as a dashed contour where it crosses the grid and always by the
    points' markers (white above it, black below, :data:`D_EFF_SIDE`).  A contour needs a 2 × 2 grid.
    """
    from matplotlib import patheffects
    from matplotlib.lines import Line2D

    ds, pes, sem = _grid(pts, "psi6_sem")
    de = _grid(pts, "D_eff")[2] if "D_eff" in pts else np.full_like(sem, np.nan)
    outline = [patheffects.withStroke(linewidth=2.6, foreground="black")]
    drawn, handles = [], []
    for key, z in (("psi6_sem_threshold", sem), ("d_eff_threshold", de)):
        st, level = THRESHOLD_STYLE[key], th[key]
        z = np.ma.masked_invalid(z)
        side = _side(z, level)
        effects = outline if st["colors"] == "white" else []
        contour = side == "crossed" and len(ds) >= 2 and len(pes) >= 2
        if contour:
            cs = ax.contour(
                ds, pes, z, levels=[level], colors=st["colors"], linestyles=st["linestyles"], linewidths=1.4
            )
            cs.set(path_effects=effects)
        where = ["contour"] if contour else [] if side == "crossed" else [side]
        where.append("colour bar" if key == "psi6_sem_threshold" else "dots: white above")
        text = f"{st['text']} = {level:g}"
        drawn.append(f"{text}: {', '.join(where)}")
        handles.append(
            Line2D([], [], color=st["colors"], ls=st["linestyles"], lw=1.4, path_effects=effects, label=drawn[-1])
        )
    ax.legend(
        handles=handles,
        title="SL (method A): above both",
        title_fontsize=8,
        fontsize=8,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        ncol=1,
        frameon=False,
    )
    return drawn


def _sem_norm(sem: np.ndarray, level: float) -> LogNorm | None:
    """The colour scale of SE(|Ψ6|): log (it spans decades between solid and SL points), over the values and
    the threshold with a fifth of the log range (at least a factor 1.5) to spare on each side, so the
    threshold's line never sits on the bar's edge."""
    pos = sem[np.isfinite(sem) & (sem > 0)]
    if not len(pos):
        return None
    lo, hi = min(pos.min(), level), max(pos.max(), level)
    pad = max((hi / lo) ** 0.2, 1.5)
    return LogNorm(lo / pad, hi * pad)


def draw_phase_diagram(
    points: pd.DataFrame, figdir: str | Path, label_col: str = "label_A", sweep: Sweep | None = None
) -> list[Path]:
    """Phase diagram panels, one column per N (labels over ⟨|Ψ6|⟩; |Ψ6| standard error below).

    The standard-error panel carries the method-A thresholds (those of ``sweep``, by
    default the sweep of the RESULTS_DIR above ``figdir``) on its colour bar and as contours.
    Pe = 0 points carry their structural label, with a black edge and their own legend
    entry; the labels drawn are written to ``phase_diagram_labels.csv`` beside the figure.
    """
    figdir = Path(figdir)
    sweep = ResultsDir(figdir.parent).sweep() if sweep is None else sweep
    th = label_thresholds(sweep)
    Ns = sorted(points["N"].unique())
    shown = display_labels(points, label_col, sweep)
    fig, axes = plt.subplots(2, len(Ns), figsize=(4.6 * len(Ns), 9.0), squeeze=False, constrained_layout=True)
    for k, N in enumerate(Ns):
        pts = points[points["N"] == N]
        ax = axes[0, k]
        m = _heat(ax, pts, "psi6_mean", PSI_CMAP, 0.0, 1.0)
        fig.colorbar(m, ax=ax, label=r"$\langle|\Psi_6|\rangle$").ax.tick_params(labelsize=TICK_SIZE)
        _label_markers(ax, shown[shown["N"] == N])
        ax.set_title(f"N = {N}: phases ({label_col.replace('label_', 'method ')})")
        ax.set_xlabel("deformability d = ε/α")
        ax.set_ylabel(r"Péclet number Pe = $v_0/(D_r R)$")
        ax2 = axes[1, k]
        level = th["psi6_sem_threshold"]
        norm = _sem_norm(pts["psi6_sem"].to_numpy(float), level)
        m2 = _heat(ax2, pts, "psi6_sem", SEM_CMAP, norm=norm)
        cb = fig.colorbar(m2, ax=ax2, label=r"standard error of $|\Psi_6|$")
        if norm is not None:  # enough labels to read the scale, the threshold among them
            near = [t for t in log_ticks(norm.vmin, norm.vmax) if abs(np.log(t / level)) > np.log(1.5)]
            cb.set_ticks(sorted({*near, level}))  # no tick label crowding the threshold's
            cb.set_ticklabels([f"{t:g}" + (" threshold" if t == level else "") for t in cb.get_ticks()])
            cb.ax.minorticks_off()
        cb.ax.tick_params(labelsize=TICK_SIZE)
        cb.ax.axhline(level, color="black", lw=3.2)
        cb.ax.axhline(level, color="white", lw=1.6)
        above = pts["D_eff"].to_numpy(float) > th["d_eff_threshold"] if "D_eff" in pts else np.zeros(len(pts), bool)
        for side, st in D_EFF_SIDE.items():
            sel = above == side
            ax2.scatter(
                pts["d"][sel], pts["Pe"][sel], s=14, color=st["color"], edgecolor="#777777", linewidth=0.6, zorder=3
            )
        ax2.set_xlabel("deformability d = ε/α")
        _threshold_lines(ax2, pts, th)
        ax2.set_ylabel("Pe")
        ax2.set_title(f"N = {N}: fluctuations of " + r"$|\Psi_6|$", fontsize=10)
    _note(fig, sweep, points)
    figdir.mkdir(parents=True, exist_ok=True)
    shown.to_csv(figdir / "phase_diagram_labels.csv", index=False)
    return save_figure(fig, figdir, "phase_diagram")


def draw_sl_methods(points: pd.DataFrame, figdir: str | Path, sweep: Sweep | None = None) -> list[Path]:
    """The SL region by method A (standard error of |Ψ6|) and by method B (defect jumps), SM Fig. S8.

    One column per N, method A above method B, the labels over the ⟨|Ψ6|⟩ heat map; Pe = 0
    points by structure as in :func:`draw_phase_diagram`.  Points without a ``label_B``
    column are not drawn by method B (the figure says so).
    """
    figdir = Path(figdir)
    sweep = ResultsDir(figdir.parent).sweep() if sweep is None else sweep
    Ns = sorted(points["N"].unique())
    methods = [c for c in ("label_A", "label_B") if c in points]
    fig, axes = plt.subplots(
        len(methods), len(Ns), figsize=(4.6 * len(Ns), 4.6 * len(methods)), squeeze=False, constrained_layout=True
    )
    what = {"label_A": "method A: s.e. of |Ψ6| and D̄_eff", "label_B": "method B: jumps of ⟨|ΔN_nn|⟩ and D̄_eff"}
    cannot = method_b_note(sweep)
    if cannot:
        what["label_B"] += f"\n{cannot}"
    for r, col in enumerate(methods):
        shown = display_labels(points, col, sweep)
        for k, N in enumerate(Ns):
            ax = axes[r, k]
            m = _heat(ax, points[points["N"] == N], "psi6_mean", PSI_CMAP, 0.0, 1.0)
            _label_markers(ax, shown[shown["N"] == N])
            ax.set_title(f"N = {N}, {what[col]}", fontsize=9)
            ax.set_xlabel("deformability d")
            ax.set_ylabel("Pe")
        fig.colorbar(m, ax=axes[r, -1], label=r"$\langle|\Psi_6|\rangle$").ax.tick_params(labelsize=TICK_SIZE)
    _note(fig, sweep, points)
    return save_figure(fig, figdir, "phase_diagram_sl")
