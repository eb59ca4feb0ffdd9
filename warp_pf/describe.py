"""What every configuration key and every table column means: the reference the docs are generated from.

``python -m warp_pf.sweep --describe-config`` prints the configuration reference (docs/configuration.md)
and ``--describe-columns`` the column guide of ``replicas.csv``, ``points.csv`` and ``batches.csv``
(docs/outputs.md); ``python -m warp_pf.describe`` writes both into those pages, between their
``<!-- generated … -->`` markers, and the dry run's numbers into the comments of the GPU ensembles
(:data:`GENERATED_ENSEMBLES`).  tests/test_describe.py fails when a schema key or a table column has
no entry here, or when the committed docs are not what these functions print.
"""

from __future__ import annotations

from .config import SCHEMA, load_toml, resolve
from .cost_model import MEASURED_KERNELS, RateModel, fmt_duration
from .plan import plan

#: per configuration key: its meaning (units in brackets; δx the grid spacing, δt the time unit)
CONFIG_DOCS: dict[str, str] = {
    "system.n": "cells per row (N = n²); a list (no repeats) gives one batch family per N (finite-size scaling)",
    "system.spacing": "triangular-lattice spacing ℓ [δx]; the box is Lx = ℓ n, Ly = ⌊ℓ n √3/2⌋",
    "system.Lx": "explicit box width [sites] (default: from the lattice)",
    "system.Ly": "explicit box height [sites] (default: from the lattice)",
    "system.init_radius": "radius of the initial disks (φ = φ0 inside) [δx]; < L/2 − 4 and (r/R)² inside "
    "`numerics.area_range`",
    "system.jitter": "uniform seeded jitter of the initial centres [δx]",
    "model.eps": "ε, the cell–cell repulsion (sets α = ε/d)",
    "model.phi0": "φ0, the bulk value of a cell's field",
    "model.R": "R, the target radius [δx]",
    "model.lam": "λ, the area stiffness",
    "model.gamma": "γ, the friction",
    "model.Dr": "D_r, the rotational diffusion rate [1/δt]; one step is Δt·D_r in D_r t",
    "model.xi": "ξ, the interface width [δx] (K = αξ²/2); ≥ 1",
    "grid.d": "deformability d = ε/α: a list, or `{start, stop, step}` (stop included; ≤ 10 000 values)",
    "grid.Pe": "Péclet number Pe = v0/(D_r R): a list or `{start, stop, step}`",
    "grid.points": "instead of the axes: explicit (d, Pe) pairs, `[[0.1, 1.6], [2.0, 0.6]]`; finite, in the axes' "
    "ranges, no repeats",
    "grid.Pe_for_n": 'per-N Pe grid (FSS): `[grid.Pe_for_n]` with `"6" = {start = 1.8, stop = 2.2, step = 0.05}`; '
    "overrides `grid.Pe` for that n; not with `grid.points`",
    "grid.replicas": "independent replicas per point",
    "grid.seed": "base seed; a replica's seed hashes (seed, N, d, Pe, replica), never the batch packing",
    "protocol.preset": "a named protocol (`warp_pf/config/presets.py`): paper (the SM's: the defaults below) or "
    "explore (a first look: 5000 + 5000 steps, 30 000 of production sampled every 250, D̄_eff > 2e-3 and the SE "
    "threshold scaled to its samples); it fills in the [protocol] and threshold keys not given",
    "protocol.relax_steps": "Pe = 0 relaxation of the initial disks [steps]",
    "protocol.equilibrate_steps": "motile, unsampled [steps]",
    "protocol.production_steps": "sampled [steps]; a multiple of `sample_every`, at least 8 samples",
    "protocol.sample_every": "centres, angles and areas recorded every so many steps",
    "protocol.fields_every": "φ snapshots for the structure analysis and movies every so many steps (0 = none); a "
    "multiple of `sample_every`",
    "protocol.checkpoint_every": "checkpoint and production-segment interval [steps] (a multiple of `sample_every`)",
    "protocol.msd_every": "positions for the MSD every so many steps (0: every sample); divides `production_steps`",
    "protocol.msd_prefix": "also keep the MSD of the production's first so many steps (`tables.short_run` reads "
    "the run as if it had stopped there)",
    "protocol.start": 'initial condition: "lattice" (the relaxed triangular lattice; a point is reached by melting) '
    'or "liquid" (the relaxed lattice melted at `melt_Pe` for `melt_steps`, then quenched to the point\'s Pe for '
    "`equilibrate_steps`: reached by freezing); in the config hash, recorded in config.json (docs/choices.md)",
    "protocol.melt_Pe": 'liquid start only: the Péclet number of the melt (under `numerics.L = "auto"` the '
    "subdomain holds the faster of it and the point's Pe)",
    "protocol.melt_steps": "liquid start only: steps of the melt, between the relaxation and the equilibration "
    "(counted in every total: checkpoints, progress, the dry run's cost)",
    "numerics.dt": "Δt [δt]",
    "numerics.precision": "float32 or float64",
    "numerics.laplacian": "9pt (isotropic) or 5pt",
    "numerics.advection": "upwind3 (third-order upwind) or central",
    "numerics.L": 'subdomain side [sites], its two outer rings held at φ = 0: an integer, or `"auto"` (each point\'s '
    "L from `params.subdomain_for`: 41, 51 or 61 by d·Pe, scaled by R/12)",
    "numerics.recentre": "re-centre a subdomain when the centre of mass drifts more than this [δx]",
    "numerics.border_tol": "a replica stops when |φ| on a cell's last evolving ring passes this (< φ0)",
    "numerics.area_range": "… or when a cell's ∫φ²/(πR²φ0²) leaves this range",
    "numerics.force_unstable": "run (d, Δt) past the forward-Euler bound (stability studies)",
    "numerics.integrator": "euler, or area_implicit (the area term at the new time: two passes a step)",
    "numerics.h_sum": "float, or fixed: h and the per-cell sums in int64 fixed point, bitwise reproducible runs",
    "run.device": "auto (CUDA if present, else CPU), cpu, cuda, cuda:N",
    "run.max_batch": "most replicas per batch (packing only: a resume keeps the stored plan)",
    "run.output": "RESULTS_DIR",
    "run.executor": "local, or dask (docs/cluster.md)",
    "run.scheduler": 'a Dask scheduler\'s address (with `executor = "dask"`)',
    "run.workers": 'size of a Dask LocalCluster (with `executor = "dask"`; at most the host\'s cores)',
    "run.chunk": "steps between progress updates and `--stop-after` checks",
    "run.shard": '`"I/K"`: this RESULTS_DIR holds shard I of K (what `--shard` sets)',
    "run.keep": "full, or series: keep only the series the tables are computed from (no positions, no fields)",
    "run.concurrent": "batches run at once in turns, each on a CUDA stream of its own (local executor; on the CPU the "
    "same results, no faster)",
    "run.processes": 'CPU only: batches at once in worker processes of their own; `"auto"`: the cores available, '
    "for batches of ≥ 1e9 cell-site updates (cut so each core has one); 1: one after another in this process",
    "run.confirm_above_hours": "a run estimated longer than this [hours of wall time] stops before its first step "
    "(exit 2, with the estimate and how to shorten it) unless `--yes`; `--stop-after` bounds a run itself",
    "analysis.deff_window": "MSD fit window as fractions of the longest lag (the paper: D_r t ∈ [250, 750] of 1000)",
    "analysis.d_eff_threshold": "liquid if D̄_eff is above",
    "analysis.psi6_sem_threshold": "SL by method A if also the standard error of |Ψ6| is above",
    "analysis.defect_threshold": "method B: ⟨|ΔN_nn|⟩ binarised at this",
    "analysis.min_duration": "method B: excursions shorter than this × 1/D_r are removed",
    "analysis.min_jumps": "method B: a replica is intermittent with at least this many jumps",
    "analysis.min_state_fraction": "method B: … and at least this fraction of its time in each state (unset: the "
    "rule set's, none for the authors', 0.1 for ours)",
    "analysis.figure": "draw the phase diagram at the end",
    "analysis.rule_set": "whose rules turn the series into labels: the authors' analysis scripts (method B's 101-frame "
    "hold, SE(|Ψ6|) per run, D_eff ≥ 0) or ours (docs/model.md §5, Rule sets); a change relabels from the kept series",
}


def _shown(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, dict):
        return "{}"
    return f"{v:_}" if isinstance(v, int) else str(v)


def _bound(v, open_end: str) -> str:
    if v is None:
        return open_end
    if isinstance(v, int):
        return "2³¹ − 2" if v == 2**31 - 2 else "2³¹ − 1" if v == 2**31 - 1 else f"{v:_}"
    return f"{v:g}"


def _allowed(spec: tuple) -> str:
    kind, _, lo, hi = spec
    if kind == "choice":
        return " / ".join(map(str, lo))
    if kind in ("int", "float", "int_or_none", "float_or_none", "int_or_list", "axis", "axis_table") and (lo, hi) != (
        None,
        None,
    ):
        # an open end is written open: every number is refused when it is not finite (no value is ∞)
        return f"{'(' if lo is None else '['}{_bound(lo, '−∞')}, {_bound(hi, '∞')}{')' if hi is None else ']'}"
    if kind == "float":  # the model's and the numerics' own rules (ModelParams, Numerics) bound these
        return "number (docs/model.md §2, §4)"
    return {"bool": "true / false", "pair": "[a, b]", "path": "a path", "device": "auto, cpu, cuda, cuda:N",
            "shard": '"I/K"', "L": '"auto" or an integer', "points": "[[d, Pe], …]"}.get(kind, kind)  # fmt: skip


def config_markdown() -> str:
    """The configuration reference: every schema key with its default, allowed values and meaning."""
    out = [
        "| key | default | allowed | meaning |",
        "|---|---|---|---|",
    ]
    for sec, keys in SCHEMA.items():
        for k, spec in keys.items():
            name = f"{sec}.{k}"
            out.append(f"| `{name}` | {_shown(spec[1])} | {_allowed(spec)} | {CONFIG_DOCS[name]} |")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- the tables
_PARAMS = {
    "N": ("1", "cells per replica (n²)"),
    "L": ("sites", "subdomain side of the batch (numerics.L, or the point's under 'auto')"),
    "d": ("1", "deformability ε/α"),
    "Pe": ("1", "Péclet number v0/(D_r R)"),
    "alpha": ("1", "α = ε/d, the cell's bulk free-energy scale"),
    "K": ("δx²", "K = αξ²/2, the interface stiffness"),
    "v0": ("δx/δt", "self-propulsion speed Pe·D_r·R (written at the 15 digits of the inputs)"),
}
#: per table: column → (unit, meaning and how it is computed); docs/model.md §5 defines the observables
COLUMN_DOCS: dict[str, dict[str, tuple[str, str]]] = {
    "replicas.csv": {
        **{k: _PARAMS[k] for k in ("N",)},
        "n": ("1", "cells per row"),
        **{k: _PARAMS[k] for k in ("L", "d", "Pe", "alpha", "K", "v0")},
        "replica": ("1", "replica index at its point (0 …)"),
        "seed": ("1", "the replica's seed, hashed from (grid.seed, N, d, Pe, replica): its noise and initial state"),
        "batch": ("1", "the batch it ran in (tables/, trajectories/batch_XXX); in a merge, per shard"),
        "shard": ("", "merges only: the shard ('I/K') it ran in"),
        "status": ("", "ok, or why the replica was stopped: area_runaway, left_subdomain, non_finite"),
        "fail_step": ("steps", "the step it was stopped at (-1: never)"),
        "border_max": ("1", "largest |φ| seen on a cell's last evolving ring (stopped past numerics.border_tol)"),
        "D_eff": (
            "1",
            "D̄_eff: slope of the MSD over the fit window / (4 D0), D0 = v0²/(2 D_r); the authors' rules: 0 where "
            "the slope is ≤ 0 or v0 = 0; ours: as fitted, NaN at Pe = 0",
        ),
        "psi6_mean": ("1", "time average of |Ψ6|(t), the global hexatic order over the production"),
        "psi6_var": ("1", "variance of the |Ψ6|(t) samples"),
        "psi6_n": ("1", "samples of |Ψ6|(t)"),
        "psi6_sem": (
            "1",
            "standard error of this replica's |Ψ6|: its std / √psi6_n (ddof 1 under the authors' rules, 0 under ours)",
        ),
        "defects_mean": ("1", "time average of ⟨|ΔN_nn|⟩(t) = ⟨|N_nn − 6|⟩ over the cells (Delaunay neighbours)"),
        "n_jumps": (
            "1",
            "method B: jumps of the smoothed defect signal (binarised at analysis.defect_threshold; the authors' "
            "101-frame hold or our deletion of short runs)",
        ),
        "fraction_liquid": ("1", "method B: fraction of the production the cleaned defect signal is liquid"),
        "intermittent": ("", "method B: ≥ min_jumps jumps and ≥ min_state_fraction of the time in each state"),
        "psi6_first": ("1", "mean |Ψ6| of the production's first half"),
        "psi6_second": ("1", "mean |Ψ6| of its second half"),
        "defects_first": ("1", "mean ⟨|ΔN_nn|⟩ of the first half"),
        "defects_second": ("1", "mean ⟨|ΔN_nn|⟩ of the second half"),
        "stationary": ("", "false where the halves lie in different phases and differ by > 3 errors (a transient)"),
        "msd_early": ("δx²", "mean MSD over the first third of the fit window's lags"),
        "msd_late": ("δx²", "mean MSD over its last third"),
        "msd_alpha": ("1", "the MSD's exponent over the fit window, ln(msd_late/msd_early)/ln(t_late/t_early)"),
        "psi6_tau": ("samples", "integrated autocorrelation time of |Ψ6|(t) (Sokal's window)"),
        "psi6_spans": ("1", "correlation times the |Ψ6| series spans, psi6_n/psi6_tau (20 needed to compare SE(|Ψ6|))"),
        "label_dynamical": (
            "",
            "solid / liquid by D̄_eff and analysis.d_eff_threshold; undefined at Pe = 0 (ours); undecided where "
            "the MSD over the window cannot decide it",
        ),
        "label_A": (
            "",
            "method A for this replica alone: SL if liquid and psi6_sem > the threshold × √n_ok; undecided where "
            "the run cannot decide it",
        ),
        "label_B": ("", "method B for this replica alone: SL if liquid and intermittent; undecided likewise"),
        "why_undecided": (
            "",
            "why a label of this replica is undecided, with the numbers ('' where every one is decided)",
        ),
        "batch_wall_time": ("s", "wall time of the whole batch (the same on each of its rows: see batches.csv)"),
        "batch_site_updates_per_s": ("1/s", "the batch's cell-site updates per second (B·N·L²·steps / wall time)"),
    },
    "points.csv": {
        **{k: _PARAMS[k] for k in ("N", "d", "Pe", "L", "alpha", "K", "v0")},
        "replicas": ("1", "replicas at the point"),
        "n_ok": ("1", "healthy replicas (status ok): every column below is over these"),
        "D_eff": ("1", "D̄_eff: mean of the healthy replicas' D_eff"),
        "D_eff_se": ("1", "standard error of D_eff: std of the replicas' / √n_ok"),
        "psi6_mean": ("1", "⟨|Ψ6|⟩ of the pooled series"),
        "psi6_sem": (
            "1",
            "standard error of |Ψ6|, method A's number: √(Σ SE_r²)/n_ok (the authors' rules), of the pooled series "
            "(ours)",
        ),
        "psi6_sem_se": ("1", "its error: the jackknife over replicas"),
        "psi6_replica_spread": ("1", "std of the replicas' psi6_mean / √n_ok"),
        "msd_alpha": (
            "1",
            "the exponent of the replicas' mean MSD over the fit window (from their msd_early, msd_late)",
        ),
        "psi6_tau": ("samples", "mean of the replicas' |Ψ6| correlation times"),
        "psi6_spans": ("1", "correlation times the shortest replica's |Ψ6| series spans (20 needed for SE(|Ψ6|))"),
        "defects_mean": ("1", "⟨|ΔN_nn|⟩ of the pooled series"),
        "n_jumps": ("1", "method B: jumps summed over the replicas (informative)"),
        "fraction_liquid": ("1", "method B: fraction of the pooled time liquid (informative)"),
        "n_intermittent": ("1", "method B: healthy replicas that are intermittent"),
        "n_nonstationary": ("1", "healthy replicas flagged not stationary"),
        "label_dynamical": (
            "",
            "solid / liquid by D̄_eff; undefined at Pe = 0 (ours); failed without a healthy replica; undecided "
            "where the MSD over the fit window cannot decide it (msd_alpha)",
        ),
        "label_A": (
            "",
            "method A: SL if liquid and psi6_sem > analysis.psi6_sem_threshold; undecided where the run cannot "
            "decide it (msd_alpha, psi6_spans)",
        ),
        "label_B": (
            "",
            "method B: SL if liquid and more than half the healthy replicas intermittent; undecided where the run "
            "cannot decide it (msd_alpha, or a replica cannot hold the jumps)",
        ),
        "label_structural": ("", "solid if ⟨|Ψ6|⟩ > 0.5, else liquid (the figures use it at Pe = 0)"),
        "undecided": (
            "",
            "some label is undecided, or kept though D̄_eff or SE(|Ψ6|) lies within two of its errors of its "
            "threshold: why_undecided says which",
        ),
        "why_undecided": ("", "the reasons, '; ' between them, each naming the labels it concerns and its numbers"),
    },
    "batches.csv": {
        "shard": ("", "merges only: the shard the batch ran in"),
        "batch": ("1", "batch index (tables/, trajectories/batch_XXX)"),
        "N": ("1", "cells per replica"),
        "L": ("sites", "subdomain side"),
        "replicas": ("1", "replicas in the batch (B)"),
        "n_ok": ("1", "of them healthy"),
        "wall_time": ("s", "wall time of the batch from its first step (or its resume) to its last"),
        "site_updates_per_s": ("1/s", "B·N·L²·steps / wall_time (the throughput docs/performance.md quotes)"),
    },
}


#: what the tables leave to the config (one value for a whole RESULTS_DIR, so no column repeats it)
NOT_COLUMNS = (
    "**Which start a replica used** is not a column: one RESULTS_DIR has one initial condition, "
    '`protocol.start` ("lattice", reached by melting, or "liquid", reached by freezing) with a liquid '
    "start's `melt_Pe` and `melt_steps`, recorded in its `config.json` and covered by the config hash every "
    "table's manifest carries (so shards of a melting and a freezing run never merge). "
    "`warp_pf.results.ResultsDir(out).sweep().protocol.start` reads it back.",
)


def columns_markdown() -> str:
    """The column guide of the sweep's three tables (docs/outputs.md)."""
    out = []
    for table, cols in COLUMN_DOCS.items():
        out += [f"### `{table}`", "", "| column | unit | meaning |", "|---|---|---|"]
        out += [f"| `{c}` | {u or '—'} | {m} |" for c, (u, m) in cols.items()]
        out.append("")
    out += [*NOT_COLUMNS, ""]
    return "\n".join(out)


#: the docs pages that carry a generated block: page → the function that prints it
GENERATED = {"docs/configuration.md": config_markdown, "docs/outputs.md": columns_markdown}
BEGIN, END = "<!-- generated by", "<!-- end of generated -->"


def with_generated(page: str, text: str) -> str:
    """``page`` with the block between its markers replaced by ``text``."""
    a = page.index(BEGIN)
    a = page.index("\n", a) + 1
    b = page.index(END, a)
    return page[:a] + text + page[b:]


#: the ensembles whose comments carry the dry run's numbers for a GPU (replicas, batches, cell-site updates, the
#: time at the measured H100 rates) in a generated block: numbers a hand could let go stale
GENERATED_ENSEMBLES = (
    "ensembles/demo.toml",
    "ensembles/paper_n36.toml",
    "ensembles/paper_n100.toml",
    "ensembles/repro_n36.toml",
    "ensembles/repro_n100_points.toml",
    "ensembles/fss_d0.1.toml",
    "ensembles/fss_d0.1_pilot.toml",
    "ensembles/fss_d01.toml",
)


def gpu_dry_run(cfg, gpu: str = "H100") -> list[str]:
    """What ``--dry-run --for-device GPU`` says of the whole sweep, as lines the ensembles' comments carry
    (generated: ``python -m warp_pf.describe``; tests/test_generated.py compares): its replicas, batches and
    cell-site updates as a GPU node packs them (run.max_batch a batch, :func:`warp_pf.plan.plan` with
    ``machine=False``) and its time at the GPU's measured rates, naming the kernels they were measured on."""
    cfg = cfg.with_shard("")
    batches = plan(cfg, "cuda", machine=False)
    model = RateModel(gpu, gpu=True)
    updates = sum(b.B * b.N * b.L**2 for b in batches) * cfg.protocol.total_steps
    reps = sum(b.B for b in batches)
    Ns = sorted({b.N for b in batches})
    Ls = sorted({b.L for b in batches})
    lines = [
        f"{reps} replicas of N = {', '.join(map(str, Ns))} in {len(batches)} batch(es) of at most "
        f"{max(b.B for b in batches)} (L = {', '.join(map(str, Ls))}); {updates:.2e} cell-site updates"
    ]
    if not model.known:
        return [*lines, f"no measured rate for {gpu} (MEASURED_RATES): no time"]
    secs = model.seconds(cfg, batches)
    what = next((v for k, v in MEASURED_KERNELS.items() if k.lower() in gpu.lower()), "")
    lines.append(f"on one {gpu}: ≈ {fmt_duration(secs)} at its measured rates ({what})")
    return lines


def ensemble_block(path) -> str:
    """The generated block of an ensemble's comments (:func:`gpu_dry_run` of its config), as
    TOML comment lines; the last line's ``# `` is the one the end marker's line starts with."""
    return "".join(f"# {line}\n" for line in gpu_dry_run(resolve(load_toml(path)))) + "# "


def main(argv=None) -> int:
    """Write the generated blocks of the docs pages and of the ensembles' comments (run from the repository's
    root)."""
    import argparse
    from pathlib import Path

    p = argparse.ArgumentParser(prog="python -m warp_pf.describe", description=main.__doc__)
    p.add_argument("--root", default=".", help="the repository's root (default: here)")
    a = p.parse_args(argv)
    for rel, make in GENERATED.items():
        path = Path(a.root) / rel
        path.write_text(with_generated(path.read_text(), make()))
        print(path)
    for rel in GENERATED_ENSEMBLES:
        path = Path(a.root) / rel
        path.write_text(with_generated(path.read_text(), ensemble_block(path)))
        print(path)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
