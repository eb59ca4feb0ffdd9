"""Run one batch: build or resume it, checkpoint it, analyse it, write its files.

Files of batch ``XXX`` in RESULTS_DIR::

    batches/batch_XXX/manifest.json      what the batch is (while it runs)
    batches/batch_XXX/ckpt_{0,1}.npz     two checkpoint generations, each with
    batches/batch_XXX/ckpt_{0,1}.json    its SHA-256 and the SHA-256 of every segment it counts
    batches/batch_XXX/seg_NNNNN.npz      production segments (checkpoint_every steps each)
    trajectories/batch_XXX.h5            H5MD trajectory with the observables and MSD curves (manifest as a
                                         root attribute); positions only with run.keep = "full"
    tables/batch_XXX.json                the replicas' results at full precision + manifest

``tables/batch_XXX.json`` is written last and marks the batch finished; its rows are
what every table of the sweep is built from, so a resumed sweep's tables equal an
uninterrupted one's.  A rerun reuses a file only if its manifest matches the batch;
a checkpoint is used only if its checksum, and those of the segments it counts, match
(a damaged newest generation falls back to the older one, a damaged segment to a
checkpoint that precedes it, or to the start of the batch).  This module is the run loop; its
parts are their own modules: :mod:`warp_pf.checkpoints`, :mod:`warp_pf.segments` (production
segments, per-frame Ψ6), :mod:`warp_pf.labels` (the analysis columns), :mod:`warp_pf.finished`
(checking a finished batch), :mod:`warp_pf.rows` (the row schema), :mod:`warp_pf.results` (the
paths).  Nothing here imports the sweep's CLI or executors.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Generator

import numpy as np

from .analysis.msd import msd_fft
from .checkpoints import Checkpoints
from .config import Sweep
from .files import atomic_save_npz, atomic_write_json
from .finished import finished_rows
from .geometry import Box, triangular_lattice
from .h5md import kept_series, write_h5md
from .identity import (
    TABLE_FORMAT,
    BatchSpec,
    manifest,
    manifest_difference,
    manifest_id,
    provenance,
    table_checksums,
)
from .labels import replica_analysis
from .params import ALPHA, KAPPA, V0, param_table
from .paths import load_json
from .results import BatchFiles, ResultsDir
from .rows import BatchResult
from .segments import BatchDamaged, field_blocks, gather, merge_parts
from .simulator import Simulator
from .turns import drain
from .warp_runtime import resolve_device


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- one batch
def build(cfg: Sweep, spec: BatchSpec, device: str, stream: bool = False):
    box = Box(*spec.box)
    sy = cfg.system
    return Simulator.from_centres(
        triangular_lattice(spec.n, box),
        box,
        list(zip(spec.d, spec.Pe, strict=True)),
        seeds=spec.seed,
        model=cfg.model,
        numerics=cfg.numerics_at(spec.L),
        init_radius=sy.init_radius,
        jitter=sy.jitter,
        device=device,
        force=cfg.force_unstable,
        stream=stream,
    )


def _speeds(sim, Pe: np.ndarray) -> np.ndarray:
    """Each replica's v0 = Pe·D_r·R [δx/δt] at ``Pe`` (B,), as the simulator's parameter table holds it."""
    return param_table(sim.model, sim.numerics, sim.d, Pe)[:, V0]


def _prepare_dir(p: BatchFiles, man: dict, say) -> None:
    """Make the batch directory hold this batch's files only (a stale or partial one is cleared)."""
    bdir = p.bdir
    mpath = p.manifest
    if bdir.exists():
        try:
            found = load_json(mpath, 64 << 20)
            diff = manifest_difference(found, man)
        except FileNotFoundError:
            diff = "no manifest (partly written)"
        except (OSError, ValueError):
            diff = "unreadable manifest"
        if diff:
            say(f"{bdir.relative_to(p.out)} is not this batch's ({diff}): cleared, the batch starts over")
            shutil.rmtree(bdir)
    bdir.mkdir(parents=True, exist_ok=True)
    for tmp in bdir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)  # a write that a kill interrupted
    if not mpath.exists():
        atomic_write_json(mpath, man)


#: steps of the first chunk a CPU process runs (then twice as many each chunk, up to run.chunk)
FIRST_CHUNK = 10


#: seconds a stop on time keeps in hand beyond twice the next chunk and checkpoint (before they are timed, all
#: of it): a --stop-after of no more than this can never run a step
STOP_RESERVE = 5.0


class Deadline:
    """When a run must have stopped (``time.time()`` seconds), and how long stopping takes.

    A batch stops once the time left is less than what the next chunk and a checkpoint are
    expected to take (both measured as it runs, twice over for safety, plus ``reserve``)."""

    def __init__(self, at: float | None, reserve: float = STOP_RESERVE):
        self.at, self.reserve = at, reserve
        self.chunk = self.save = 0.0

    def due(self) -> bool:
        return self.at is not None and time.time() + 2 * (self.chunk + self.save) + self.reserve >= self.at


def run_batch(
    cfg: Sweep, spec: BatchSpec, out, device: str = "auto", progress=None, log=_stderr, deadline: float | None = None
) -> BatchResult:
    """Run (or resume, or just check) one batch; idempotent, safe to call again after any interruption.

    ``progress(step)`` is called with the batch's step after every chunk; ``log(msg)`` gets
    what the batch did that the user should know (reused, damaged files, fallbacks).  With a
    ``deadline`` (``time.time()`` seconds) the batch checkpoints and returns with action
    ``"stopped"`` before it; a rerun resumes it.
    """
    return drain(batch_turns(cfg, spec, out, device, progress, log, deadline))


def batch_turns(
    cfg: Sweep,
    spec: BatchSpec,
    out,
    device: str = "auto",
    progress=None,
    log=_stderr,
    deadline: float | None = None,
    stream: bool = False,
) -> Generator[None, None, BatchResult]:
    """:func:`run_batch` in turns (:mod:`warp_pf.turns`): yields each time it has queued a chunk of
    steps, returns the :class:`BatchResult`.  ``stream``: the batch's simulator runs on a CUDA
    stream of its own, so batches driven in turns overlap on the card."""
    p = ResultsDir(out).batch(spec.id)
    man = manifest(cfg, spec)
    result = BatchResult(spec.id, "computed")

    def say(msg: str) -> None:
        result.messages.append(msg)
        log(f"batch {spec.id}: {msg}")

    rebuilding = False
    if p.table.exists():
        try:
            rows, problem = finished_rows(cfg, p, man)
        except (ValueError, FileNotFoundError) as e:
            say(f"{e}: recomputing the batch")
            p.table.unlink(missing_ok=True)
        else:
            if rows.attrs["checksums"] is None and problem is None:
                say(f"{p.table.name} was written before tables carried checksums: its rows agree with its trajectory")
            if problem is None:
                if p.bdir.exists():
                    _remove_batch_dir(p)  # left over from a kill after it finished
                result.action = "reused"
                return result
            if _complete(p, man, cfg):
                say(f"{problem}; rebuilding it from the batch's segments")
                rebuilding = True
            else:
                result.action = "reused-incomplete"
                result.problem = (
                    f"{problem} (its table is kept; to recompute it, delete {p.table.relative_to(p.out)} and rerun)"
                )
                say(result.problem)
                return result
    clock = Deadline(deadline)
    if clock.due():
        result.action = "not started"
        return result
    for attempt in range(2):
        try:
            if not (yield from _run(cfg, spec, p, man, device, progress, say, clock, stream)):
                result.action = "stopped"
                return result
            break
        except BatchDamaged as e:
            if attempt:
                raise
            say(f"{e}: the batch starts over")
            shutil.rmtree(p.bdir, ignore_errors=True)
    result.action = "rebuilt" if rebuilding else "computed"
    return result


def _complete(p: BatchFiles, man: dict, cfg: Sweep) -> bool:
    """Whether the batch directory holds the record of a final checkpoint (so its outputs can be rebuilt;
    the checkpoint and segments are verified when the batch resumes from it)."""
    total = cfg.protocol.total_steps
    ck = Checkpoints(p, manifest_id(man))
    cands = ck.candidates(lambda m: None) if p.bdir.exists() else []
    return bool(cands) and int(cands[0][1]["step"]) == total


def _run(
    cfg: Sweep, spec: BatchSpec, p: BatchFiles, man: dict, device: str, progress, say, clock: Deadline, stream: bool
) -> Generator[None, None, bool]:
    """Run the batch to its end (True), or until ``clock`` is due (False: checkpointed, resumable);
    yields after queuing each chunk of steps."""

    device = resolve_device(device)
    _prepare_dir(p, man, say)
    mid = manifest_id(man)
    ckpts = Checkpoints(p, mid)
    pr = cfg.protocol
    R = pr.relax_steps
    every, ck, chunk = pr.sample_every, pr.checkpoint_every, cfg.run.chunk
    fe = pr.fields_every or None
    total = pr.total_steps
    sim, segments = ckpts.resume(device, say, stream)
    if sim is None:
        sim, segments = build(cfg, spec, device, stream), []
    report = progress or (lambda step: None)
    report(sim.step)
    t0, step0 = time.perf_counter(), sim.step

    def save() -> None:
        t = time.perf_counter()
        ckpts.save(sim, segments)
        clock.save = time.perf_counter() - t

    def timed(turns):
        # the wall time of a chunk from queuing to done, other batches' turns in between included:
        # how long the next chunk takes here, which is what the deadline needs
        t = time.perf_counter()
        out = yield from turns
        clock.chunk = time.perf_counter() - t
        report(sim.step)
        return out

    # relaxation (Pe = 0), a liquid start's melt (at melt_Pe) and equilibration (motile at the point's Pe),
    # checkpointed on the same grid (and when time is up); each phase's speeds are set from the step alone,
    # so a run resumed mid-melt melts on (a checkpoint stores the point's Pe, not the phase's).
    # On the CPU the first chunks of a process are short (FIRST_CHUNK, doubling up to run.chunk), so its
    # progress speaks within seconds even where one chunk of a large batch takes minutes; a step's result
    # does not depend on the chunk it ran in (run.chunk is a run-only key)
    ends, M = pr.phase_ends, pr.melt
    melt_v0 = _speeds(sim, np.full(sim.B, pr.melt_Pe)) if M else None
    ramp = FIRST_CHUNK if device == "cpu" else chunk
    while sim.step < ends[-1]:
        s = sim.step
        phase_end = next(e for e in ends if s < e)
        target = min(phase_end, (s // ck + 1) * ck)
        if melt_v0 is not None:
            sim.set_speeds(melt_v0 if R <= s < R + M else _speeds(sim, sim.Pe))
        sim.set_motility(s >= R)
        while sim.step < target:
            k = min(chunk, ramp, target - sim.step)
            ramp *= 2
            yield from timed(sim.advancing(k, chunk=k))
            if clock.due() and sim.step < target:
                save()
                say(f"stopped on time at step {sim.step}; rerun to resume")
                return False
        save()
    if melt_v0 is not None:  # quenched: production at the point's own speeds
        sim.set_speeds(_speeds(sim, sim.Pe))
    sim.set_motility(True)

    # production in segments of checkpoint_every steps (shorter where time ran out), each saved before
    # the checkpoint that counts it; samples are taken on the absolute step grid, so a segment cut
    # short changes nothing in the series
    sub = max(every, chunk // every * every)
    while sim.step < total:
        seg = min(ck, total - sim.step)
        parts, done = [], 0
        while done < seg:
            k = min(sub, seg - done)
            parts.append((yield from timed(sim.sampling(k, every, record_fields_every=fe))))
            done += k
            if clock.due() and done < seg:
                break
        seg_arrays = merge_parts(parts, fe, spec.box, cfg)
        digest = atomic_save_npz(p.segment(len(segments)), **seg_arrays)
        segments.append(digest)
        save()
        if clock.due() and sim.step < total:
            say(f"stopped on time at step {sim.step}; rerun to resume")
            return False
    wall = time.perf_counter() - t0
    rate = spec.B * sim.N * sim.L**2 * (sim.step - step0) / wall if sim.step > step0 and wall > 0 else float("nan")

    samples = gather(p, segments, cfg)
    rows, obs, msd, msd_prefix = analyse_batch(cfg, spec, sim, samples)
    for r in rows:
        r["wall_time"] = wall
        r["site_updates_per_s"] = rate
    params = {k: np.array([r[k] for r in rows]) for k in ("d", "Pe", "alpha", "K", "v0", "seed", "replica", "L")}
    params["status"] = np.array([r["status"] for r in rows]).astype(str)
    structure = None
    if cfg.run.keep == "series":  # what the tables, labels and figures are computed from, no more
        if fe:  # the snapshots' per-cell structure rows (made segment by segment) instead of the fields
            structure = samples["structure"]
        fields = None
    else:
        fields = field_blocks(p, segments) if fe else None
    write_h5md(
        p.trajectory,
        spec.box,
        samples,
        params,
        obs,
        cfg.raw,
        fields,
        manifest=man,
        msd=(lags := cfg.lag_times, msd),
        msd_prefix=None if msd_prefix is None else (lags[: len(msd_prefix)], msd_prefix),
        structure=structure,
    )
    # the table records what the batch wrote, read back from its file (so the digest is of the series as
    # stored), beside the manifest: a rerun or a merge trusts a row or a series only if it matches
    sums = table_checksums(rows, kept_series(p.trajectory))
    atomic_write_json(
        p.table,
        {
            "format": TABLE_FORMAT,
            "manifest": man,
            "provenance": provenance(),
            "analysis": cfg.analysis_key,
            "checksums": sums,
            "rows": rows,
        },
        indent=None,
    )
    _remove_batch_dir(p)
    return True


def _remove_batch_dir(p: BatchFiles) -> None:
    shutil.rmtree(p.bdir, ignore_errors=True)
    try:
        p.bdir.parent.rmdir()  # batches/ goes once the last batch is done
    except OSError:
        pass


def analyse_batch(
    cfg: Sweep, spec: BatchSpec, sim, samples: dict
) -> tuple[list[dict], dict, np.ndarray, np.ndarray | None]:
    """Per-replica rows (plain dicts), the observables series, the MSD curves (S, B) from the production
    samples, and with ``protocol.msd_prefix`` the MSD curves of the production's first msd_prefix steps."""

    model, nm = sim.model, sim.numerics
    table = param_table(model, nm, np.asarray(spec.d), np.asarray(spec.Pe))
    alpha, kappa, v0 = table[:, ALPHA], table[:, KAPPA], table[:, V0]
    status, fail_step, border_max = sim.status, sim.fail_step, sim.border_max
    lags = cfg.lag_times
    psi6, defects = samples["psi6"], samples["defects"]
    rows, msd_out = [], np.full((len(lags), spec.B), np.nan)
    n_prefix = cfg.protocol.msd_prefix // cfg.protocol.msd_stride
    prefix = np.full((n_prefix, spec.B), np.nan) if n_prefix else None
    for b in range(spec.B):
        m = msd_fft(samples["msd_position"][:, b])
        msd_out[:, b] = m
        if prefix is not None:
            prefix[:, b] = msd_fft(samples["msd_position"][:n_prefix, b])
        row = {
            "N": spec.N,
            "n": spec.n,
            "L": spec.L,
            "d": float(spec.d[b]),
            "Pe": float(spec.Pe[b]),
            "alpha": float(alpha[b]),
            "K": float(kappa[b]),
            "v0": float(v0[b]),
            "replica": int(spec.replica[b]),
            "seed": int(spec.seed[b]),
            "batch": spec.id,
            "status": str(status[b]),
            "fail_step": int(fail_step[b]),
            "border_max": float(border_max[b]),
        }
        row.update(replica_analysis(cfg, row["status"], row["v0"], psi6[:, b], defects[:, b], m, lags))
        rows.append(row)
    return rows, {"psi6": psi6, "defects": defects}, msd_out, prefix
