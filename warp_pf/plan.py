"""Packing a sweep into batches: which tasks run together, in which shard, and the stored plan.

A *task* is one (N, d, Pe, replica).  Tasks of one N and one subdomain side L are packed, in
grid order, into as few batches as fit the device and the host (:func:`batch_capacity`, from
:mod:`warp_pf.resources`); batches never mix N or L.  A shard (``run.shard = "i/k"``) is a
contiguous, cost-balanced run of whole points (:func:`shard_assignment`).  The packing a run
chose is stored in ``plan.json`` (:func:`plan_document`), and a resume reuses it
(:func:`stored_plan`) so every batch keeps its identity (:mod:`warp_pf.identity`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import config, resources
from .analysis.rules import rule_set_words
from .config import Sweep
from .config.presets import preset_words, thresholds_lines
from .identity import PLAN_FORMAT, BatchSpec
from .params import ConfigError
from .paths import FileRefused, load_json
from .resources import Resources, batch_cost, fmt_bytes, itemsize, state_bytes
from .warp_runtime import device_note, resolve_device


def batch_capacity(cfg: Sweep, n: int, L: int, device: str, replicas: int = 1, machine: bool = True) -> int:
    """Most replicas of (n, L) in one batch: run.max_batch, half the free device memory, the host's share
    (``replicas``: how many the group holds, which says whether it is cut for the CPU's processes).
    ``machine=False``: run.max_batch alone, whatever this machine holds (a plan the docs can quote)."""
    box = cfg.box(n)
    cap = cfg.run.max_batch
    if not machine:
        return cap
    per = resources.bytes_per_replica(cfg, n, box, L)
    free = resources.device_free(device)
    if free is not None:
        cap = min(cap, max(1, int(0.5 * free[0] / resources.device_share(cfg) // per)))
    parts = cpu_parts(cfg, device, n, L, replicas)
    avail, k = resources.host_available(), (parts if parts > 1 else resources.in_turns(cfg))
    if avail is not None and k:
        one = batch_cost(cfg, n, box, L, 1, device).host - resources.BASELINE_HOST_BYTES
        if cfg.run.executor == "local" and parts == 1:  # k batches in turns share one process (one baseline)
            budget = (0.8 * avail - resources.BASELINE_HOST_BYTES) / k
        else:  # k worker processes, each with its own
            budget = 0.8 * avail / k - resources.BASELINE_HOST_BYTES
        cap = min(cap, max(1, int(budget // max(one, 1))))
    return cap


def point_order(cfg: Sweep) -> list[tuple[int, int, float, float]]:
    """Every (n, L, d, Pe) point of the whole sweep, in the order batches are packed: by n, then L, then grid order."""
    out = []
    for n in cfg.sizes:
        by_L: dict[int, list] = {}
        for d, pe in cfg.points(n):
            by_L.setdefault(cfg.L_at(d, pe), []).append((d, pe))
        out += [(n, L, d, pe) for L in sorted(by_L) for d, pe in by_L[L]]
    return out


def shard_assignment(cfg: Sweep, k: int) -> list[int]:
    """The shard (0 … k-1) of each point of :func:`point_order`, balanced by cost.

    The points are cut, in packing order, into k contiguous runs of nearly equal cost
    (replicas · N · L² · steps): a point goes to the shard in which the middle of its cost
    falls.  Contiguous runs keep points of one (N, L) together, so a shard packs into as
    few batches as the whole sweep would; every shard's cost is within one point's cost
    of total/k.  Depends on the config only (never on the device or on other runs).
    """
    pts = point_order(cfg)
    cost = np.array([n * n * L * L for n, L, _, _ in pts], dtype=float)
    mid = np.cumsum(cost) - cost / 2
    return [min(k - 1, int(k * m / cost.sum())) for m in mid]


def check_shard(cfg: Sweep) -> None:
    """Refuse a shard count that leaves a shard without points (before anything is planned)."""
    sh = cfg.shard
    if sh is None:
        return
    i, k = sh
    counts = np.bincount(shard_assignment(cfg, k), minlength=k)
    if (counts == 0).any():
        most = next(
            j
            for j in range(min(k - 1, len(point_order(cfg))), 0, -1)
            if (np.bincount(shard_assignment(cfg, j), minlength=j) > 0).all()
        )
        raise ConfigError(
            f"run.shard = '{i}/{k}': this sweep's {len(point_order(cfg))} points cannot be cut into {k} shards "
            f"that each hold a point; allowed k ≤ {most}"
        )


def shard_tasks(cfg: Sweep) -> list[tuple[int, int, float, float, int]]:
    """The (n, L, d, Pe, replica) tasks this RESULTS_DIR runs: all of them, or those of ``run.shard``."""
    pts = point_order(cfg)
    sh = cfg.shard
    if sh is not None:
        owner = shard_assignment(cfg, sh[1])
        pts = [p for p, o in zip(pts, owner, strict=True) if o == sh[0]]
    return [(n, L, d, pe, r) for n, L, d, pe in pts for r in range(cfg.grid.replicas)]


def cpu_parts(cfg: Sweep, device: str, n: int, L: int, replicas: int) -> int:
    """Batches a (n, L) group of ``replicas`` is cut into at least, so the CPU's processes share it.

    One on a GPU; with ``run.processes`` = p > 1 on the CPU, p (at most one replica each) — for
    ``"auto"`` only while each part keeps :data:`~warp_pf.resources.SPLIT_MIN_UPDATES`.  A replica's
    results do not depend on its batch, so the cut changes no number in the tables."""
    p = resources.cpu_processes(cfg, device)
    if p == 1:
        return 1
    parts = min(p, replicas)
    avail = resources.host_available()
    if avail is not None:  # no more processes than the host memory holds, one replica each at least
        one = batch_cost(cfg, n, cfg.box(n), L, 1, device).host
        parts = min(parts, max(1, int(0.8 * avail // max(one, 1))))
    if cfg.run.processes == "auto":
        work = replicas * n * n * L * L * cfg.protocol.total_steps
        parts = max(1, min(parts, int(work // resources.SPLIT_MIN_UPDATES)))
    return parts


def plan(cfg: Sweep, device: str, machine: bool = True) -> list[BatchSpec]:
    """Deterministic packing of every (n, d, Pe, replica) task (of the shard) into batches of one (n, L):
    as few as fit (:func:`batch_capacity`), and on a CPU with several processes at least
    :func:`cpu_parts` per group.  ``machine=False`` packs by run.max_batch alone, as a GPU node with the
    memory for it would (the plan behind the numbers the ensembles' comments quote)."""
    g = cfg.grid
    groups: dict[tuple[int, int], list] = {}
    for n, L, d, pe, r in shard_tasks(cfg):
        groups.setdefault((n, L), []).append((d, pe, r))
    batches: list[BatchSpec] = []
    for (n, L), tasks in groups.items():
        cap = batch_capacity(cfg, n, L, device, len(tasks), machine)
        parts = cpu_parts(cfg, device, n, L, len(tasks)) if machine else 1
        nb = max(math.ceil(len(tasks) / cap), parts)
        size = math.ceil(len(tasks) / nb)
        nb = math.ceil(len(tasks) / size)  # no empty batch where the parts do not divide the tasks evenly
        for k in range(nb):
            spec = BatchSpec(len(batches), n, cfg.box(n), L)
            for d, pe, r in tasks[k * size : (k + 1) * size]:
                spec.d.append(d)
                spec.Pe.append(pe)
                spec.replica.append(r)
                spec.seed.append(config.task_seed(g.seed, n, d, pe, r))
            batches.append(spec)
    return batches


def packing_problem(cfg: Sweep, batches: list[BatchSpec]) -> str:
    """Why ``batches`` are not a packing :func:`plan` makes of this config's tasks ('' if they are one): each (n, L)
    group's tasks in their order, cut into its batches as evenly as :func:`plan` cuts them, the groups one after
    another.  How many batches a group has depends on the device that planned it (its memory, its processes), so
    any count is allowed; which replicas go together is not."""
    groups: dict[tuple[int, int], list] = {}
    for n, L, d, pe, r in shard_tasks(cfg):
        groups.setdefault((n, L), []).append((d, pe, r))
    count: dict[tuple[int, int], int] = {}
    for b in batches:
        count[(b.n, b.L)] = count.get((b.n, b.L), 0) + 1
    expected = []
    for key, tasks in groups.items():
        nb = count.get(key, 0)
        size = math.ceil(len(tasks) / nb) if nb else 0
        if not nb or math.ceil(len(tasks) / size) != nb:
            where = f"the {len(tasks)} replicas of N = {key[0] ** 2}, L = {key[1]}"
            return f"cuts {where} into {nb} batch(es), which no packing of this config does (re-packed by hand?)"
        expected += [(key, tasks[k * size : (k + 1) * size]) for k in range(nb)]
    for b, (key, tasks) in zip(batches, expected, strict=True):
        if (b.n, b.L) != key or list(zip(b.d, b.Pe, b.replica, strict=True)) != tasks:
            return f"packs batch {b.id} with other replicas than a packing of this config does (re-packed by hand?)"
    return ""


def plan_document(cfg: Sweep, batches: list[BatchSpec]) -> dict:
    return {"format": PLAN_FORMAT, "config_hash": cfg.config_hash, "batches": [b.to_dict() for b in batches]}


def stored_plan(path: Path, cfg: Sweep) -> list[BatchSpec] | None:
    """The plan a previous run of this config stored (so a resume packs exactly as it did), else None."""
    batches, _ = read_plan(path, cfg)
    return batches


def read_plan(path: Path, cfg: Sweep) -> tuple[list[BatchSpec] | None, str]:
    """(the stored plan, '') or (None, why it cannot be used: a predicate for "plan.json").

    The plan must be this config's packing of exactly this RESULTS_DIR's tasks, every batch the box
    of its N and every replica the seed its task hashes to (``config.task_seed``): a plan is what every
    batch's manifest, and so every check of its files, is made from."""
    try:
        doc = load_json(path)
    except FileNotFoundError:
        return None, "is missing"
    except FileRefused as e:  # a FIFO, a device, a symbolic link loop, too large or too deep, not JSON
        return None, str(e)
    except OSError as e:
        return None, f"is unreadable ({e.strerror or type(e).__name__})"
    try:
        if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
            return None, f"is of another format ({doc.get('format') if isinstance(doc, dict) else '?'!r})"
        if doc.get("config_hash") != cfg.config_hash:
            return None, "was planned for another config"
        batches = [BatchSpec.from_dict(b) for b in doc["batches"]]
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
        return None, f"is unreadable ({type(e).__name__})"
    # the stored plan must cover exactly the tasks this config asks for
    want = sorted((n, d, pe, r, L) for n, L, d, pe, r in shard_tasks(cfg))
    have = sorted((b.n, d, pe, r, b.L) for b in batches for d, pe, r in zip(b.d, b.Pe, b.replica, strict=False))
    if [b.id for b in batches] != list(range(len(batches))):
        return None, "does not number its batches 0, 1, …"
    if any(not (len(b.d) == len(b.Pe) == len(b.replica) == len(b.seed)) for b in batches) or want != have:
        return None, "does not hold this config's tasks"
    why = packing_problem(cfg, batches)
    if why:
        return None, why
    for b in batches:
        if b.box != cfg.box(b.n):
            return None, f"gives batch {b.id} the box {b.box[0]}×{b.box[1]}, not its N's"
        for d, pe, r, seed in zip(b.d, b.Pe, b.replica, b.seed, strict=True):
            if seed != config.task_seed(cfg.grid.seed, b.n, d, pe, r):
                return (
                    None,
                    f"gives batch {b.id}'s replica (d = {d:g}, Pe = {pe:g}, #{r}) a seed that is not its task's",
                )
    return batches, ""


def nothing_left(out: Path, batches: list[BatchSpec], finished: set[int]) -> str | None:
    """The one line a dry run of a finished RESULTS_DIR prints (every batch of its plan finished), else None."""
    if not batches or not {b.id for b in batches} <= set(finished):
        return None
    return (
        f"nothing left to run: all {len(batches)} batch(es) of this config are finished in {out} (tables and "
        f"figures written; python -m warp_pf.reports.phase_diagram {out} draws the figures again)"
    )


def describe_plan(cfg: Sweep, batches: list[BatchSpec], res: Resources | None = None, rate_line: str = "") -> str:
    g, pr = cfg.grid, cfg.protocol
    sizes = cfg.sizes
    if g.points is not None:
        lines = [f"grid: points (d, Pe) = {[tuple(p) for p in g.points]}"]
    else:
        lines = [f"grid: d = {list(g.d)}"]
        if g.Pe is not None:
            lines.append(f"      Pe = {list(g.Pe)}")
        for k, v in g.Pe_for_n.items():
            lines.append(f"      Pe for n = {k}: {list(v)}")
    npts = sum(len(cfg.points(n)) for n in sizes)
    sh = cfg.shard
    mine = len({(b.n, d, pe) for b in batches for d, pe in zip(b.d, b.Pe, strict=True)})
    lines += [
        f"      {npts} (N, d, Pe) point{'s' if npts != 1 else ''} × {g.replicas} replicas, N in "
        f"{[n * n for n in sizes]}" + (f"; this is shard {sh[0]}/{sh[1]}: {mine} of the points" if sh else ""),
        f"protocol: {preset_words(pr)}: relax {pr.relax_steps}, "
        + (f"melt {pr.melt_steps} at Pe = {pr.melt_Pe:g} (liquid start), " if pr.melt else "")
        + f"equilibrate {pr.equilibrate_steps}, produce {pr.production_steps} steps (D_r t = "
        f"{cfg.production_drt:.4g} of production), sample every {pr.sample_every} "
        f"({pr.production_steps // pr.sample_every} samples), checkpoint every {pr.checkpoint_every}"
        + (f", {cfg.protocol.field_count} field snapshots" if pr.fields_every else ""),
        f"labels under {rule_set_words(cfg.analysis.rule_set)} (analysis.rule_set); what this run can decide:",
        *(f"  {line}" for line in cfg.foresight.lines),
        *(f"  {line}" for line in thresholds_lines(cfg)),
        f"{len(batches)} batch(es):",
    ]
    device = cfg.run.device
    note = device_note(resolve_device(device) if device == "auto" else device)  # said once, here
    if note:
        lines.insert(0, note)
    costs = res.costs if res else [batch_cost(cfg, b.n, b.box, b.L, b.B, device) for b in batches]
    for b, c in zip(batches, costs, strict=True):
        lines.append(
            f"  batch {b.id:3d}: N = {b.N:4d}, L = {b.L}, box {b.box[0]}×{b.box[1]}, {b.B} replicas; "
            f"{fmt_bytes(c.device)} on the device, host ≤ {fmt_bytes(c.host)}, trajectory ≤ {fmt_bytes(c.trajectory)}"
            + (
                f" ({'structure rows' if cfg.run.keep == 'series' else 'fields'} {fmt_bytes(c.fields)})"
                if c.fields
                else ""
            )
            + f", checkpoint ≤ {fmt_bytes(b.B * state_bytes(b.n, b.box, b.L, itemsize(cfg)))}"
            + f"; {c.site_updates:.3e} cell-site updates"
        )
    total = sum(c.site_updates for c in costs)
    big = sum(c.site_updates for b, c in zip(batches, costs, strict=True) if b.L > 41)
    Ls = sorted({b.L for b in batches})
    lines.append(
        f"cost: {total:.3e} cell-site updates in all (∝ L² per cell and step: "
        + ", ".join(f"L = {L}: {L * L}" for L in Ls)
        + f"); {100 * big / total if total else 0:.0f}% of them spent on L > 41"
    )
    if res is not None:
        dev = max((c.device for c in costs), default=0)
        lines.append(
            f"memory: device ≤ {fmt_bytes(dev)} per batch"
            + (f" ({fmt_bytes(res.device_free[0])} free on {res.device_free[1]})" if res.device_free else "")
            + f"; host ≤ {fmt_bytes(max((c.host for c in costs), default=0))} per batch"
            + (f" × {res.concurrency} at once" if res.concurrency and res.concurrency > 1 else "")
            + (
                f" ({fmt_bytes(res.host_available)} available)"
                if res.host_available is not None and res.concurrency
                else " (not checked: remote workers)"
                if not res.concurrency
                else ""
            )
        )
        lines.append(
            f"disk: ≤ {fmt_bytes(res.disk_need)} still to write (trajectories before compression, plus segments "
            f"and checkpoints of running batches)"
            + (f"; {fmt_bytes(res.disk_free)} free at {res.disk_path}" if res.disk_free is not None else "")
        )
    if res is not None and res.processes > 1:
        at_once = min(res.processes, len(batches))
        how = "the cores available" if cfg.run.processes == "auto" else f"run.processes = {cfg.run.processes}"
        lines.append(
            f"run: {len(batches)} batch(es), {at_once} at once in processes of their own on the CPU ({how}: "
            f"{res.processes}, one thread each; run.processes = 1 runs them one after another, each on every core)"
        )
    if rate_line:
        lines.append(rate_line)
    return "\n".join(lines)
