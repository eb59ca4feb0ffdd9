"""Ensemble runner: ``python -m warp_pf.sweep grid.toml [--dry-run] [--set k=v] [--device D] [--out DIR]``.

One TOML file describes a sweep over the (d, Pe) grid with replicas (schema in
:mod:`warp_pf.config` and docs/configuration.md).  The flow, one module per step:

    config  (validate grid.toml)  →  plan  (pack batches; identity, resources, cost_model)
        →  batch  (run one batch, write its files; executors decide where)
        →  tables  (replicas.csv, points.csv)  →  this CLI (lock, output directory, exit code)

Exit codes: 0 all done; 2 refused (bad input, resources, a RESULTS_DIR in use or holding
other results) before anything is written; 3 the sweep ran to the end and wrote everything
it computed, but some points have no healthy replica or some trajectory is missing or
damaged (listed on stderr); 4 stopped on time by ``--stop-after`` (checkpointed; rerun to resume);
1 an I/O error stopped it (rerun to resume); 130 interrupted.
"""

from __future__ import annotations

import signal
import sys


def _terminated_early(signum, frame):
    print("terminated (SIGTERM) before anything was written", file=sys.stderr)
    raise SystemExit(143)


if __name__ == "__main__":  # python -m warp_pf.sweep: SIGTERM during the imports below gets its message too
    signal.signal(signal.SIGTERM, _terminated_early)
# (the imports below follow that handler on purpose: pyproject's per-file E402 exception)

import argparse
import fcntl
import json
import os
import platform
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from . import config as C
from ._version import add_version
from .batch import STOP_RESERVE
from .config import Sweep
from .cost_model import rate_model, shard_table, shards_for, time_estimate
from .describe import columns_markdown, config_markdown
from .executors import make_executor
from .files import atomic_write_json
from .finished import read_table
from .h5md import h5md_manifest
from .identity import BatchSpec, code_version, manifest, provenance
from .params import ConfigError
from .plan import check_shard, describe_plan, plan, plan_document, read_plan, stored_plan
from .reports.figures import draw_phase_diagram
from .resources import check_resources, existing_ancestor
from .results import RESULTS_DIR_PATHS, ResultsDir, first_foreign
from .rows import TIMING_COLUMNS, BatchResult  # noqa: F401  (TIMING_COLUMNS: public)
from .tables import finish
from .warp_runtime import resolve_device

EXIT_OK, EXIT_ERROR, EXIT_REFUSED, EXIT_INCOMPLETE, EXIT_STOPPED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


# ---------------------------------------------------------------------- lock
class ResultsLock:
    """An exclusive lock on a RESULTS_DIR: ``flock`` on ``RESULTS_DIR/.lock``, which names its holder.

    The lock goes with the process (also on SIGKILL); the file stays and names the last holder.
    """

    def __init__(self, out: Path, fd: int):
        self.out, self.fd = out, fd

    @classmethod
    def acquire(cls, out: Path, argv: list[str] | None = None) -> ResultsLock:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"run.output = {str(out)!r}: cannot create it ({e.strerror or e})") from None
        return cls.take(
            out,
            out / ".lock",
            lambda holder: (
                f"{out} is in use by another sweep ({holder}); wait for it to finish, or use another run.output"
            ),
            argv,
        )

    @classmethod
    def take(cls, out: Path, path: Path, busy, argv: list[str] | None = None) -> ResultsLock:
        """The lock of ``out`` held on the file ``path`` (created if need be); a ConfigError with
        ``busy(holder)`` when another process holds it."""
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as e:
            raise ConfigError(f"{path}: cannot create the lock file ({e.strerror or e})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise ConfigError(busy(holder)) from None
        info = {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S %z"),
            "command": " ".join(argv if argv is not None else sys.argv),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        os.fsync(fd)
        return cls(out, fd)

    def release(self) -> None:
        if self.fd >= 0:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def _read_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode())
        return f"host {info['host']}, pid {info['pid']}, started {info['started']}: {info['command']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "holder unknown"


# ---------------------------------------------------------------------- output directory
def check_output_path(out: Path, contents: bool = True) -> None:
    """Refuse an output path that cannot be a RESULTS_DIR (writes nothing).

    With ``contents``, an existing directory must be empty or a sweep's own: proven by its ``.lock`` (the first
    thing a sweep writes there, never removed), a ``config.json`` that is a warp_pf config or a batch's directory
    or table (what :func:`warp_pf.batch.run_batch` writes first and last), and holding nothing but what warp_pf
    writes there (:data:`warp_pf.results.RESULTS_DIR_PATHS`); otherwise the first foreign entry is named."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"run.output = {str(out)!r} is a file, not a directory")
    anc = existing_ancestor(out)
    if not anc.is_dir():
        raise ConfigError(f"run.output = {str(out)!r}: {anc} is a file, so the directory cannot be created")
    if contents and out.is_dir():  # before the probe below: nothing is written into a directory that is not ours
        try:
            ours = ResultsDir(out).written_by_sweep()
            foreign = first_foreign(out, lambda rel: ours and RESULTS_DIR_PATHS.fullmatch(rel) is not None)
        except OSError as e:
            raise ConfigError(f"run.output = {str(out)!r}: cannot read it ({e.strerror or e})") from None
        if foreign is not None:
            why = "which a sweep does not write"
            if not ours:
                why = "and is not a warp_pf RESULTS_DIR (no .lock, config, batch)"
            raise ConfigError(
                f"run.output = {str(out)!r} holds {foreign}, {why}; the sweep never runs among files it did not "
                "write: move them away, or choose a new or empty directory"
            )
    try:  # os.access is not enough (root, read-only mounts, /proc): try it
        fd, probe = tempfile.mkstemp(dir=anc, prefix=".warp_pf-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ConfigError(f"run.output = {str(out)!r}: cannot write in {anc} ({e.strerror or e})") from None


def scan_results(out: Path, cfg: Sweep) -> tuple[list[str], set[int]]:
    """(what in ``out`` belongs to another config or code version, ids of batches whose table is this config's).

    Reads only; unreadable files are left to the batches, which recompute them.
    """
    h, v = cfg.config_hash, code_version()
    foreign: list[str] = []
    mine: set[int] = set()

    def check(where: str, man) -> bool:
        if not isinstance(man, dict):
            return False
        if man.get("config_hash") != h:
            foreign.append(f"{where} (config {man.get('config_hash')}, this one is {h})")
        elif man.get("shard", "") != cfg.run.shard:
            foreign.append(
                f"{where} (shard {man.get('shard') or 'none: the whole sweep'}, this one is "
                f"{cfg.run.shard or 'none: the whole sweep'})"
            )
        elif man.get("code_version") != v:
            foreign.append(f"{where} (computed by warp_pf {man.get('code_version')}, this is {v})")
        else:
            return True
        return False

    rel = lambda p: str(p.relative_to(out))  # noqa: E731
    rd = ResultsDir(out)
    for f in rd.table_files():
        try:
            man = json.loads(f.read_text())["manifest"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if check(rel(f), man):
            mine.add(int(man["batch"]))
    for f in rd.legacy_table_files():
        foreign.append(f"{rel(f)} (written by an older warp_pf, without a manifest)")
    for f in rd.running_manifests():
        try:
            check(rel(f.parent), json.loads(f.read_text()))
        except (OSError, ValueError):
            continue
    for f in rd.trajectory_files():
        try:
            check(rel(f), h5md_manifest(f)["manifest"])
        except ValueError as e:
            if "no manifest" in str(e):
                foreign.append(f"{rel(f)} (written by an older warp_pf, without a manifest)")
    return foreign, mine


def _aside(out: Path) -> Path:
    base = out.with_name(out.name + time.strftime(".old-%Y%m%d-%H%M%S"))
    aside, k = base, 1
    while aside.exists():
        aside, k = base.with_name(f"{base.name}.{k}"), k + 1
    return aside


def results_dir_problems(out: Path, cfg: Sweep) -> list[str]:
    """Why ``out`` holds results this config must not resume (another config, shard or code version)."""
    problems = []
    stored = out / "config.json"
    if stored.exists():
        try:
            old = json.loads(stored.read_text())
            a, b = C.physics_key(old), cfg.physics_key
        except (OSError, ValueError, TypeError, AttributeError, KeyError) as e:
            problems.append(
                f"an unreadable config.json ({type(e).__name__}); delete it to have the batches' manifests "
                "checked instead"
            )
        else:
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            if diff:
                shown = ", ".join(f"{k}: {_shown(a, k)} → {_shown(b, k)}" for k in diff[:6])
                problems.append(f"a run with a different config ({shown}{' …' if len(diff) > 6 else ''})")
    foreign, _ = scan_results(out, cfg)
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        problems.append("results of another config or code version: " + "; ".join(foreign[:3]) + more)
    return problems


def _shown(key: dict, k: str) -> str:
    """A config value as a diff shows it: keys at their default are left out of the physics key, so
    those are shown at the schema's default value."""
    if k in key:
        return repr(key[k])
    sec, _, name = k.partition(".")
    spec = C.SCHEMA.get(sec, {}).get(name)
    return f"{spec[1]!r} (default)" if spec is not None else "not set"


def lock_holder(out: Path) -> str | None:
    """Who holds the lock of ``out`` now (None: nobody), without taking it or writing anything."""
    try:
        fd = os.open(out / ".lock", os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_holder(fd)
    finally:
        os.close(fd)  # also releases the shared lock just taken
    return None


def check_results_dir(out: Path, cfg: Sweep, new_run: bool = False) -> None:
    """What the run would refuse about ``out``, checked without writing (the dry run's check)."""
    holder = lock_holder(out) if out.is_dir() else None
    if holder:
        raise ConfigError(
            f"{out} is in use by another sweep ({holder}); wait for it to finish, or use another run.output"
        )
    problems = results_dir_problems(out, cfg) if out.is_dir() else []
    if problems and not new_run:
        raise ConfigError(
            f"{out} holds {' and '.join(problems)}; use another run.output, or --new-run to move the old results aside"
        )


def prepare_results_dir(out: Path, cfg: Sweep, new_run: bool, lock: ResultsLock, argv=None) -> ResultsLock:
    """Under the lock: refuse (or with ``new_run`` move aside) a RESULTS_DIR holding other results."""
    problems = results_dir_problems(out, cfg)
    if problems:
        if not new_run:
            raise ConfigError(
                f"{out} holds {' and '.join(problems)}; use another run.output, or --new-run to move the old "
                "results aside"
            )
        aside = _aside(out)
        out.rename(aside)  # still holding the lock, now on aside/.lock
        new = ResultsLock.acquire(out, argv)
        lock.release()
        print(f"moved the previous run to {aside}", file=sys.stderr)
        return new
    for tmp in ResultsDir(out).temporary_files():
        tmp.unlink(missing_ok=True)  # writes a kill interrupted
    return lock


# ---------------------------------------------------------------------- driver
def run_device(cfg: Sweep) -> str:
    """The device the sweep runs on, checked to exist here."""

    want = cfg.run.device
    try:
        device = resolve_device("cuda:0" if want == "cuda" else want)
    except ConfigError as e:
        raise ConfigError(f"run.{e}" if str(e).startswith("device") else str(e)) from None
    if device.startswith("cuda"):
        import warp as wp

        count = wp.get_cuda_device_count()
        if int(device.split(":")[1]) >= count:
            raise ConfigError(
                f"run.device = {want!r}: this machine has {count} CUDA device(s), cuda:0 … cuda:{count - 1}"
            )
    return device


def versions(device: str) -> dict:
    import warp as wp

    try:
        name = wp.get_device(device).name
    except (RuntimeError, ValueError):  # a SLURM login node plans for GPUs it does not have
        name = None
    return {
        **provenance(),
        "numpy": np.__version__,
        "pandas": pd.__version__,
        "python": platform.python_version(),
        "device": device,
        "device_name": name,
        "host": platform.node(),
    }


def run_sweep(
    cfg: Sweep,
    device: str,
    batches: list[BatchSpec],
    new_run: bool = False,
    executor=None,
    argv=None,
    deadline: float | None = None,
) -> int:
    """Everything after validation: executor, lock, output directory, batches, tables, exit code.

    The executor connects (or starts its cluster) before the lock is taken, so an unreachable
    scheduler is refused without anything written.
    """
    out = Path(cfg.run.output)
    # planning took the time (a batch's Deadline would be due before its first step): nothing is written
    if deadline is not None and deadline - time.time() <= STOP_RESERVE:
        print(
            f"error: --stop-after: {max(0.0, deadline - time.time()):.1f} s are left after planning, less than the "
            f"{STOP_RESERVE:g} s a stop keeps for its checkpoint: no batch could start; nothing was written",
            file=sys.stderr,
        )
        return EXIT_REFUSED
    if executor is None:
        executor = make_executor(cfg, device, batches)
    try:
        executor.open()
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    try:
        try:
            lock = ResultsLock.acquire(out, argv)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_REFUSED
        try:
            return _run_locked(cfg, device, batches, new_run, executor, lock, argv, deadline)
        finally:
            lock.release()
    finally:
        executor.close()


def _run_locked(cfg, device, batches, new_run, executor, lock, argv, deadline=None) -> int:
    out = Path(cfg.run.output)
    try:
        lock = prepare_results_dir(out, cfg, new_run, lock, argv)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    try:
        stored, why = read_plan(out / "plan.json", cfg)
        if stored is None and (out / "plan.json").exists():
            print(f"plan.json {why}: packing the batches again (tables that match a batch are kept)", file=sys.stderr)
        if stored is not None and [b.to_dict() for b in stored] != [b.to_dict() for b in batches]:
            print("using the plan stored in RESULTS_DIR (the packing of its first run)", file=sys.stderr)
            batches = stored
        _, finished = scan_results(out, cfg)
        res = check_resources(cfg, batches, device, out, finished, stored=stored is not None)
    except ConfigError as e:
        lock.release()
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    try:
        atomic_write_json(out / "config.json", cfg.raw)
        atomic_write_json(out / "versions.json", versions(device))
        atomic_write_json(out / "plan.json", plan_document(cfg, batches))
        print(describe_plan(cfg, batches, res, time_estimate(cfg, batches, device, calibrate=False)), file=sys.stderr)
        results = executor.run(cfg, batches, out, device, deadline)
        relabel_problems: list[str] = []
        points = finish(cfg, out, batches, relabel_problems)
        if cfg.analysis.figure and len(points):
            draw_phase_diagram(points, out / "figures", sweep=cfg)
        results = [*results, *(BatchResult(-1, "relabel", problem=p) for p in relabel_problems)]
    except KeyboardInterrupt as e:
        term = isinstance(e, Terminated)
        print(
            f"{'terminated (SIGTERM)' if term else 'interrupted'}: finished batches and the last checkpoints are "
            "kept; rerun the same command to resume",
            file=sys.stderr,
        )
        return EXIT_TERMINATED if term else EXIT_INTERRUPTED
    except OSError as e:
        print(
            f"error: {e}\nfinished batches and the last checkpoints are kept; rerun the same command to resume",
            file=sys.stderr,
        )
        return EXIT_ERROR
    finally:
        lock.release()
    stopped = [r.id for r in results if r.action in ("stopped", "not started")]
    if stopped:
        done = len(batches) - len(stopped)
        print(
            f"stopped on time (--stop-after): {done} of {len(batches)} batch(es) finished, tables written for "
            f"them; batches {stopped} are checkpointed or not started — rerun the same command (here or on a "
            f"copy of {out}) to resume",
            file=sys.stderr,
        )
        return EXIT_STOPPED
    return report(cfg, out, batches, results, points)


def report(cfg: Sweep, out: Path, batches: list[BatchSpec], results: list[BatchResult], points: pd.DataFrame) -> int:
    """Print the summary; the exit code says whether everything asked for was computed."""
    rows = pd.read_csv(out / "replicas.csv")
    for _, r in rows[rows["status"] != "ok"].iterrows():
        print(
            f"replica N={r['N']} d={r['d']:g} Pe={r['Pe']:g} #{r['replica']}: {r['status']} at step {r['fail_step']}",
            file=sys.stderr,
        )
    cols = ["N", "d", "Pe", "L", "D_eff", "psi6_mean", "psi6_sem", "label_dynamical", "label_A", "label_B"]
    if len(points):
        print(points[cols].to_string(index=False))
    print(
        f"results in {out}/ (points.csv, replicas.csv, batches.csv, trajectories/"
        + (", figures/)" if cfg.analysis.figure else ")")
    )
    missing = []
    for b in batches:
        try:
            read_table(ResultsDir(out).batch(b.id).table, manifest(cfg, b))
        except (ValueError, FileNotFoundError):
            missing.append(b.id)
    failed = points[points["n_ok"] == 0] if len(points) else points
    problems = [r.problem for r in results if r.problem]
    if missing:
        print(f"incomplete: batches {missing} have no results", file=sys.stderr)
    for _, r in failed.iterrows():
        print(f"failed point: N={r['N']} d={r['d']:g} Pe={r['Pe']:g}: no healthy replica", file=sys.stderr)
    for p in problems:
        print(f"incomplete: {p}", file=sys.stderr)
    if missing or len(failed) or problems:
        print(
            f"exit {EXIT_INCOMPLETE}: everything computed is written, but "
            + ", ".join(
                s
                for s in (
                    f"{len(failed)} point(s) failed" if len(failed) else "",
                    f"{len(problems)} trajectory file(s) need attention" if problems else "",
                    f"{len(missing)} batch(es) have no results" if missing else "",
                )
                if s
            ),
            file=sys.stderr,
        )
        return EXIT_INCOMPLETE
    return EXIT_OK


HELP = f"""Run a sweep of the (d, Pe) grid described by a grid.toml (every key: docs/configuration.md).

The flow: config (validate) -> plan (batches, resource checks) -> batches (run, checkpoint, write) ->
tables (replicas.csv, points.csv, figures).  A sweep can be cut into shards (--shard I/K), each a
complete RESULTS_DIR, merged with python -m warp_pf.merge; --stop-after makes a run fit a time slot.

exit codes: {EXIT_OK} all done; {EXIT_REFUSED} refused before anything was written (bad input, resources, a
RESULTS_DIR in use or holding other results); {EXIT_INCOMPLETE} ran to the end but some point has no
healthy replica or some trajectory needs attention (listed); {EXIT_STOPPED} stopped on time by
--stop-after (checkpointed: rerun to resume); {EXIT_ERROR} an I/O error (rerun to resume);
{EXIT_INTERRUPTED} interrupted by Ctrl-C, {EXIT_TERMINATED} by SIGTERM (both keep everything finished)."""


def _terminated(signum, frame):
    raise Terminated


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``timeout`` and SLURM send): handled like Ctrl-C."""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.sweep", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("config", nargs="?", help="grid.toml")
    add_version(p)
    p.add_argument(
        "--describe-config",
        action="store_true",
        help="print the reference of every grid.toml key (default, allowed values, meaning) and exit",
    )
    p.add_argument(
        "--describe-columns",
        action="store_true",
        help="print what every column of replicas.csv, points.csv and batches.csv means (unit, how computed)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="print the expanded plan, its memory, disk and time, and exit"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key, e.g. protocol.production_steps=1e5 (repeatable)",
    )
    p.add_argument("--device", help="override run.device (auto, cpu, cuda, cuda:N)")
    p.add_argument("--out", help="override run.output")
    p.add_argument("--new-run", action="store_true", help="move an existing run with another config aside")
    p.add_argument(
        "--stop-after",
        type=float,
        metavar="SECONDS",
        help=f"checkpoint and exit (code {EXIT_STOPPED}) before SECONDS have passed; rerun to resume",
    )
    p.add_argument(
        "--shard",
        metavar="I/K",
        help="run only shard I of K (0 <= I < K): whole points, balanced by cost; merge with python -m warp_pf.merge",
    )
    sizing = p.add_mutually_exclusive_group()
    sizing.add_argument("--shards", type=int, metavar="K", help="with --dry-run: each of K shards' updates and time")
    sizing.add_argument(
        "--shard-seconds",
        type=float,
        metavar="S",
        help="with --dry-run: the smallest shard count whose shards each fit S seconds",
    )
    p.add_argument(
        "--for-device",
        metavar="NAME",
        help="with --dry-run: estimate times at the measured rate of this GPU (e.g. H100) instead of this device",
    )
    a = p.parse_args(argv)
    if a.describe_config or a.describe_columns:
        print(config_markdown() if a.describe_config else columns_markdown(), end="")
        return 0
    if a.config is None:
        print("error: give a grid.toml (python -m warp_pf.sweep grid.toml; --help for the options)", file=sys.stderr)
        return EXIT_REFUSED
    if not a.dry_run and any(v is not None for v in (a.shards, a.shard_seconds, a.for_device)):
        print("error: --shards, --shard-seconds and --for-device plan only: add --dry-run", file=sys.stderr)
        return EXIT_REFUSED
    if a.for_device is not None and not a.for_device.strip():
        print("error: --for-device is empty; give the GPU to estimate for (e.g. H100)", file=sys.stderr)
        return EXIT_REFUSED
    if a.shards is not None and not 1 <= a.shards <= 100_000:
        print(f"error: --shards = {a.shards}: allowed [1, 100000]", file=sys.stderr)
        return EXIT_REFUSED
    if a.shard_seconds is not None and not 0 < a.shard_seconds < 1e9:
        print(f"error: --shard-seconds = {a.shard_seconds:g}: allowed (0, 1e9) seconds", file=sys.stderr)
        return EXIT_REFUSED
    if a.stop_after is not None and not STOP_RESERVE < a.stop_after < 1e9:
        print(
            f"error: --stop-after = {a.stop_after:g}: leaves no time to compute (a stop keeps {STOP_RESERVE:g} s for "
            f"its checkpoint); allowed ({STOP_RESERVE:g}, 1e9) seconds",
            file=sys.stderr,
        )
        return EXIT_REFUSED
    # --stop-after counts from here: after Python's start-up and the imports (about a second)
    deadline = None if a.stop_after is None else time.time() + a.stop_after
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _main(a, argv, deadline)
    except Terminated:  # before the sweep's own handler was reached (planning)
        print("terminated (SIGTERM) before anything was written", file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, previous)


def _main(a, argv, deadline) -> int:
    try:
        overrides = [C.parse_override(s) for s in a.set]
        if a.device is not None:
            overrides.append(("run.device", a.device))
        if a.out is not None:
            overrides.append(("run.output", a.out))
        if a.shard is not None:
            overrides.append(("run.shard", a.shard))
        if a.dry_run and a.for_device:  # planned as that GPU packs it: no CPU worker processes
            overrides.append(("run.processes", 1))
        cfg = C.resolve(C.load_toml(a.config), overrides)
        check_shard(cfg)
        device = run_device(cfg)
        out = Path(cfg.run.output)
        check_output_path(out)
        if a.dry_run:
            check_results_dir(out, cfg, a.new_run)
        batches = plan(cfg, device)
        finished = scan_results(out, cfg)[1] if out.is_dir() else set()
        if a.dry_run:
            return dry_run(cfg, device, out, batches, finished, a)
        check_resources(cfg, batches, device, out, finished)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    return run_sweep(
        cfg, device, batches, a.new_run, argv=["python -m warp_pf.sweep", *(argv or sys.argv[1:])], deadline=deadline
    )


def dry_run(cfg: Sweep, device: str, out: Path, batches: list[BatchSpec], finished: set[int], a) -> int:
    """Print the plan (and the shards' sizes when asked); nothing is written."""
    whole = cfg.with_shard("")
    if a.shards:  # refuse an impossible shard count before printing anything
        try:
            check_shard(cfg.with_shard(f"0/{a.shards}"))
        except ConfigError as e:
            raise ConfigError(f"--shards {a.shards}: {str(e).split(': ', 1)[1]}") from None
    stored = stored_plan(out / "plan.json", cfg) if out.is_dir() else None
    batches = stored or batches
    res = check_resources(cfg, batches, device, out, finished, stored=stored is not None)
    text = describe_plan(cfg, batches, res, time_estimate(cfg, batches, device, True, a.for_device))
    if finished:
        text += f"\n{len(finished)} of {len(batches)} batch(es) already finished in {out}"
    print(text)
    if a.shards or a.shard_seconds:
        model = rate_model(whole, plan(whole, device), device, True, a.for_device)
        known = model is not None and model.known
        k = a.shards
        if cfg.run.shard:
            print(f"(the shards below cut the whole sweep, not shard {cfg.run.shard})")
        if a.shard_seconds:
            if not known:
                print(f"no measured rate for {model.name if model else device}: cannot size shards by time")
                return EXIT_OK
            k = shards_for(whole, device, a.shard_seconds, model)
            if k is None:
                print(f"no shard count fits {a.shard_seconds:g} s: a single point takes longer; use --stop-after")
                return EXIT_OK
            print(f"{k} shard(s) fit {a.shard_seconds:g} s each (at {model.source()}):")
        else:
            print(f"{k} shard(s)" + (f" (at {model.source()}):" if known else " (no measured rate: no times):"))
        print("\n".join(shard_table(whole, device, k, model if known else None)[0]))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
