"""The curves of a sweep (PNG and vector PDF, into RESULTS_DIR/figures), read from its tables and the
observables of its trajectories (MSD curves included), so a RESULTS_DIR kept with
``run.keep = "series"`` (no positions, no fields) draws them all:

* ``psi6_series``: |Ψ6|(t) and its PDF for chosen points (main text Fig. 3);
* ``msd``: replica-averaged MSD curves (SM Fig. S1);
* ``fss_collapse``: the finite-size-scaling collapse when several N share a d (SM Fig. S12),
  with the bootstrap over replicas (from replicas.csv) as its error and the SM's 1 %-rise errors
  beside it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.fss import fit_fss, fit_fss_replicas
from ..analysis.phases import pdf
from ..config import TIME_AXIS, motile_drt
from ..results import ResultsDir, Trajectory, healthy
from .axes import TICK_SIZE
from .figures import plt, save_figure


def _load_batches(results: Path):
    """Per batch: (parameters, time, |Ψ6|(t), ⟨|ΔN_nn|⟩(t), config, MSD curves or None).

    Only the observables (the MSD curves among them, ``observables/msd``) and parameters of the
    trajectory are read: present whatever run.keep.
    """
    out = []
    for f in ResultsDir(results).trajectory_files():
        o = Trajectory(f).observables()
        out.append((o["parameters"], o["time"], o["psi6"], o["defects"], o["config"], o["msd"]))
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
            ok = healthy(par["status"])
            hit = np.flatnonzero(np.isclose(par["d"], d) & np.isclose(par["Pe"], pe) & ok)
            if hit.size:
                b = hit[0]
                # the one time axis (config.TIME_AXIS): D_r t since motility on, as the movie's frames count it
                x = motile_drt(np.rint(np.asarray(t) / cfg["numerics"]["dt"]), cfg)
                (l1,) = ax.plot(x, psi6[:, b], lw=0.8, color="#0072B2", label=r"$|\Psi_6|$ (left)")
                # the defect fraction is 0 … ~0.5: on its own axis it is not flattened against |Ψ6|'s 0 … 1
                axd = ax.twinx()
                (l2,) = axd.plot(
                    x, defects[:, b], lw=0.8, color="#D55E00", label=r"$\langle|\Delta N_{nn}|\rangle$ (right)"
                )
                axd.set_ylim(0, max(0.1, 1.1 * float(np.nanmax(defects[:, b]))))
                axd.set_ylabel(r"$\langle|\Delta N_{nn}|\rangle$", color="#D55E00", fontsize=8)
                axd.tick_params(axis="y", colors="#D55E00", labelsize=TICK_SIZE)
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
    axes[-1, 0].set_xlabel(TIME_AXIS.replace("D_r t", "$D_r t$"))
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
            if healthy(par["status"])[b]:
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
