"""The paper side by side with our runs: ``python -m analysis.reproduction [--data DIR] [--out FILE]``.

Reads the finished pieces of the reproduction committed under ``docs/data`` — the shards of the
N = 36 diagram (``repro_n36/shard_*``), the N = 100 named points (``repro_n100_points/``) and the
CPU runs (``cpu_short_n36/shard_*``, ``cpu_long_n36_sl/``), each a RESULTS_DIR kept as series —
merges what is there (``warp_pf.merge --partial``), and writes a Markdown report: for every
quantitative statement of the paper these runs address, the paper's value, ours with its error bar
and the replicas/samples behind it, and whether they agree.  Rerun it whenever a piece lands; it
says how many shards of how many are done and what is still missing.

Counted as the paper counts: every time in units of 1/D_r is computed from the run's config
(steps · Δt · D_r), never typed; a run is compared only with what the paper says at its N (the
paper's named labels are for N = 100); a label whose numbers lie within two standard errors of
their threshold is *undecided* and counts as neither agreement nor disagreement; a run too short
for method B to return SL says so instead of giving a method-B label.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from warp_pf._version import add_version
from warp_pf.analysis.fss import fit_fss, liquid_level, toy_psi6
from warp_pf.analysis.phases import (
    bimodality_coefficient,
    dynamical_label,
    label_method_a,
    label_point_b,
    replica_psi6_threshold,
    undecided,
)
from warp_pf.analysis.rules import RULE_SETS, rule_set_words
from warp_pf.analysis.structure import KS_PAIRS
from warp_pf.config import Sweep, load_toml, reload, resolve
from warp_pf.labels import aggregate
from warp_pf.merge import merge
from warp_pf.params import ConfigError
from warp_pf.plan import stored_plan
from warp_pf.reports.figures import draw_phase_diagram
from warp_pf.reports.structure import structure_table
from warp_pf.results import ResultsDir, Trajectory, healthy
from warp_pf.tables import collect, in_point_context, short_run

ENSEMBLES = Path(__file__).resolve().parents[1] / "ensembles"
N36_SHARDS = 6  # the N = 36 diagram runs as 6 shards of ≤ 6 GPU-minutes each at the H100's measured rates

# The paper's named points (main text, Figs. 1-3, Movies 3-4): (d, Pe) → the phase it reports, at N = 100
# (SM: "Unless otherwise stated, the figures shown in this document are for the system size N = 100").
NAMED = [
    (0.1, 1.6, "solid", "Fig. 3a, solid"),
    (0.1, 2.4, "SL", "Fig. 3a,d: intermittent, bimodal \\|Ψ6\\| PDF"),
    (0.1, 3.0, "liquid", "Fig. 3a, liquid"),
    (2.0, 0.6, "solid", "Fig. 1, Movie 3: solid"),
    (2.0, 2.0, "liquid", "Fig. 1, Movie 4: liquid"),
]
PAPER_N = 100
# The SM's KS table (its Table S2; Table S1 is the parameter list): KS distance D between the χ
# distributions (p < 1e-4 everywhere), two runs per point
KS_TABLE = {
    (0.1, 2.4): {"all_vs_positive": 0.31, "all_vs_negative": 0.48, "positive_vs_negative": 0.71},
    (0.1, 3.0): {"all_vs_positive": 0.27, "all_vs_negative": 0.39, "positive_vs_negative": 0.63},
    (0.3, 1.8): {"all_vs_positive": 0.034, "all_vs_negative": 0.20, "positive_vs_negative": 0.21},
    (0.3, 2.6): {"all_vs_positive": 0.089, "all_vs_negative": 0.11, "positive_vs_negative": 0.19},
}
PAPER_FSS = (1.967, 0.75, -0.044)  # SM at d = 0.1: Pe* = 1.967(7), ν = 0.75(2), ζ = −0.044(3)


@dataclass(frozen=True)
class PieceSpec:
    """Where a piece of the reproduction lands (a glob under the data directory) and the ensemble it runs."""

    name: str
    data: str
    ensemble: str
    title: str


PIECES = {
    s.name: s
    for s in (
        PieceSpec("n36", "repro_n36/shard_*", "repro_n36.toml", "N = 36 phase diagram (GPU; the paper's grid)"),
        PieceSpec("n100", "repro_n100_points", "repro_n100_points.toml", "N = 100 named points (GPU; full protocol)"),
        PieceSpec(
            "cpu_short_n36",
            "cpu_short_n36/shard_*",
            "cpu_short_n36.toml",
            "CPU short run (a first look; GPU runs replace it)",
        ),
        PieceSpec(
            "cpu_long_n36_sl",
            "cpu_long_n36_sl",
            "cpu_long_n36_sl.toml",
            "CPU run of (0.1, 2.4) (the point the short run could not decide)",
        ),
    )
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

    @cached_property
    def sweep(self) -> Sweep:
        """The merged config, typed: every time in 1/D_r comes from it."""
        return reload(self.cfg)


#: the labels of the report: the default rule set, method B's state fraction the rule set's (a config.json from
#: before the rule sets stored the old default 0.1, which was our rule set's)
def rule_overrides(rule_set: str = RULE_SETS[0]) -> list[tuple[str, object]]:
    return [("analysis.rule_set", rule_set), ("analysis.min_state_fraction", None)]


def load_piece(name: str, dirs: list[Path], rule_set: str = RULE_SETS[0]) -> Piece | None:
    """Merge the finished shard directories ``dirs`` (partial) under ``rule_set``; None when there are none."""

    dirs = [d for d in dirs if (d / "config.json").exists()]
    if not dirs:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "merged"
        try:
            merge(dirs, out, [("analysis.figure", False), *rule_overrides(rule_set)], partial=True, log=lambda m: None)
        except ConfigError as e:
            if "no finished shard" in str(e):
                return None
            raise
        pts = pd.read_csv(out / "points.csv")
        reps = pd.read_csv(out / "replicas.csv")
        cfg = json.loads((out / "config.json").read_text())
        doc = json.loads((out / "merge.json").read_text())
    return Piece(name, pts, reps, cfg, doc, dirs)


def planned(spec: PieceSpec, ensembles: Path) -> Sweep | None:
    """The sweep a piece runs, from its ensemble file (None when the file is missing or invalid)."""
    try:
        return resolve(load_toml(ensembles / spec.ensemble))
    except ConfigError:
        return None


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


def _t(x: float) -> str:
    """A time in 1/D_r as the report writes it: 3 significant digits below 100, whole numbers above (10, 2.49,
    750, 1000)."""
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def _steps(n: int) -> str:
    """A step count as the ensembles write it: 2e5, 5e5, 2e7, 2.1e6."""
    return f"{n:.3g}".replace("e+0", "e").replace("e+", "e")


def _point(pts: pd.DataFrame, d: float, pe: float) -> pd.Series | None:
    m = pts[np.isclose(pts["d"], d) & np.isclose(pts["Pe"], pe)]
    return None if m.empty else m.iloc[0]


# ---------------------------------------------------------------------------- time, from the config
def run_summary(sw: Sweep) -> str:
    """N, replicas and the production's length in D_r t, steps and samples, all from the config."""
    pr = sw.protocol
    Ns = ", ".join(str(n * n) for n in sw.sizes)
    return (
        f"N = {Ns}, {sw.grid.replicas} replicas, D_r t = {_t(sw.production_drt)} of production "
        f"({_steps(pr.production_steps)} steps × Δt {sw.numerics.dt:g} × D_r {sw.model.Dr:g}; "
        f"{pr.samples} samples a replica)"
    )


def time_lines(sw: Sweep) -> list[str]:
    """What the run's length allows the labels: the fit window, method B's smoothing and how many dwells fit."""
    an = sw.analysis
    a, b = sw.deff_window_drt
    run = sw.min_duration_samples
    jumps, full = sw.method_b_jumps
    if not sw.method_b_reachable:
        verdict = f"method B **cannot return SL in this run** (it needs {an.min_jumps} jumps)"
    elif full < an.min_jumps:
        verdict = (
            f"method B can return SL only through a short first or last excursion (with every dwell "
            f"{an.min_duration:g}/D_r long: {full} jump{'s' if full != 1 else ''})"
        )
    else:
        verdict = f"enough for method B's {an.min_jumps} jumps"
    smoothing = (
        f"method B (the authors' hold) accepts a change of state once the new state has lasted {an.min_duration:g}/D_r "
        f"≈ {run} samples, the look-ahead cut at the ends"
        if sw.rules.debounce == "hold"
        else f"method B removes excursions shorter than {an.min_duration:g}/D_r = {run} samples"
    )
    return [
        f"Time, from the config (steps · Δt · D_r): production D_r t = {_t(sw.production_drt)}, "
        f"{sw.protocol.samples} samples a replica, {_t(sw.samples_per_drt)} per 1/D_r; the D̄_eff fit "
        f"window is D_r t ∈ [{_t(a)}, {_t(b)}] ({an.deff_window[0]:g} to {an.deff_window[1]:g} of the longest lag); "
        f"{smoothing}, so a replica holds at most {jumps} jump{'s' if jumps != 1 else ''}: {verdict}. "
        f"Labels under {rule_set_words(an.rule_set)} (docs/model.md §5)."
    ]


# ---------------------------------------------------------------------------- like with like
def paper_at(N: int, d: float, want: str) -> tuple[str | None, str]:
    """The paper's label of a named point for a run at N cells, and where it comes from; (None, why) when the
    paper says nothing that can be compared at that N.

    The named labels are for N = 100.  The SM's text on the N = 36 diagram (Fig. S3, with Figs. S5, S8):
    "the transition boundary is similar in both system sizes for d > 1, but it occurs at a slightly
    lower motility value as N increases for d < 1".  So at N = 36 the labels at d > 1 carry over, and for
    d < 1 only a solid does (N = 36 melts at a higher Pe than N = 100); where the SL region and the
    liquid start at N = 36 for d < 1 the text does not say (the figures' markers are not in the LaTeX
    this project has).  Other N: not comparable.
    """
    if N == PAPER_N:
        return want, f"N = {PAPER_N}"
    if N == 36 and d > 1:
        return want, "N = 36: the SM's boundary is 'similar in both system sizes for d > 1'"
    if N == 36 and want == "solid":
        return want, "N = 36: for d < 1 the SM's N = 36 melts at a higher Pe than N = 100"
    return None, f"N = {PAPER_N} label, not comparable at N = {N}"


LABEL_COLS = (("dyn.", "label_dynamical"), ("A", "label_A"), ("B", "label_B"))


def _undecided(p: pd.Series, sw: Sweep):
    return undecided(
        float(p["D_eff"]), float(p["D_eff_se"]), float(p["psi6_sem"]), float(p["psi6_sem_se"]), sw.thresholds
    )


def verdicts(p: pd.Series, sw: Sweep, want: str | None) -> dict[str, str]:
    """Per method ('dyn.', 'A', 'B'): 'yes', 'no', 'undecided', 'cannot reach SL' or 'not comparable'.

    An SL the dynamical label cannot give is decided by A and B alone; method B in a run too short for
    it to return SL (:attr:`Sweep.method_b_reachable`) compares nothing.
    """
    u = _undecided(p, sw)
    out = {}
    for m, col in LABEL_COLS:
        if want == "SL" and m == "dyn.":
            continue
        if want is None:
            out[m] = "not comparable"
        elif m == "B" and not sw.method_b_reachable:
            out[m] = "cannot reach SL"
        elif u.method(col) or p[col] == "undecided":
            out[m] = "undecided"
        else:
            out[m] = "yes" if p[col] == want else "no"
    return out


def named_table(piece: Piece, only_run: bool = False) -> tuple[list[str], dict[str, int]]:
    """The paper's named points beside ours, and the tally of the comparisons; ``only_run``: leave out those
    the piece does not run (a run of chosen points, not of the paper's list)."""
    sw = piece.sweep
    rows = [
        f"| (d, Pe) | paper (N = {PAPER_N}) | paper at this N | ours: dynamical / A / B | D̄_eff ± s.e. "
        "| ⟨\\|Ψ6\\|⟩ | SE(\\|Ψ6\\|) ± s.e. | intermittent / non-stationary replicas | replicas × samples | agree |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    tally: dict[str, int] = {}
    reps = piece.replicas
    for d, pe, want, where in NAMED:
        p = _point(piece.points, d, pe)
        if p is None:
            if not only_run:
                rows.append(f"| ({_v(d)}, {_v(pe)}) | {want} ({where}) | | not run yet | | | | | | — |")
            continue
        N = int(p["N"])
        here, why = paper_at(N, d, want)
        r = reps[np.isclose(reps["d"], d) & np.isclose(reps["Pe"], pe) & (reps["status"] == "ok")]
        labels = [str(p[c]) for _, c in LABEL_COLS]
        if not sw.method_b_reachable:
            labels[2] = "(cannot reach SL)"
        ours = " / ".join(labels)
        reasons = reason_heads(p.get("why_undecided"))
        if reasons:
            ours += f" — **undecided**: {reasons}"
        if want == "SL":
            bc = _bimodality(piece, d, pe)
            ours += f"; bimodality coeff. {bc:.2f} ({'>' if bc > 5 / 9 else '≤'} 5/9)"
        v = verdicts(p, sw, here)
        for x in v.values():
            tally[x] = tally.get(x, 0) + 1
        agree = ", ".join(f"{m} {x}" for m, x in v.items())
        rows.append(
            f"| ({_v(d)}, {_v(pe)}) | {want} ({where}) | {here or '—'} ({why}) | {ours} | "
            f"{p['D_eff']:.2e} ± {p['D_eff_se']:.1e} | {p['psi6_mean']:.3f} | {p['psi6_sem']:.1e} ± "
            f"{p['psi6_sem_se']:.1e} | {int(p['n_intermittent'])} / {int(p['n_nonstationary'])} of {int(p['n_ok'])} | "
            f"{int(p['n_ok'])} × {int(r['psi6_n'].iloc[0]) if len(r) else 0} | {agree} |"
        )
    return rows, tally


def tally_line(tally: dict[str, int]) -> str:
    order = ("yes", "no", "undecided", "cannot reach SL", "not comparable")
    parts = [f"{tally.get(k, 0)} {'agree' if k == 'yes' else 'disagree' if k == 'no' else k}" for k in order]
    return (
        f"Comparisons (point × method): {', '.join(parts)}. Only 'agree' and 'disagree' are verdicts; an "
        "undecided label, a method that cannot reach SL in this run, and a label the paper gives at another N "
        "count as neither."
    )


def thresholds_line(sw: Sweep) -> str:
    an, th = sw.analysis, sw.thresholds
    R = sw.grid.replicas
    fraction = (
        f"≥ {th.min_state_fraction:g} of the time in each state"
        if th.min_state_fraction
        else "no rule on the time in each state"
    )
    return (
        f"Thresholds ({rule_set_words(an.rule_set)}): D̄_eff > {an.d_eff_threshold:g}, SE(\\|Ψ6\\|) > "
        f"{an.psi6_sem_threshold:.2g}"
        + (" (scaled for the run's samples: 1/√samples)" if an.psi6_sem_threshold != 5e-4 else "")
        + f", a replica's own × √n_ok = √{R}: {replica_psi6_threshold(th, R):.2g}; method B: ≥ {an.min_jumps} jumps, "
        f"{fraction}, excursions shorter than {an.min_duration:g}/D_r smoothed away. ± are standard errors over the "
        "replicas (SE(\\|Ψ6\\|): their jackknife). **undecided** with the heads of its reasons: the run cannot "
        "decide the label (it reads 'undecided'), or its numbers lie within two of those errors of a threshold "
        "(the label is kept); why_undecided in points.csv has them in full (docs/model.md §5)."
    )


def reason_heads(why) -> str:
    """The heads of the reasons of a ``why_undecided`` cell (each up to its explanation), '' for none."""
    if not isinstance(why, str) or not why:
        return ""
    return "; ".join(": ".join(w.split(": ")[:2]) for w in why.split("; "))


def _bimodality(piece: Piece, d: float, pe: float) -> float:
    """Sarle's bimodality coefficient of the pooled |Ψ6| series of a point (> 5/9 suggests two modes)."""

    series = _psi6_series(piece, d, pe)
    return bimodality_coefficient(np.concatenate(series)) if series else np.nan


def pe_grid(sw: Sweep) -> dict[int, np.ndarray]:
    """``{n: Pe values}`` of an ensemble's grid axes (N = n²)."""
    return {n: np.asarray(sw.pe_axis(n)) for n in sw.sizes}


def _psi6_series(piece: Piece, d: float, pe: float) -> list[np.ndarray]:
    return _series(piece, d, pe, "psi6")


def _series(piece: Piece, d: float, pe: float, name: str) -> list[np.ndarray]:
    """The healthy replicas' ``observables/<name>`` series of a point, in replica order of the files."""
    out = []
    for root in piece.dirs:
        for f in ResultsDir(root).trajectory_files():
            t = Trajectory(f)
            par = t.parameters(("d", "Pe", "status"))
            ok = healthy(par["status"])
            hits = [b for b in np.flatnonzero(np.isclose(par["d"], d) & np.isclose(par["Pe"], pe)) if ok[b]]
            if hits:
                (value,) = t.datasets([f"observables/{name}/value"])
                out += [value[:, b] for b in hits]
    return out


def replica_lines(piece: Piece, points: list[tuple[float, float]]) -> list[str]:
    """Per replica of the given points: D_eff, |Ψ6| and the defect fraction in the first → second half of
    production (and whether that is a change of phase: not stationary), the lowest 1/D_r-window mean of
    |Ψ6|, the longest liquid excursion of the binarised defect signal (before method B's cleaning)
    against the cleaning's minimum, and the labels — what a point's label hides."""
    sw = piece.sweep
    an = sw.analysis
    per_unit = sw.samples_per_drt  # samples per 1/D_r
    rows = [
        "| (d, Pe) | replica | D_eff | \\|Ψ6\\| first → second half | ⟨\\|ΔN_nn\\|⟩ first → second half "
        "| stationary | lowest 1/D_r mean of \\|Ψ6\\| | longest liquid excursion | jumps kept | labels |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    w = max(int(round(per_unit)), 1)
    for d, pe in points:
        reps = piece.replicas[np.isclose(piece.replicas["d"], d) & np.isclose(piece.replicas["Pe"], pe)]
        reps = reps[reps["status"] == "ok"].sort_values("replica")
        for (_, r), psi6, defects in zip(
            reps.iterrows(), _series(piece, d, pe, "psi6"), _series(piece, d, pe, "defects"), strict=True
        ):
            low = np.convolve(psi6, np.ones(w) / w, mode="valid").min() if psi6.size >= w else np.nan
            liquid = np.concatenate([[0], (defects > an.defect_threshold).astype(int), [0]])
            edges = np.flatnonzero(np.diff(liquid))
            longest = int((edges[1::2] - edges[::2]).max()) if edges.size else 0
            b = str(r["label_B"]) if sw.method_b_reachable else "(cannot reach SL)"
            heads = reason_heads(r.get("why_undecided"))
            rows.append(
                f"| ({_v(d)}, {_v(pe)}) | {int(r['replica'])} | {r['D_eff']:.1e} | {r['psi6_first']:.2f} → "
                f"{r['psi6_second']:.2f} | {r['defects_first']:.3f} → {r['defects_second']:.3f} | "
                f"{'yes' if bool(r['stationary']) else '**no**'} | {low:.3f} | {longest / per_unit:.1f}/D_r "
                f"(kept from {an.min_duration:g}/D_r) | {int(r['n_jumps'])} | "
                f"{r['label_dynamical']} / {r['label_A']} / {b}" + (f" ({heads})" if heads else "") + " |"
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
        lines += [
            f"The N = 100 runs cut at D_r t = {_t(short.production_drt)} ({short.protocol.production_steps} "
            f"production steps), relabelled with SE(|Ψ6|) > {short.analysis.psi6_sem_threshold:.2g} (the full "
            "run's threshold × √(full/short samples)); the same replicas, the same seeds.",
            "",
            *time_lines(short),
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
    """The melting Pe per d (first liquid-or-SL Pe by method A) and where SL appears; undecided points marked."""
    pts = piece.points.copy()
    sw = piece.sweep
    pts["_u"] = [_undecided(p, sw).method("label_A") for _, p in pts.iterrows()]
    out = [
        "| d | Pe sampled | first Pe not solid (method A) | SL points (A) | SL points (B) | undecided (A) |",
        "|---|---|---|---|---|---|",
    ]
    melt = {}
    for d, g in pts.groupby("d"):
        g = g.sort_values("Pe")
        moving = g[g["Pe"] > 0]
        notsolid = moving[moving["label_A"].isin(["liquid", "SL"])]
        melt[d] = float(notsolid["Pe"].min()) if len(notsolid) else np.inf
        sla = ", ".join(f"{x:g}" for x in g.loc[g["label_A"] == "SL", "Pe"])
        slb = ", ".join(f"{x:g}" for x in g.loc[g["label_B"] == "SL", "Pe"])
        und = ", ".join(f"{x:g}" for x in g.loc[g["_u"], "Pe"])
        if not sw.method_b_reachable:
            slb = "cannot reach SL"
        out.append(
            f"| {d:g} | {len(g)} ({g['Pe'].min():g}–{g['Pe'].max():g}) | "
            f"{'none ≤ ' + format(g['Pe'].max(), 'g') if not np.isfinite(melt[d]) else format(melt[d], 'g')} | "
            f"{sla or '—'} | {slb or '—'} | {und or '—'} |"
        )
    ds = sorted(melt)
    verdicts_ = []
    if len(ds) >= 2:
        finite = [(d, melt[d]) for d in ds if np.isfinite(melt[d])]
        mono = all(b[1] <= a[1] for a, b in zip(finite, finite[1:], strict=False))
        verdicts_.append(
            f"- **Melting at lower Pe for larger d** (Fig. 2; at N = 36 the SM's Figs. S3a, S8a): the first non-solid "
            f"Pe {'does not increase' if mono else 'is not monotonic'} with d over the d sampled "
            f"({', '.join(f'{d:g}: {m:g}' for d, m in finite)}) → **{'agrees' if mono else 'differs'}**."
        )
    sl = pts[pts["label_A"] == "SL"]
    if len(pts):
        big = sl[sl["d"] >= 1.0]
        verdicts_.append(
            f"- **SL only for d < 1** (Fig. 2, Figs. S8a,c): method A labels {len(sl)} point(s) SL, "
            f"{len(big)} of them at d ≥ 1 → **{'agrees' if len(big) == 0 else 'differs'}** "
            "(over the d sampled so far)."
        )
    return out + [""] + verdicts_


def structure_lines(piece: Piece) -> list[str]:
    """Shape index and eccentricity per point from the kept structure rows (Figs. S5/S6)."""
    acc: dict[tuple[float, float], list] = {}
    for root in piece.dirs:
        for f in ResultsDir(root).trajectory_files():
            t = Trajectory(f)
            if not t.has("structure"):
                continue
            q, e, dd, pp = t.datasets(["structure/q", "structure/ecc", "parameters/d", "parameters/Pe"])
            for b, (d, pe) in enumerate(zip(dd, pp, strict=True)):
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


def ks_lines(piece: Piece, runs: int = 2, permutations: int = 999, boot: int = 500) -> list[str]:
    """The SM's KS table beside ours: D with its bootstrap interval, the permutation p-value and the null's
    median D, from the first ``runs`` healthy replicas (the SM's two), and the six-fold comparisons."""
    frames = []
    for root in piece.dirs:
        t = structure_table(root, runs=runs, permutations=permutations, boot=boot)
        if len(t):
            frames.append(t)
    if not frames:
        return ["No structure rows in this run (protocol.fields_every = 0): no KS table."]
    table = pd.concat(frames, ignore_index=True)
    lines = [
        f"χ of each defect class against all cells, the six-fold cells and each other, over the snapshots with "
        f"defects of the first {runs} healthy replicas; p from {permutations} permutations of whole "
        "neighbour-number tracks among each replica's cells by the symmetries of the lattice they start on "
        "(translations and reflections, which keep the defects' clusters and pairs whole; the null hypothesis: "
        f"the tracks are independent of χ; p ≥ {1 / (permutations + 1):.0e}, so the SM's "
        f"p < 1e-4 needs 1e4), D's 95 % interval from {boot} resamples of cell tracks, and the null's median D "
        "(what noise alone gives; docs/model.md §5, KS tests). The paper's D are for N = 100, two runs.",
        "",
        "| (d, Pe) | N | comparison | paper D | ours D [95 % CI] | null median D | p | samples |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.sort_values(["d", "Pe"]).iterrows():
        key = (round(float(r["d"]), 6), round(float(r["Pe"]), 6))
        paper = KS_TABLE.get(key, {}) if int(r["N"]) == PAPER_N else {}
        for name, _, _ in KS_PAIRS:
            pre = f"ks_chi_{name}"
            lines.append(
                f"| ({_v(r['d'])}, {_v(r['Pe'])}) | {int(r['N'])} | {name.replace('_', ' ')} | "
                f"{paper.get(name, '—')} | {r[pre + '_D']:.3f} [{r[pre + '_D_lo']:.3f}, {r[pre + '_D_hi']:.3f}] | "
                f"{r[pre + '_D_null']:.3f} | {r[pre + '_p']:.2g} | {r[pre + '_n']} |"
            )
    return lines


def fss_liquid_lines(pieces: list[Piece], ensembles: Path, d: float = 0.1) -> list[str]:
    """The liquid level the FSS toy needs, measured from the runs at deformability ``d``, and the toy's
    bias of (Pe*, ν) at that level (docs/model.md §5, Finite-size scaling)."""
    grid_file = ensembles / "fss_d0.1.toml"
    lines = [
        f"The FSS fit's bias comes from the liquid side, whose \\|Ψ6\\| falls like N^−1/2 rather than as the ansatz "
        f"says; on the toy of `warp_pf.analysis.fss.toy_psi6` (the paper's Pe*, ν, ζ on the solid side, liquid "
        f"\\|Ψ6\\| = c/√N) it grows with c. Measured here: the samples of d = {d:g} in the liquid state "
        "(⟨\\|ΔN_nn\\|⟩ above method B's threshold) at the highest Pe each run reaches, and the toy fitted "
        "(normalised residual) on the FSS ensemble's grid at that c. One N per run, and the N^−1/2 law is assumed.",
        "",
        "| run | N | Pe | liquid samples | ⟨\\|Ψ6\\|⟩ liquid | c = ⟨\\|Ψ6\\|⟩ √N | toy's ν (truth 0.75) "
        "| toy's Pe* (truth 1.967) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    grid = pe_grid(resolve(load_toml(grid_file))) if grid_file.exists() else None
    found = False
    for piece in pieces:
        th = piece.sweep.analysis.defect_threshold
        pts = piece.points[np.isclose(piece.points["d"], d)].sort_values("Pe", ascending=False)
        for _, p in pts.iterrows():
            level, n = liquid_level(_series(piece, d, p["Pe"], "psi6"), _series(piece, d, p["Pe"], "defects"), th)
            if not n:
                continue
            N = int(p["N"])
            c = level * math.sqrt(N)
            fit = fit_fss(*toy_psi6(PAPER_FSS, grid, c)) if grid is not None else None
            nu = f"{fit.nu:.3f} ({fit.nu - PAPER_FSS[1]:+.3f})" if fit else "—"
            ps = f"{fit.pe_star:.3f} ({100 * (fit.pe_star / PAPER_FSS[0] - 1):+.1f} %)" if fit else "—"
            lines.append(f"| {piece.name} | {N} | {_v(p['Pe'])} | {n} | {level:.3f} | {c:.2f} | {nu} | {ps} |")
            found = True
            break
    return lines if found else [f"No liquid samples at d = {d:g} yet."]


# ---------------------------------------------------------------------------- the two rule sets
def results_dirs(data: Path) -> list[Path]:
    """Every committed RESULTS_DIR under ``data`` (a directory with config.json and plan.json), sorted."""
    return sorted(p.parent for p in Path(data).rglob("plan.json") if (p.parent / "config.json").exists())


def relabelled(results: Path, rule_set: str) -> tuple[Sweep, pd.DataFrame, pd.DataFrame]:
    """(sweep, replicas, points) of a RESULTS_DIR relabelled in memory under ``rule_set``."""
    stored = json.loads((results / "config.json").read_text())
    sw = reload(stored, [*rule_overrides(rule_set), ("analysis.figure", False)])
    batches = stored_plan(results / "plan.json", sw) or []
    rows = in_point_context(collect(sw, results, batches), sw)
    return sw, rows, aggregate(rows, sw)


def compared(p: pd.Series, sw: Sweep) -> tuple[str, str, str]:
    """The labels a point's numbers give by the thresholds alone, before asking whether the run can decide
    them (what the tables said before analysis rules version 3, under our rule set)."""
    th = sw.thresholds
    D = float(p["D_eff"])
    return (
        dynamical_label(D, th),
        label_method_a(D, float(p["psi6_sem"]), th),
        label_point_b(D, int(p["n_intermittent"]), int(p["n_ok"]), th),
    )


def rule_set_lines(data: Path) -> list[str]:
    """Every committed RESULTS_DIR relabelled under both rule sets: per point the labels as the thresholds
    alone give them (ours: what the tables said before), and as the run can decide them, each under both
    sets; the numbers that differ between the sets and why a label changes."""
    dirs = results_dirs(data)
    if not dirs:
        return ["No committed runs."]
    lines = [
        "Every committed run (`docs/data/*`), relabelled from its kept series under both rule sets "
        "(`python -m analysis.relabel DIR --rule-set …`; the committed tables are the authors', the default). "
        "*Compared*: the labels the thresholds alone give (under ours, what the tables said before the rule sets "
        "and the undecided labels); *decided*: the labels as the run can decide them (docs/model.md §5). "
        "Labels dynamical / A / B.",
        "",
        "| run | (d, Pe) | N × replicas × samples | ours, compared | ours, decided | authors', compared | "
        "authors', decided (default) | D̄_eff ours → authors' | SE(\\|Ψ6\\|) ours → authors' | "
        "jumps a replica ours → authors' |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    changes, between, clamped, jumped, se_ratio, sl_b = [], [], [], [], [], False
    for d in dirs:
        name = str(d.relative_to(data))
        (so, ro, po), (sa, ra, pa) = relabelled(d, "ours"), relabelled(d, "authors")
        for (_, o), (_, a) in zip(po.iterrows(), pa.iterrows(), strict=True):
            reps = ro[np.isclose(ro["d"], o["d"]) & np.isclose(ro["Pe"], o["Pe"]) & (ro["status"] == "ok")]
            repa = ra[np.isclose(ra["d"], a["d"]) & np.isclose(ra["Pe"], a["Pe"]) & (ra["status"] == "ok")]
            co, ca = compared(o, so), compared(a, sa)
            do = tuple(str(o[c]) for _, c in LABEL_COLS)
            da = tuple(str(a[c]) for _, c in LABEL_COLS)
            samples = int(reps["psi6_n"].iloc[0]) if len(reps) else 0
            lines.append(
                f"| {name} | ({_v(o['d'])}, {_v(o['Pe'])}) | {int(o['N'])} × {int(o['n_ok'])} × {samples} | "
                f"{' / '.join(co)} | {' / '.join(do)} | {' / '.join(ca)} | {' / '.join(da)} | "
                f"{o['D_eff']:.2e} → {a['D_eff']:.2e} | {o['psi6_sem']:.2e} → {a['psi6_sem']:.2e} | "
                f"{reps['n_jumps'].astype(int).tolist()} → {repa['n_jumps'].astype(int).tolist()} |"
            )
            where = f"{name} ({_v(o['d'])}, {_v(o['Pe'])})"
            for (m, _), x, y in zip(LABEL_COLS, co, ca, strict=True):
                if x != y:
                    why = {
                        "dyn.": f"D̄_eff {o['D_eff']:.2e} → {a['D_eff']:.2e} (the authors' clamp of negative slopes)",
                        "A": f"SE(\\|Ψ6\\|) {o['psi6_sem']:.2e} → {a['psi6_sem']:.2e} (√(Σ SE_r²)/R holds no spread "
                        "between the replicas' means)",
                        "B": f"jumps {reps['n_jumps'].astype(int).tolist()} → {repa['n_jumps'].astype(int).tolist()} "
                        "(the authors' hold lets a short first or last excursion stand; no time-fraction rule)",
                    }[m]
                    between.append(f"- {where}, {m}: {x} (ours) → {y} (authors'), by the thresholds alone: {why}.")
            if abs(a["D_eff"] - o["D_eff"]) > 1e-12 * max(abs(o["D_eff"]), 1e-30):
                clamped.append(f"{where}: {o['D_eff']:.2e} → {a['D_eff']:.2e}")
            if o["psi6_sem"] > 0 and np.isfinite(a["psi6_sem"]):
                se_ratio.append((float(a["psi6_sem"] / o["psi6_sem"]), where, o["psi6_sem"], a["psi6_sem"]))
            sl_b |= ca[2] == "SL"
            if reps["n_jumps"].astype(int).tolist() != repa["n_jumps"].astype(int).tolist():
                jumped.append(
                    f"{where}: {reps['n_jumps'].astype(int).tolist()} → {repa['n_jumps'].astype(int).tolist()}"
                )
            for rule, c, dd, p in (("ours", co, do, o), ("the authors'", ca, da, a)):
                if c != dd:
                    heads = [
                        h
                        for h in reason_heads(p["why_undecided"]).split("; ")
                        if h and not h.split(":")[0].endswith("(kept)")
                    ]
                    changes.append(f"- {where}, under {rule}: {' / '.join(c)} → {' / '.join(dd)}: {'; '.join(heads)}.")
    lines += [""]
    if between:
        lines += ["Labels the two rule sets give differently by the thresholds alone:", "", *between, ""]
    else:
        lines += [
            "By the thresholds alone the two rule sets give every committed point the same labels. The numbers "
            "differ: D̄_eff where the authors' clamp sets a replica's negative slope to 0 ("
            + ("; ".join(clamped) if clamped else "nowhere")
            + "); method B's jumps a replica where the authors' hold lets a short first or last excursion stand ("
            + ("; ".join(jumped) if jumped else "nowhere")
            + ("), enough for SL at some point" if sl_b else "), never enough for SL here")
            + "; SE(\\|Ψ6\\|) (ddof 1, and no spread between the replicas' means) by a factor "
            + (
                f"{min(r[0] for r in se_ratio):.2f}–{max(r[0] for r in se_ratio):.2f}, the most at "
                f"{min(se_ratio)[1]}: {min(se_ratio)[2]:.1e} → {min(se_ratio)[3]:.1e}"
                if se_ratio
                else "—"
            )
            + ".",
            "",
        ]
    lines += [
        "Labels the run cannot decide (compared → decided), with the reasons that make them so:"
        if changes
        else "Every label decided.",
        "",
        *changes,
    ]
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
            for p in draw_phase_diagram(piece.points, Path(tmp), label_col=col, sweep=piece.sweep):
                if p.suffix == ".png":
                    dest = figdir / f"repro_{piece.name}_diagram_{col}.png"
                    figdir.mkdir(parents=True, exist_ok=True)
                    dest.write_bytes(p.read_bytes())
                    made.append(dest)
    return made


def status_line(piece: Piece | None, spec: PieceSpec, plan: Sweep | None) -> str:
    sw = piece.sweep if piece is not None else plan
    title = f"{spec.title}; {run_summary(sw)}" if sw is not None else spec.title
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


NOTES = {
    "cpu_long_n36_sl": "A replica that melts and recrystallises within the run shows a liquid excursion of its "
    "defect signal and a dip of \\|Ψ6\\|; method B counts it as two jumps only if it lasts at least "
    "min_duration/D_r, and otherwise the pooled D̄_eff decides the label. The paper's SL at this point "
    "rests on such switching in full-length runs at N = 100; three short replicas at N = 36 can show whether "
    "it happens, not how often.",
}


def report(data: Path, figdir: Path, ensembles: Path = ENSEMBLES) -> str:
    pieces = {
        name: load_piece(name, sorted(data.glob(spec.data)) if "*" in spec.data else [data / spec.data])
        for name, spec in PIECES.items()
    }
    plans = {name: planned(spec, ensembles) for name, spec in PIECES.items()}
    n36, n100, cpu, cpu_sl = (pieces[k] for k in ("n36", "n100", "cpu_short_n36", "cpu_long_n36_sl"))
    L = [
        "# Reproduction: the paper side by side with our runs",
        "",
        "Generated by `python -m analysis.reproduction` from `docs/data/` (rerun it when a piece lands). "
        "The paper: Loewe, Chiang, Marenduzzo, Marchetti, PRL 125, 038003 (2020) and its SM. "
        "Labels: dynamical (D̄_eff above its threshold), method A (SL where the \\|Ψ6\\| standard error is also above "
        "its threshold), method B (SL where most replicas' defect signals are intermittent); docs/model.md §5. "
        "Every time in units of 1/D_r below is computed from the run's config (steps · Δt · D_r). The paper's "
        f"named labels are for N = {PAPER_N}; a run at another N is compared only with what the paper says at "
        "that N. A label whose numbers lie within two standard errors of their threshold is undecided and "
        "counts as neither agreement nor disagreement.",
        "",
        "## What is done",
        "",
        *(status_line(pieces[name], spec, plans[name]) for name, spec in PIECES.items()),
        "",
    ]
    titled = ((n100, ""), (n36, ""), (cpu, ", CPU short run"), (cpu_sl, ", CPU run of (0.1, 2.4)"))
    for piece, what in titled:
        if piece is None:
            continue
        title = "N = " + ", ".join(str(int(N)) for N in sorted(piece.points["N"].unique())) + what
        sw = piece.sweep
        L += [f"## Named points, {title} (D_r t = {_t(sw.production_drt)})", ""]
        L += time_lines(sw) + [""]
        rows, tally = named_table(piece, only_run=piece is cpu_sl)
        L += rows
        L += ["", tally_line(tally), "", thresholds_line(sw), ""]
        if piece.name in NOTES:
            L += [NOTES[piece.name], ""]
        named_here = [(d, pe) for d, pe, _, _ in NAMED if _point(piece.points, d, pe) is not None]
        L += ["Its replicas one by one:", "", *replica_lines(piece, named_here), ""]
        if piece is cpu_sl and cpu is not None:  # the same seeds: the short run is this run's beginning
            a, b = _series(cpu, 0.1, 2.4, "psi6"), _series(piece, 0.1, 2.4, "psi6")
            same = len(a) == len(b) and all(np.array_equal(x, y[: len(x)]) for x, y in zip(a, b, strict=True))
            L += [
                f"The first {len(a[0]) if a else 0} samples of each replica's \\|Ψ6\\|(t) "
                f"{'equal' if same else 'DIFFER from'} the CPU short run's bit for bit (the same seeds and "
                "protocol up to there: the short run is this run's beginning).",
                "",
            ]
        L += ["Sources:", *provenance_lines(piece), ""]
    if n36 is not None:
        L += ["## The N = 36 boundary (Figs. 2, S3a, S8a,c)", ""]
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
            "Not run yet: the N = 100 named points (structure rows at every field snapshot) feed "
            "`python -m warp_pf.reports.structure`. The paper's KS distances, for comparison: "
            + "; ".join(
                f"({d:g}, {pe:g}): " + ", ".join(f"{k.replace('_', ' ')} {v:g}" for k, v in t.items())
                for (d, pe), t in KS_TABLE.items()
            )
            + ".",
        ]
    else:
        L += ks_lines(n100)
    L += ["", "## The two rule sets on the committed runs (docs/model.md §5, Rule sets)", ""]
    L += rule_set_lines(data)
    L += ["", "## The liquid level of the FSS toy (docs/model.md §5, Finite-size scaling)", ""]
    L += fss_liquid_lines([p for p in (n100, n36, cpu, cpu_sl) if p is not None], ensembles)
    checked = False
    prefix = plans["n100"].drt(plans["n100"].protocol.msd_prefix) if plans["n100"] is not None else None
    n36_drt = (n36.sweep if n36 is not None else plans["n36"]).production_drt if (n36 or plans["n36"]) else None
    if n100 is not None:
        span = _t(n36_drt) if n36_drt else "?"
        L += ["", f"## The short-run check (is D_r t = {span} long enough for the N = 36 diagram?)", ""]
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
        missing.append(
            f"- The short-run check (N = 100 truncated to D_r t = {_t(prefix) if prefix else '?'} and relabelled): "
            "needs the N = 100 run"
        )
    L += missing
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.reproduction", description=__doc__.split("\n\n")[0])
    add_version(p)
    p.add_argument("--data", default="docs/data", help="where the runs' RESULTS_DIRs are committed")
    p.add_argument("--out", default="docs/reproduction.md", help="the report to write")
    p.add_argument("--ensembles", default=str(ENSEMBLES), help="the ensemble files of the pieces not run yet")
    a = p.parse_args(argv)
    out = Path(a.out)
    text = report(Path(a.data), out.parent / "figures", Path(a.ensembles))
    out.write_text(text)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
