"""What every configuration key and every table column means: the reference the docs are generated from.

``python -m warp_pf.sweep --describe-config`` prints the configuration reference (docs/configuration.md)
and ``--describe-columns`` the column guide of ``points.csv`` and ``replicas.csv`` (docs/outputs.md);
tests/test_describe.py fails when a schema key or a table column has no entry here, or when the
committed docs are not what these functions print.  No warp import: it runs anywhere.
"""

from __future__ import annotations

from .config import SCHEMA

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
    "run.concurrent": "batches run at once in turns, each on a CUDA stream of its own (local executor)",
    "analysis.deff_window": "MSD fit window as fractions of the longest lag (the paper: D_r t ∈ [250, 750] of 1000)",
    "analysis.d_eff_threshold": "liquid if D̄_eff is above",
    "analysis.psi6_sem_threshold": "SL by method A if also the standard error of |Ψ6| is above",
    "analysis.defect_threshold": "method B: ⟨|ΔN_nn|⟩ binarised at this",
    "analysis.min_duration": "method B: excursions shorter than this × 1/D_r are removed",
    "analysis.min_jumps": "method B: a replica is intermittent with at least this many jumps",
    "analysis.min_state_fraction": "method B: … and at least this fraction of its time in each state",
    "analysis.figure": "draw the phase diagram at the end",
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
    if kind in ("int", "float", "int_or_none", "int_or_list", "axis", "axis_table") and (lo, hi) != (None, None):
        return f"[{_bound(lo, '−∞')}, {_bound(hi, '∞')}]"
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
