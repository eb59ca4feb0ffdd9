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
checkpoint that precedes it, or to the start of the batch).  Nothing here imports the
sweep's CLI or executors.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Generator
from dataclasses import dataclass, field, replace
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from .analysis.msd import d_eff, msd_fft
from .analysis.neighbors import BondOrder
from .analysis.phases import (
    dynamical_label,
    intermittency,
    is_intermittent,
    label_method_a,
    label_method_b,
    pool_psi6,
    replica_psi6_threshold,
    stationarity,
)
from .analysis.structure import STRUCTURE_COLUMNS, eccentricity, local_overlap, shape_index
from .config import ANALYSIS_RULES, Sweep
from .files import atomic_save_npz, atomic_write_json, load_verified_npz, sha256_file
from .geometry import Box, triangular_lattice
from .h5md import h5md_manifest, kept_series, write_h5md
from .identity import (
    BatchSpec,
    TableInvalid,
    check_table,
    manifest,
    manifest_difference,
    manifest_id,
    provenance,
    series_problem,
    table_checksums,
)
from .params import ALPHA, KAPPA, V0, param_table
from .simulator import Simulator, resolve_device
from .turns import drain

TIMING_COLUMNS = ("wall_time", "site_updates_per_s")
# a replica row: what the simulation reported, what the analysis computes from the kept series
# (ANALYSIS_COLUMNS, recomputed by a relabel), and how long it took
SIMULATION_COLUMNS = (
    "N",
    "n",
    "L",
    "d",
    "Pe",
    "alpha",
    "K",
    "v0",
    "replica",
    "seed",
    "batch",
    "status",
    "fail_step",
    "border_max",
)
ANALYSIS_COLUMNS = (
    "D_eff",
    "psi6_mean",
    "psi6_var",
    "psi6_n",
    "psi6_sem",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "intermittent",
    "psi6_first",
    "psi6_second",
    "defects_first",
    "defects_second",
    "stationary",
    "label_dynamical",
    "label_A",
    "label_B",
)
REPLICA_COLUMNS = [*SIMULATION_COLUMNS, *ANALYSIS_COLUMNS, *TIMING_COLUMNS]
FULL_SERIES = ("position", "theta", "area")  # per cell and sample: kept with run.keep = "full" only
# what a production segment holds for every sample (the observables are computed segment by segment,
# so a segment of a series-mode run never holds positions but those the MSD needs)
SAMPLE_SERIES = ("step", "time", "psi6", "defects")
MSD_SERIES = ("msd_step", "msd_position")


@dataclass
class BatchPaths:
    out: Path
    id: int

    @property
    def bdir(self) -> Path:
        return self.out / "batches" / f"batch_{self.id:03d}"

    @property
    def table(self) -> Path:
        return self.out / "tables" / f"batch_{self.id:03d}.json"

    @property
    def trajectory(self) -> Path:
        return self.out / "trajectories" / f"batch_{self.id:03d}.h5"


@dataclass
class BatchResult:
    """What a batch run reports back: its id, what it did, and a problem left for the user (or None)."""

    id: int
    action: str  # "reused", "computed", "rebuilt", "reused-incomplete"
    messages: list[str] = field(default_factory=list)
    problem: str | None = None


class BatchDamaged(Exception):
    """A file of the running batch changed after it was written."""


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- finished batches
def read_table(path: Path, man: dict) -> pd.DataFrame:
    """The replica rows of a finished batch, checked (:func:`warp_pf.identity.check_table`): ``TableInvalid``
    (a ``ValueError``) if unreadable, another batch's, not its plan's replicas or not what was written;
    ``FileNotFoundError`` if there is none.  ``attrs``: the [analysis] settings of its analysis columns
    (``analysis``) and its ``checksums`` (None: written before tables carried them)."""
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as e:
        raise TableInvalid(f"{path.name} is unreadable ({type(e).__name__})") from None
    try:
        check_table(doc, man)
    except TableInvalid as e:
        raise TableInvalid(f"{path.name} {e}") from None
    df = pd.DataFrame(doc["rows"], columns=REPLICA_COLUMNS)
    df.attrs["analysis"] = doc.get("analysis")  # the [analysis] settings its analysis columns were computed with
    df.attrs["checksums"] = doc.get("checksums")
    return df


def trajectory_problem(p: BatchPaths, man: dict, samples: int | None, series: str | None = None) -> str | None:
    """Why the finished batch's trajectory cannot be used, or None if it is this batch's, of the right shape
    and (given ``series``, the digest its table recorded) holds the series the batch wrote."""
    name = p.trajectory.name
    if not p.trajectory.exists():
        return f"trajectory {name} is missing"
    try:
        info = h5md_manifest(p.trajectory)
    except ValueError as e:
        return f"trajectory is damaged: {e}"
    diff = manifest_difference(info["manifest"], man)
    if diff:
        return f"trajectory {name} belongs to another batch ({diff})"
    if info["series_shape"][1:] != [len(man["d"])] or samples is not None and info["series_shape"][0] != samples:
        return f"trajectory {name} has series of shape {info['series_shape']}"
    if series is not None:
        try:
            problem = series_problem(kept_series(p.trajectory), series)
        except ValueError as e:
            return f"trajectory is damaged: {e}"
        if problem:
            return f"trajectory {name}: {problem}"
    return None


def finished_rows(cfg: Sweep, p: BatchPaths, man: dict) -> tuple[pd.DataFrame, str | None]:
    """A finished batch's rows, checked, and what is wrong with its trajectory (None: nothing).

    ``TableInvalid`` when the rows cannot be trusted (:func:`read_table`), ``FileNotFoundError`` without
    a table.  A table that records checksums is checked against them, and its trajectory's kept series
    against theirs.  One written before tables carried checksums is checked against its trajectory
    instead (:func:`legacy_row_problem`) when that can be read; when it cannot, the trajectory's problem
    says so."""
    rows = read_table(p.table, man)
    sums = rows.attrs["checksums"]
    problem = trajectory_problem(p, man, cfg.protocol.samples, sums["series"] if sums else None)
    if sums is None:
        if problem:
            return (
                rows,
                f"{problem}; {p.table.name} was written before tables carried checksums, so its rows are unchecked",
            )
        mismatch = legacy_row_problem(cfg, p, rows)
        if mismatch:
            raise TableInvalid(f"{p.table.name} (written before tables carried checksums) {mismatch}")
    return rows, problem


def legacy_row_problem(cfg: Sweep, p: BatchPaths, rows: pd.DataFrame) -> str | None:
    """How the rows of a table without checksums differ from the trajectory they were computed from
    (None: they agree): the parameters it stores (d, Pe, α, K, v0, seed, replica, L, status) exactly, the
    analysis columns recomputed from its kept series under the table's own [analysis] settings (numbers to
    1e-9 relative — another NumPy may round a fit differently — labels, counts and flags exactly).
    ``fail_step``, ``border_max`` and the timing columns are in no other file and stay unchecked."""
    analysis = rows.attrs.get("analysis")
    if not isinstance(analysis, dict):
        return "has no record of the [analysis] settings its labels were computed with"
    try:
        with h5py.File(p.trajectory, "r") as f:
            par = {k: f["parameters"][k][()] for k in ("d", "Pe", "alpha", "K", "v0", "seed", "replica", "L", "status")}
        psi6, defects, msd = read_series(p)
        # "rules": the version of the analysis rules (config.ANALYSIS_RULES; 1 before it was recorded)
        own = cfg.with_overrides([(f"analysis.{k}", v) for k, v in analysis.items() if k != "rules"])
    except Exception as e:  # an unreadable file or settings this code cannot take: the rows cannot be checked
        return f"cannot be checked against its trajectory ({type(e).__name__}: {e})"
    par["status"] = par["status"].astype(str)
    for k, want in par.items():
        got = rows[k].to_numpy()
        try:
            same = len(got) == len(want) and bool((got.astype(want.dtype) == want).all())
        except (TypeError, ValueError):  # a value of another type than the trajectory's
            same = False
        if not same:
            return f"has {k} values that differ from its trajectory's"
    if analysis.get("rules", 1) != ANALYSIS_RULES:
        # computed under older rules (other columns, other labels): what this code recomputes cannot be
        # compared; the rows are relabelled from the series they were just checked to belong to
        return None
    again = relabel_rows(own, rows, psi6, defects, msd)
    for col in ANALYSIS_COLUMNS:
        if not _same_column(rows[col].to_numpy(), again[col].to_numpy()):
            return f"has {col} values that differ from those its kept series give"
    return None


def _same_column(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        try:
            return np.allclose(a.astype(float), b.astype(float), rtol=1e-9, atol=0.0, equal_nan=True)
        except (TypeError, ValueError):
            return False
    return [str(x) for x in a] == [str(x) for x in b]


# ---------------------------------------------------------------------- checkpoints
class Checkpoints:
    """Two checkpoint generations in a batch directory, written alternately, verified on load."""

    def __init__(self, bdir: Path, mid: str):
        self.bdir, self.mid = bdir, mid
        self.slot = 1  # the next save goes to 1 - slot

    def npz(self, slot: int) -> Path:
        return self.bdir / f"ckpt_{slot}.npz"

    def meta(self, slot: int) -> Path:
        return self.bdir / f"ckpt_{slot}.json"

    def save(self, sim, segments: list[str]) -> None:
        slot = 1 - self.slot
        digest = atomic_save_npz(self.npz(slot), **sim.state_dict())
        atomic_write_json(
            self.meta(slot),
            {"manifest_id": self.mid, "step": sim.step, "sha256": digest, "segments": segments},
        )
        self.slot = slot

    def candidates(self, say) -> list[tuple[int, dict]]:
        """Readable generations of this batch, newest first."""
        out = []
        for slot in (0, 1):
            if not self.meta(slot).exists() and not self.npz(slot).exists():
                continue
            try:
                meta = json.loads(self.meta(slot).read_text())
                ok = meta["manifest_id"] == self.mid and isinstance(meta["segments"], list)
                int(meta["step"])
            except (OSError, ValueError, KeyError, TypeError):
                ok = False
            if ok:
                out.append((slot, meta))
            else:
                say(f"checkpoint generation {slot} has no valid record; not used")
        return sorted(out, key=lambda c: -int(c[1]["step"]))

    def resume(self, device: str, say, stream: bool = False):
        """(simulator, segment digests) from the newest generation that verifies, or (None, [])."""

        cands = self.candidates(say)
        for k, (slot, meta) in enumerate(cands):
            step = int(meta["step"])
            older = "; trying the older one" if k + 1 < len(cands) else ""
            try:
                if sha256_file(self.npz(slot)) != meta["sha256"]:
                    raise ValueError("contents differ from what was written (checksum mismatch)")
                for j, digest in enumerate(meta["segments"]):
                    seg = self.bdir / f"seg_{j:05d}.npz"
                    if not seg.exists():
                        raise ValueError(f"the segment {seg.name} it counts is missing")
                    if sha256_file(seg) != digest:
                        raise ValueError(f"the segment {seg.name} it counts is damaged")
                sim = Simulator.load_checkpoint(self.npz(slot), device=device, stream=stream)
            except FileNotFoundError:
                say(f"checkpoint ckpt_{slot}.npz (step {step}) is missing{older}")
                continue
            except Exception as e:  # any failure to load means this generation is unusable
                say(f"checkpoint ckpt_{slot}.npz (step {step}) is not usable ({e}){older}")
                continue
            if sim.step != step:
                say(f"checkpoint ckpt_{slot}.npz holds step {sim.step}, its record says {step}{older}")
                continue
            self.slot = slot
            say(f"resuming from {'the older ' if k else ''}checkpoint ckpt_{slot}.npz (step {step})")
            return sim, list(meta["segments"])
        if cands:
            say("no usable checkpoint: the batch starts over")
        return None, []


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


def _prepare_dir(p: BatchPaths, man: dict, say) -> None:
    """Make the batch directory hold this batch's files only (a stale or partial one is cleared)."""
    bdir = p.bdir
    mpath = bdir / "manifest.json"
    if bdir.exists():
        try:
            found = json.loads(mpath.read_text())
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
    p = BatchPaths(Path(out), spec.id)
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


def _complete(p: BatchPaths, man: dict, cfg: Sweep) -> bool:
    """Whether the batch directory holds the record of a final checkpoint (so its outputs can be rebuilt;
    the checkpoint and segments are verified when the batch resumes from it)."""
    total = cfg.protocol.total_steps
    ck = Checkpoints(p.bdir, manifest_id(man))
    cands = ck.candidates(lambda m: None) if p.bdir.exists() else []
    return bool(cands) and int(cands[0][1]["step"]) == total


def _run(
    cfg: Sweep, spec: BatchSpec, p: BatchPaths, man: dict, device: str, progress, say, clock: Deadline, stream: bool
) -> Generator[None, None, bool]:
    """Run the batch to its end (True), or until ``clock`` is due (False: checkpointed, resumable);
    yields after queuing each chunk of steps."""

    device = resolve_device(device)
    _prepare_dir(p, man, say)
    mid = manifest_id(man)
    ckpts = Checkpoints(p.bdir, mid)
    pr = cfg.protocol
    R, E = pr.relax_steps, pr.equilibrate_steps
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

    # relaxation (Pe = 0) and equilibration (motile), checkpointed on the same grid (and when time is up)
    while sim.step < R + E:
        s = sim.step
        phase_end = R if s < R else R + E
        target = min(phase_end, (s // ck + 1) * ck)
        sim.set_motility(s >= R)
        while sim.step < target:
            k = min(chunk, target - sim.step)
            yield from timed(sim.advancing(k, chunk=k))
            if clock.due() and sim.step < target:
                save()
                say(f"stopped on time at step {sim.step}; rerun to resume")
                return False
        save()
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
        seg_arrays = _merge(parts, fe, spec.box, cfg)
        digest = atomic_save_npz(p.bdir / f"seg_{len(segments):05d}.npz", **seg_arrays)
        segments.append(digest)
        save()
        if clock.due() and sim.step < total:
            say(f"stopped on time at step {sim.step}; rerun to resume")
            return False
    wall = time.perf_counter() - t0
    rate = spec.B * sim.N * sim.L**2 * (sim.step - step0) / wall if sim.step > step0 and wall > 0 else float("nan")

    samples = _gather(p.bdir, segments, cfg)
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
        fields = _field_blocks(p.bdir, segments) if fe else None
    write_h5md(
        p.trajectory,
        spec.box,
        samples,
        params,
        obs,
        cfg.raw,
        fields,
        manifest=man,
        msd=(lags := lag_times(cfg), msd),
        msd_prefix=None if msd_prefix is None else (lags[: len(msd_prefix)], msd_prefix),
        structure=structure,
    )
    # the table records what the batch wrote, read back from its file (so the digest is of the series as
    # stored), beside the manifest: a rerun or a merge trusts a row or a series only if it matches
    sums = table_checksums(rows, kept_series(p.trajectory))
    atomic_write_json(
        p.table,
        {"manifest": man, "provenance": provenance(), "analysis": cfg.analysis_key, "checksums": sums, "rows": rows},
        indent=None,
    )
    _remove_batch_dir(p)
    return True


def _remove_batch_dir(p: BatchPaths) -> None:
    shutil.rmtree(p.bdir, ignore_errors=True)
    try:
        p.bdir.parent.rmdir()  # batches/ goes once the last batch is done
    except OSError:
        pass


def _merge(parts: list[dict], fe, box: tuple[int, int], cfg: Sweep) -> dict:
    """One production segment from the sub-runs that reported progress.

    |Ψ6|(t) and ⟨|ΔN_nn|⟩(t) are computed here, frame by frame (the same numbers as from the whole
    series), and the positions kept for the MSD are those on the ``msd_every`` grid of absolute steps,
    so a segment does not depend on where a run was cut.  With run.keep = "series" that is all it
    holds of the positions, and field snapshots are reduced to their structure rows right away
    (``structure_step``, ``structure_<name>``): a RESULTS_DIR that travels mid-run carries neither
    full trajectories nor fields."""

    pos = np.concatenate([np.asarray(t["position"]) for t in parts])
    out = {k: np.concatenate([np.asarray(t[k]) for t in parts]) for k in ("step", "time")}
    S, B, N = pos.shape[:3]
    # all replicas' frames in one call (same box and N): the frames are independent, and many of them
    # let BondOrder spread the work over processes
    bo = BondOrder(box).compute(pos.transpose(1, 0, 2, 3).reshape(B * S, N, 2))
    out["psi6"] = bo.psi6.reshape(B, S).T.copy()
    out["defects"] = bo.defects.reshape(B, S).T.copy()
    pr = cfg.protocol
    keep = (out["step"] - pr.production_start) % pr.msd_stride == 0
    out["msd_step"] = out["step"][keep].astype(np.int64)
    out["msd_position"] = pos[keep]
    series = cfg.run.keep == "series"
    if not series:
        out["position"] = pos
        for k in ("theta", "area"):
            out[k] = np.concatenate([np.asarray(t[k]) for t in parts])
    if fe:
        snaps = [t for t in parts if "fields" in t and len(t["field_step"])]
        if series:
            rows = structure_rows(
                box,
                {"step": out["step"], "position": pos},
                ((t["field_step"], t["fields"], t["field_offsets"]) for t in snaps),
            )
            for k, v in rows.items():
                out[f"structure_{k}"] = v.astype(np.int64) if k == "step" else v
        elif snaps:
            out["fields"] = np.concatenate([t["fields"] for t in snaps])
            out["field_offsets"] = np.concatenate([t["field_offsets"] for t in snaps])
            out["field_step"] = np.concatenate([t["field_step"] for t in snaps]).astype(np.int64)
        else:
            out["field_step"] = np.zeros(0, np.int64)
    return out


def _load_segment(bdir: Path, k: int, digest: str) -> dict:
    try:
        return load_verified_npz(bdir / f"seg_{k:05d}.npz", digest)
    except ValueError as e:
        raise BatchDamaged(f"production segment {e}") from None


def _gather(bdir: Path, segments: list[str], cfg: Sweep) -> dict:
    """The production series of all segments (verified), without the field snapshots: every sample's
    step, time, |Ψ6|, ⟨|ΔN_nn|⟩ (and positions, angles, areas when kept), the MSD's positions, and
    (series mode) the snapshots' structure rows under ``structure``, all read in one pass."""
    pr = cfg.protocol
    want = {"step": pr.samples, "msd_step": pr.production_steps // pr.msd_stride}
    keys = [*SAMPLE_SERIES, *MSD_SERIES] + (list(FULL_SERIES) if cfg.run.keep == "full" else [])
    parts: dict[str, list] = {k: [] for k in keys}
    rows: dict[str, list] = {k: [] for k in ("step", *STRUCTURE_COLUMNS)}
    for k, digest in enumerate(segments):
        z = _load_segment(bdir, k, digest)
        missing = [key for key in keys if key not in z]
        if missing:  # e.g. written by a version whose segments held positions only
            raise BatchDamaged(f"segment {k} lacks {missing} (an older segment layout)")
        for key in keys:
            parts[key].append(z[key])
        if "structure_step" in z and len(z["structure_step"]):
            for key in rows:
                rows[key].append(z[f"structure_{key}"])
    if not segments:
        raise BatchDamaged("no production segments")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["structure"] = {k: np.concatenate(v) if v else np.zeros((0,)) for k, v in rows.items()}
    for key, n in want.items():
        if len(out[key]) != n:
            raise BatchDamaged(
                f"segments hold {len(out[key])} of the {n} {key.replace('_step', '')} samples of production"
            )
    return out


def _field_blocks(bdir: Path, segments: list[str]):
    for k, digest in enumerate(segments):
        z = _load_segment(bdir, k, digest)
        if "fields" in z and len(z["field_step"]):
            yield z["field_step"], z["fields"], z["field_offsets"]


def replica_analysis(cfg: Sweep, status: str, v0: float, psi6, defects, msd, lags) -> dict:
    """The analysis columns of one replica from its |Ψ6|(t), ⟨|ΔN_nn|⟩(t) and MSD curve (docs/model.md §5).

    Its own method-A label compares its SE(|Ψ6|) with the point's threshold scaled for one replica's
    samples (:func:`warp_pf.analysis.phases.replica_psi6_threshold`); ``stationary`` and the half means
    say whether its production changed phase between the halves (:func:`warp_pf.analysis.phases.stationarity`).
    A replica that is not healthy (``status`` ≠ 'ok') gets NaN numbers and its status as labels.
    """

    an, th = cfg.analysis, cfg.thresholds
    Dr, dt = cfg.model.Dr, cfg.numerics.dt
    sample_dt = cfg.protocol.sample_every * dt
    psi6, defects = np.asarray(psi6, np.float64), np.asarray(defects, np.float64)
    nan = float("nan")
    if status != "ok":
        out = dict.fromkeys(ANALYSIS_COLUMNS, nan)
        out.update(psi6_n=0, n_jumps=-1, intermittent=False, stationary=False)
        out["label_dynamical"] = out["label_A"] = out["label_B"] = status
        return out
    S = psi6.size
    de = d_eff(np.asarray(msd, np.float64), np.asarray(lags, np.float64), float(v0), Dr, an.deff_window)
    inter = intermittency(defects, sample_dt, Dr, th.defects, th.min_duration)
    st = pool_psi6([S], [float(psi6.mean())], [float(psi6.var())])
    halves = stationarity(psi6, defects, th)
    out = {
        "D_eff": float(de.value),
        "psi6_mean": float(psi6.mean()),
        "psi6_var": float(psi6.var()),
        "psi6_n": S,
        "psi6_sem": st.sem,
        "defects_mean": float(defects.mean()),
        "n_jumps": int(inter.n_jumps),
        "fraction_liquid": float(inter.fraction_liquid),
        "intermittent": is_intermittent(inter.n_jumps, inter.fraction_liquid, th),
        "psi6_first": halves.psi6.first,
        "psi6_second": halves.psi6.second,
        "defects_first": halves.defects.first,
        "defects_second": halves.defects.second,
        "stationary": halves.stationary,
    }
    out["label_dynamical"] = dynamical_label(out["D_eff"], th)
    one = replace(th, psi6_sem=replica_psi6_threshold(th, cfg.grid.replicas))
    out["label_A"] = label_method_a(out["D_eff"], out["psi6_sem"], one)
    out["label_B"] = label_method_b(out["D_eff"], out["n_jumps"], th, out["fraction_liquid"])
    return out


def lag_times(cfg: Sweep) -> np.ndarray:
    """The MSD's lag times [δt]: one per ``msd_every`` steps of production (:attr:`Sweep.lag_times`)."""
    return cfg.lag_times


def analyse_batch(
    cfg: Sweep, spec: BatchSpec, sim, samples: dict
) -> tuple[list[dict], dict, np.ndarray, np.ndarray | None]:
    """Per-replica rows (plain dicts), the observables series, the MSD curves (S, B) from the production
    samples, and with ``protocol.msd_prefix`` the MSD curves of the production's first msd_prefix steps."""

    model, nm = sim.model, sim.numerics
    table = param_table(model, nm, np.asarray(spec.d), np.asarray(spec.Pe))
    alpha, kappa, v0 = table[:, ALPHA], table[:, KAPPA], table[:, V0]
    status, fail_step, border_max = sim.status, sim.fail_step, sim.border_max
    lags = lag_times(cfg)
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


def structure_rows(box: tuple[int, int], samples: dict, blocks) -> dict:
    """Per-snapshot, per-cell structure of a batch from its field snapshots: neighbour count ``n_nn`` and
    mean neighbour distance ``d_nn`` (Voronoi bonds of the centres), local overlap ``chi``, area ``area``
    of the φ = 1 contour, shape index ``q`` and eccentricity ``ecc`` (docs/model.md §5), each (F, B, N),
    with ``step`` (F,): what ``run.keep = "series"`` keeps of the fields."""

    out: dict[str, list] = {k: [] for k in ("step", *STRUCTURE_COLUMNS)}
    for step, value, offsets in blocks:
        idx = np.searchsorted(samples["step"], step)
        for k in range(len(step)):
            B, N = value.shape[1], value.shape[2]
            frame = {c: np.full((B, N), np.nan, np.float32) for c in STRUCTURE_COLUMNS}
            for b in range(B):
                bo = BondOrder(box, workers=1).compute(samples["position"][idx[k], b][None])
                frame["n_nn"][b], frame["d_nn"][b] = bo.n_nn[0], bo.d_nn[0]
                frame["chi"][b] = local_overlap(value[k, b], offsets[k, b], box)
                for n in range(N):
                    sh = shape_index(value[k, b, n])
                    frame["area"][b, n] = sh.area if sh.closed else np.nan
                    frame["q"][b, n] = sh.shape_index
                    frame["ecc"][b, n] = eccentricity(value[k, b, n])
            out["step"].append(int(step[k]))
            for c in STRUCTURE_COLUMNS:
                out[c].append(frame[c])
    return {k: np.asarray(v) for k, v in out.items()}


def read_series(p: BatchPaths, man: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(psi6 (S, B), defects (S, B), msd (S, B)) a finished batch kept; ``ValueError`` if they are missing,
    damaged or (given ``man``) another batch's."""
    if man is not None:
        problem = trajectory_problem(p, man, None)
        if problem:
            raise ValueError(problem)
    names = ("observables/psi6/value", "observables/defects/value", "observables/msd/value")
    psi6, defects, msd = _read_kept(p, names, "series")
    return psi6, defects, msd


def read_msd_prefix(p: BatchPaths) -> np.ndarray:
    """The MSD curves (S', B) of the first ``protocol.msd_prefix`` production steps a finished batch kept;
    ``ValueError`` if they are missing (a run with msd_prefix = 0) or unreadable."""
    return _read_kept(p, ("observables/msd_prefix/value",), "prefix MSD curves")[0]


def _read_kept(p: BatchPaths, names, what: str) -> list[np.ndarray]:
    try:
        with h5py.File(p.trajectory, "r") as f:
            return [f[n][()] for n in names]
    except Exception as e:  # h5py raises OSError/KeyError/RuntimeError for damaged files
        raise ValueError(f"the {what} of batch {p.id} are unreadable ({type(e).__name__}: {e})") from None


def relabel_rows(cfg: Sweep, rows: pd.DataFrame, psi6, defects, msd) -> pd.DataFrame:
    """The replica rows of one batch with their analysis columns recomputed from the kept series under
    this config's [analysis] settings (the simulation columns unchanged)."""
    lags = lag_times(cfg)
    out = rows.copy()
    new = [
        replica_analysis(cfg, str(r["status"]), float(r["v0"]), psi6[:, b], defects[:, b], msd[:, b], lags)
        for b, (_, r) in enumerate(rows.iterrows())
    ]
    for col in ANALYSIS_COLUMNS:
        out[col] = pd.Series([x[col] for x in new], index=out.index, dtype=object).infer_objects()
    return out
