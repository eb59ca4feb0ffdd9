"""The paper side by side with our runs: ``python -m analysis.reproduction [--data DIR] [--out FILE]``.

Reads the finished pieces of the reproduction committed under ``docs/data`` — the shards of the
N = 36 diagram (``repro_n36/shard_*``), the N = 100 named points (``repro_n100_points/``) and the
CPU short-run table (``cpu_short_n36/shard_*``), each a RESULTS_DIR kept as series — merges what
is there (``warp_pf.merge --partial``), and writes a Markdown report: for every quantitative
statement of the paper these runs address, the paper's value, ours with its error bar and the
replicas/samples behind it, and whether they agree.  Rerun it whenever a piece lands; it says
how many shards of how many are done and what is still missing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from warp_pf.analysis.phase_diagram import draw_phase_diagram
from warp_pf.analysis.phases import bimodality_coefficient
from warp_pf.config import reload
from warp_pf.merge import merge
from warp_pf.params import ConfigError
from warp_pf.plan import stored_plan
from warp_pf.tables import short_run

N36_SHARDS = 6  # the N = 36 diagram runs as 6 shards of ≤ 6 GPU-minutes each at the H100's measured rates

# The paper's named points (main text, Figs. 2-3, Movies 3-4): (d, Pe) → the phase it reports.
NAMED = [
    (0.1, 1.6, "solid", "Fig. 3a, solid"),
    (0.1, 2.4, "SL", "Fig. 3a,d: intermittent, bimodal \\|Ψ6\\| PDF"),
    (0.1, 3.0, "liquid", "Fig. 3a, liquid"),
    (2.0, 0.6, "solid", "Fig. 1, Movie 3: solid"),
    (2.0, 2.0, "liquid", "Fig. 1, Movie 4: liquid"),
]
# The SM's KS table (its Table S2; Table S1 is the parameter list): KS distance D between the χ
# distributions (p < 1e-4 everywhere), two runs per point
KS_TABLE = {
    (0.1, 2.4): {"all_vs_pos": 0.31, "all_vs_neg": 0.48, "pos_vs_neg": 0.71},
    (0.1, 3.0): {"all_vs_pos": 0.27, "all_vs_neg": 0.39, "pos_vs_neg": 0.63},
    (0.3, 1.8): {"all_vs_pos": 0.034, "all_vs_neg": 0.20, "pos_vs_neg": 0.21},
    (0.3, 2.6): {"all_vs_pos": 0.089, "all_vs_neg": 0.11, "pos_vs_neg": 0.19},
}


@dataclass
class Piece:
    """One part of the reproduction: its merged tables and where they came from."""

    name: str
    points: pd.DataFrame
    replicas: pd.DataFrame
    cfg: dict
    merge: dict
    dirs: list[Path]

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_expected(self) -> int:
        return len(self.points) + len(self.merge.get("missing_points", []))


def load_piece(name: str, dirs: list[Path]) -> Piece | None:
    """Merge the finished shard directories ``dirs`` (partial); None when there are none."""

    dirs = [d for d in dirs if (d / "config.json").exists()]
    if not dirs:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "merged"
        try:
            merge(dirs, out, [("analysis.figure", False)], partial=True, log=lambda m: None)
        except ConfigError as e:
            if "no finished shard" in str(e):
                return None
            raise
        pts = pd.read_csv(out / "points.csv")
        reps = pd.read_csv(out / "replicas.csv")
        cfg = json.loads((out / "config.json").read_text())
        doc = json.loads((out / "merge.json").read_text())
    return Piece(name, pts, reps, cfg, doc, dirs)


def provenance_lines(piece: Piece) -> list[str]:
    out = []
    for s in piece.merge["sources"]:
        v = s.get("versions", {})
        lock = Path(s["path"]) / ".lock"
        try:
            command = json.loads(lock.read_text())["command"]
        except (OSError, ValueError, KeyError):
            command = "?"
        out.append(
            f"- `{Path(s['path']).name}` (shard {s['shard'] or 'whole'}, {s['points']} points): "
            f"{v.get('device_name') or v.get('device', '?')}, Warp {v.get('warp', '?')}, warp_pf "
            f"{v.get('warp_pf', '?')} at commit `{(v.get('git') or '?')[:10]}`; `{command}`"
        )
    return out


def _v(x: float) -> str:
    """A grid value as the paper writes it: 2.0, 0.25, 3.0."""
    return f"{x:.1f}" if float(x).is_integer() else f"{x:g}"


def _point(pts: pd.DataFrame, d: float, pe: float) -> pd.Series | None:
    m = pts[np.isclose(pts["d"], d) & np.isclose(pts["Pe"], pe)]
    return None if m.empty else m.iloc[0]


def _bimodality(piece: Piece, d: float, pe: float) -> float:
    """Sarle's bimodality coefficient of the pooled |Ψ6| series of a point (> 5/9 suggests two modes)."""

    series = _psi6_series(piece, d, pe)
    return bimodality_coefficient(np.concatenate(series)) if series else np.nan


def _psi6_series(piece: Piece, d: float, pe: float) -> list[np.ndarray]:
    return _series(piece, d, pe, "psi6")


def _series(piece: Piece, d: float, pe: float, name: str) -> list[np.ndarray]:
    """The healthy replicas' ``observables/<name>`` series of a point, in replica order of the files."""
    import h5py

    out = []
    for root in piece.dirs:
        for f in sorted((root / "trajectories").glob("batch_*.h5")):
            with h5py.File(f) as h:
                dd, pp, st = h["parameters/d"][()], h["parameters/Pe"][()], h["parameters/status"][()]
                for b in np.flatnonzero(np.isclose(dd, d) & np.isclose(pp, pe)):
                    if st[b] in (b"ok", "ok"):
                        out.append(h[f"observables/{name}/value"][:, b])
    return out


def replica_lines(piece: Piece, d: float, pe: float) -> list[str]:
    """Per replica of a point: D_eff, |Ψ6| over the run and its lowest 1/D_r-window mean, and the longest
    liquid excursion of the binarised defect signal (before method B's cleaning) against the cleaning's
    minimum — what a label at a transition hides."""
    cfg = piece.cfg
    an, every = cfg["analysis"], cfg["protocol"]["sample_every"]
    per_unit = 1.0 / (cfg["model"]["Dr"] * cfg["numerics"]["dt"] * every)  # samples per 1/D_r
    reps = piece.replicas[np.isclose(piece.replicas["d"], d) & np.isclose(piece.replicas["Pe"], pe)]
    reps = reps[reps["status"] == "ok"].sort_values("replica")
    rows = [
        "| replica | D_eff | ⟨\\|Ψ6\\|⟩ | lowest 1/D_r mean of \\|Ψ6\\| | longest liquid excursion | jumps kept "
        "| labels |",
        "|---|---|---|---|---|---|---|",
    ]
    w = max(int(round(per_unit)), 1)
    for (_, r), psi6, defects in zip(
        reps.iterrows(), _series(piece, d, pe, "psi6"), _series(piece, d, pe, "defects"), strict=True
    ):
        low = np.convolve(psi6, np.ones(w) / w, mode="valid").min() if psi6.size >= w else np.nan
        liquid = np.concatenate([[0], (defects > an["defect_threshold"]).astype(int), [0]])
        edges = np.flatnonzero(np.diff(liquid))
        longest = int((edges[1::2] - edges[::2]).max()) if edges.size else 0
        rows.append(
            f"| {int(r['replica'])} | {r['D_eff']:.1e} | {r['psi6_mean']:.3f} | {low:.3f} | "
            f"{longest / per_unit:.1f}/D_r (kept from {an['min_duration']:g}/D_r) | {int(r['n_jumps'])} | "
            f"{r['label_dynamical']} / {r['label_A']} / {r['label_B']} |"
        )
    return rows


def named_table(piece: Piece, sample_dt: float, only_run: bool = False) -> list[str]:
    """The paper's named points beside ours; ``only_run``: leave out those the piece does not run (a run of
    chosen points, not of the paper's list)."""
    rows = [
        "| (d, Pe) | paper | ours: dynamical / A / B | D̄_eff (± spread) | ⟨\\|Ψ6\\|⟩ | SE(\\|Ψ6\\|) | intermittent "
        "replicas | replicas × samples | agree |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    reps = piece.replicas
    for d, pe, want, where in NAMED:
        p = _point(piece.points, d, pe)
        if p is None:
            if not only_run:
                rows.append(f"| ({_v(d)}, {_v(pe)}) | {want} ({where}) | not run yet | | | | | | — |")
            continue
        r = reps[np.isclose(reps["d"], d) & np.isclose(reps["Pe"], pe) & (reps["status"] == "ok")]
        spread = float(r["D_eff"].std(ddof=1) / np.sqrt(len(r))) if len(r) > 1 else np.nan
        extra = ""
        if want == "SL":  # the dynamical label cannot say SL: A and B decide
            ok = ", ".join(f"{m} {'yes' if p[c] == 'SL' else 'no'}" for m, c in (("A", "label_A"), ("B", "label_B")))
            bc = _bimodality(piece, d, pe)
            extra = f"; bimodality coeff. {bc:.2f} ({'>' if bc > 5 / 9 else '≤'} 5/9)"
        else:
            ok = ", ".join(
                f"{m} {'yes' if p[c] == want else 'no'}"
                for m, c in (("dyn.", "label_dynamical"), ("A", "label_A"), ("B", "label_B"))
            )
        rows.append(
            f"| ({_v(d)}, {_v(pe)}) | {want} ({where}) | {p['label_dynamical']} / {p['label_A']} / {p['label_B']}"
            f"{extra} | {p['D_eff']:.2e} (± {spread:.1e}) | {p['psi6_mean']:.3f} | {p['psi6_sem']:.1e} | "
            f"{int(p['n_intermittent'])}/{int(p['n_ok'])} | {int(p['n_ok'])} × "
            f"{int(r['psi6_n'].iloc[0]) if len(r) else 0} | {ok} |"
        )
    return rows


def short_run_lines(piece: Piece) -> tuple[list[str], bool]:
    """The short-run check: the full-length N = 100 runs read as if they had stopped at
    ``protocol.msd_prefix`` (:func:`warp_pf.tables.short_run`), labels side by side; and whether it ran."""
    lines = []
    for d in piece.dirs:
        sw = reload(json.loads((d / "config.json").read_text()))
        if not sw.protocol.msd_prefix:
            return ["This run kept no production prefix (protocol.msd_prefix = 0): it cannot be read short."], False
        batches = stored_plan(d / "plan.json", sw) or []
        _, short_pts, short = short_run(sw, d, batches)
        T = short.protocol.production_steps * sw.numerics.dt * sw.model.Dr
        lines += [
            f"The N = 100 runs cut at D_r t = {T:g} ({short.protocol.production_steps} production steps), "
            f"relabelled with SE(|Ψ6|) > {short.analysis.psi6_sem_threshold:.2g} (the full run's threshold "
            "× √(full/short samples)); the same replicas, the same seeds.",
            "",
            "| (d, Pe) | full length: dynamical / A / B | short: dynamical / A / B | D̄_eff full → short | agree |",
            "|---|---|---|---|---|",
        ]
        for _, r in short_pts.iterrows():
            full = _point(piece.points, r["d"], r["Pe"])
            if full is None:
                continue
            cols = ("label_dynamical", "label_A", "label_B")
            same = all(full[c] == r[c] for c in cols)
            lines.append(
                f"| ({_v(r['d'])}, {_v(r['Pe'])}) | {' / '.join(str(full[c]) for c in cols)} | "
                f"{' / '.join(str(r[c]) for c in cols)} | {full['D_eff']:.2e} → {r['D_eff']:.2e} | "
                f"{'yes' if same else 'no'} |"
            )
    return lines, True


def boundary_lines(piece: Piece) -> list[str]:
    """The melting Pe per d (first liquid-or-SL Pe by method A) and where SL appears."""
    pts = piece.points
    out = [
        "| d | Pe sampled | first Pe not solid (method A) | SL points (A) | SL points (B) |",
        "|---|---|---|---|---|",
    ]
    melt = {}
    for d, g in pts.groupby("d"):
        g = g.sort_values("Pe")
        moving = g[g["Pe"] > 0]
        notsolid = moving[moving["label_A"].isin(["liquid", "SL"])]
        melt[d] = float(notsolid["Pe"].min()) if len(notsolid) else np.inf
        sla = ", ".join(f"{x:g}" for x in g.loc[g["label_A"] == "SL", "Pe"])
        slb = ", ".join(f"{x:g}" for x in g.loc[g["label_B"] == "SL", "Pe"])
        out.append(
            f"| {d:g} | {len(g)} ({g['Pe'].min():g}–{g['Pe'].max():g}) | "
            f"{'none ≤ ' + format(g['Pe'].max(), 'g') if not np.isfinite(melt[d]) else format(melt[d], 'g')} | "
            f"{sla or '—'} | {slb or '—'} |"
        )
    ds = sorted(melt)
    verdicts = []
    if len(ds) >= 2:
        finite = [(d, melt[d]) for d in ds if np.isfinite(melt[d])]
        mono = all(b[1] <= a[1] for a, b in zip(finite, finite[1:], strict=False))
        verdicts.append(
            f"- **Melting at lower Pe for larger d** (Fig. 2, Fig. S7a): the first non-solid Pe "
            f"{'does not increase' if mono else 'is not monotonic'} with d over the d sampled "
            f"({', '.join(f'{d:g}: {m:g}' for d, m in finite)}) → **{'agrees' if mono else 'differs'}**."
        )
    sl = pts[pts["label_A"] == "SL"]
    if len(pts):
        big = sl[sl["d"] >= 1.0]
        verdicts.append(
            f"- **SL only for d < 1** (Fig. 2, Figs. S8a,c): method A labels {len(sl)} point(s) SL, "
            f"{len(big)} of them at d ≥ 1 → **{'agrees' if len(big) == 0 else 'differs'}** "
            "(over the d sampled so far)."
        )
    return out + [""] + verdicts


def structure_lines(piece: Piece) -> list[str]:
    """Shape index and eccentricity per point from the kept structure rows (Figs. S5/S6)."""
    import h5py

    acc: dict[tuple[float, float], list] = {}
    for root in piece.dirs:
        for f in sorted((root / "trajectories").glob("batch_*.h5")):
            with h5py.File(f) as h:
                if "structure" not in h:
                    continue
                q, e = h["structure/q"][()], h["structure/ecc"][()]
                for b, (d, pe) in enumerate(zip(h["parameters/d"][()], h["parameters/Pe"][()], strict=True)):
                    acc.setdefault((float(d), float(pe)), []).append((q[:, b].ravel(), e[:, b].ravel()))
    if not acc:
        return ["No structure rows yet (they come with the N = 36 shards: 4 snapshots a replica)."]
    rows = []
    for (d, pe), v in sorted(acc.items()):
        q = np.concatenate([x[0] for x in v])
        e = np.concatenate([x[1] for x in v])
        rows.append((d, pe, np.nanmean(q), np.mean(np.isfinite(q)), np.nanmean(e), q.size))
    df = pd.DataFrame(rows, columns=["d", "Pe", "q", "closed", "ecc", "cells"])
    ok = df[np.isfinite(df["q"]) & np.isfinite(df["ecc"])]
    r = float(np.corrcoef(ok["q"], ok["ecc"])[0, 1]) if len(ok) > 2 else np.nan
    lines = [
        f"Mean shape index q of the φ = 1 contour and eccentricity E over {int(df['cells'].sum())} cell snapshots "
        f"at {len(df)} points: q from {ok['q'].min():.3f} to {ok['q'].max():.3f} (circle 3.545, hexagon 3.722), "
        f"E from {ok['ecc'].min():.3f} to {ok['ecc'].max():.3f}; their correlation over the points is "
        f"r = {r:.2f}. The paper (Figs. S5, S6): the two maps are correlated, and contours are not closed at "
        f"high d and Pe. Ours: **{'correlated (agrees)' if r > 0.5 else 'not clearly correlated'}**; the "
        f"fraction of closed contours falls to {df['closed'].min():.2f} at the softest, fastest point sampled.",
        "",
        "| d | Pe | q | closed contours | E |",
        "|---|---|---|---|---|",
    ]
    for _, x in df.iterrows():
        lines.append(f"| {x['d']:g} | {x['Pe']:g} | {x['q']:.3f} | {x['closed']:.2f} | {x['ecc']:.3f} |")
    return lines


def psi6_pdf_figure(piece: Piece, d: float, figdir: Path) -> Path | None:
    """|Ψ6| PDFs of the points at deformability d (Fig. 3d)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = piece.points[np.isclose(piece.points["d"], d) & (piece.points["Pe"] > 0)].sort_values("Pe")
    if pts.empty:
        return None
    fig, ax = plt.subplots(figsize=(5, 3.5), constrained_layout=True)
    cmap = plt.get_cmap("cividis")
    for k, pe in enumerate(pts["Pe"]):
        s = _psi6_series(piece, d, pe)
        if not s:
            continue
        h, e = np.histogram(np.concatenate(s), bins=40, range=(0, 1), density=True)
        ax.plot(0.5 * (e[1:] + e[:-1]), h, color=cmap(k / max(1, len(pts) - 1)), label=f"Pe = {pe:g}")
    ax.set_xlabel(r"$|\Psi_6|$")
    ax.set_ylabel("PDF")
    ax.set_title(f"N = {int(pts['N'].iloc[0])}, d = {d:g} (paper: Fig. 3d)")
    ax.legend(fontsize=6, ncol=2)
    figdir.mkdir(parents=True, exist_ok=True)
    path = figdir / f"repro_psi6_pdf_{piece.name}_d{d:g}.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def diagram_figure(piece: Piece, figdir: Path) -> list[Path]:
    """Our phase diagram with both SL methods side by side (as Fig. S8)."""

    made = []
    for col in ("label_A", "label_B"):
        with tempfile.TemporaryDirectory() as tmp:
            for p in draw_phase_diagram(piece.points, Path(tmp), label_col=col):
                if p.suffix == ".png":
                    dest = figdir / f"repro_{piece.name}_diagram_{col}.png"
                    figdir.mkdir(parents=True, exist_ok=True)
                    dest.write_bytes(p.read_bytes())
                    made.append(dest)
    return made


def status_line(piece: Piece | None, title: str, k_expected: int | None = None) -> str:
    if piece is None:
        return f"- **{title}**: nothing finished yet."
    shards = sorted(s["shard"] for s in piece.merge["sources"])
    miss = piece.merge.get("missing_shards") or []
    return (
        f"- **{title}**: {piece.n_points} of {piece.n_expected} points "
        f"({len(piece.replicas)} replicas) from {len(shards)} piece(s) [{', '.join(shards) or 'whole'}]"
        + (f"; missing shards {', '.join(miss)}" if miss else "")
        + "."
    )


def report(data: Path, figdir: Path) -> str:
    n36 = load_piece("n36", sorted((data / "repro_n36").glob("shard_*")))
    n100 = load_piece("n100", [data / "repro_n100_points"])
    cpu = load_piece("cpu_short_n36", sorted((data / "cpu_short_n36").glob("shard_*")))
    cpu_sl = load_piece("cpu_long_n36_sl", [data / "cpu_long_n36_sl"])
    L = [
        "# Reproduction: the paper side by side with our runs",
        "",
        "Generated by `python -m analysis.reproduction` from `docs/data/` (rerun it when a piece lands). "
        "The paper: Loewe, Chiang, Marenduzzo, Marchetti, PRL 125, 038003 (2020) and its SM. "
        "Labels: dynamical (D̄_eff > 5e-4), method A (SL where the |Ψ6| standard error is also above its "
        "threshold), method B (SL where most replicas' defect signals are intermittent); README, Outputs.",
        "",
        "## What is done",
        "",
        status_line(n36, "N = 36 phase diagram (GPU; paper grid, 3 replicas, D_r t = 100)"),
        status_line(n100, "N = 100 named points (GPU; full protocol, D_r t = 1000)"),
        status_line(cpu, "CPU short-run table (N = 36, D_r t = 20; a first look, replaced by the GPU runs)"),
        status_line(cpu_sl, "CPU run of (0.1, 2.4) (N = 36, D_r t = 50; the point the short run could not decide)"),
        "",
    ]
    notes = {
        "cpu_short_n36": "At D_r t = 20 a replica holds at most four dwells of the 5/D_r that method B keeps "
        "(5e4 of its 2e5 production steps), and the paper shows the intermittency of (0.1, 2.4) on a full-"
        "length series (Fig. 3a): a solid label there in so short a run says it cannot see the "
        "switching, not that there is none. The GPU runs "
        "(D_r t = 100 at N = 36, 1000 at N = 100) replace this table.",
        "cpu_long_n36_sl": "A replica that melts and recrystallises within the run shows a liquid excursion of its "
        "defect signal and a dip of |Ψ6|; method B counts it as two jumps only if it lasts at least "
        "min_duration/D_r, and otherwise the pooled D̄_eff decides the label. The paper's SL at this point "
        "rests on such switching in full-length runs (D_r t = 1000, N = 100); three replicas of D_r t = 50 "
        "can show whether it happens, not how often.",
    }
    pieces = (
        (n100, "N = 100"),
        (n36, "N = 36"),
        (cpu, "N = 36, CPU short run (D_r t = 20)"),
        (cpu_sl, "N = 36, CPU run of (0.1, 2.4) (D_r t = 50)"),
    )
    for piece, title in pieces:
        if piece is None:
            continue
        sample_dt = piece.cfg["protocol"]["sample_every"] * piece.cfg["numerics"]["dt"]
        L += [f"## Named points, {title}", ""]
        L += named_table(piece, sample_dt, only_run=piece is cpu_sl)
        th = piece.cfg["analysis"]
        L += [
            "",
            f"Thresholds: D̄_eff > {th['d_eff_threshold']:g}, SE(|Ψ6|) > {th['psi6_sem_threshold']:g}"
            + (" (scaled for the short run: 1/√samples)" if th["psi6_sem_threshold"] != 5e-4 else "")
            + f"; method B: ≥ {th['min_jumps']} jumps, ≥ {th['min_state_fraction']:g} of the time in each state, "
            f"excursions shorter than {th['min_duration']:g}/D_r removed. ± is the standard error of the "
            "replicas' D_eff.",
            "",
        ]
        if piece.name in notes:
            L += [notes[piece.name], ""]
        if piece is cpu_sl:
            L += ["Its replicas one by one:", "", *replica_lines(piece, 0.1, 2.4), ""]
            if cpu is not None:  # the same seeds: the short run is this run's beginning
                a, b = _series(cpu, 0.1, 2.4, "psi6"), _series(piece, 0.1, 2.4, "psi6")
                same = len(a) == len(b) and all(np.array_equal(x, y[: len(x)]) for x, y in zip(a, b, strict=True))
                L += [
                    f"The first {len(a[0]) if a else 0} samples of each replica's |Ψ6|(t) "
                    f"{'equal' if same else 'DIFFER from'} the CPU short run's bit for bit (the same seeds and "
                    "protocol up to there: the short run is this run's beginning).",
                    "",
                ]
        L += ["Sources:", *provenance_lines(piece), ""]
    if n36 is not None:
        L += ["## The N = 36 boundary (Figs. 2, S7a, S8a,c)", ""]
        L += boundary_lines(n36)
        L += [""]
        for p in diagram_figure(n36, figdir):
            L.append(f"![{p.stem}](figures/{p.name})")
        pdf = psi6_pdf_figure(n36, 0.1, figdir)
        if pdf:
            L += ["", f"![|Ψ6| PDFs at d = 0.1](figures/{pdf.name})"]
        L += ["", "## Shape index and eccentricity (Figs. S5, S6)", ""]
        L += structure_lines(n36)
        L += [""]
    L += ["## Overlap and defects (the SM's KS table, Table S2; Figs. S14–S16)", ""]
    if n100 is None:
        L += [
            "Not run yet: the N = 100 named points (field snapshots every 1e5 steps at (0.3, 1.8) and "
            "(0.3, 2.6)) feed `python -m warp_pf.analysis.structure`. The paper's KS distances, for comparison: "
            + "; ".join(
                f"({d:g}, {pe:g}): " + ", ".join(f"{k} {v:g}" for k, v in t.items()) for (d, pe), t in KS_TABLE.items()
            )
            + ".",
        ]
    checked = False
    if n100 is not None:
        L += ["", "## The short-run check (is D_r t = 100 long enough for the N = 36 diagram?)", ""]
        lines, checked = short_run_lines(n100)
        L += lines
    L += ["", "## Still missing", ""]
    missing = []
    if n36 is None or n36.merge.get("missing_points"):
        missing.append(
            "- N = 36 diagram: "
            + (
                f"all {N36_SHARDS} shards (`scripts/gpu_session.sh shard:repro_n36:I/{N36_SHARDS}`)"
                if n36 is None
                else f"shards {', '.join(n36.merge.get('missing_shards') or ['?'])}"
            )
        )
    if n100 is None:
        missing.append("- N = 100 named points: the whole run (ensembles/repro_n100_points.toml, call to call)")
    if not checked:
        missing.append("- The short-run check (N = 100 truncated to D_r t = 100 and relabelled): needs the N = 100 run")
    L += missing
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.reproduction", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="docs/data", help="where the runs' RESULTS_DIRs are committed")
    p.add_argument("--out", default="docs/reproduction.md", help="the report to write")
    a = p.parse_args(argv)
    out = Path(a.out)
    text = report(Path(a.data), out.parent / "figures")
    out.write_text(text)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
