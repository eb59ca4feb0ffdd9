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

import sys

from .cli import (
    EXIT_ERROR,
    EXIT_INCOMPLETE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_STOPPED,
    EXIT_TERMINATED,
    ResultsLock,
    Terminated,
    check_output_path,
    exit_early_on_sigterm,
    sigterm_raises,
)

if __name__ == "__main__":  # python -m warp_pf.sweep: SIGTERM during the imports below gets its message too
    exit_early_on_sigterm("anything was written")
    # --version answered before NumPy, pandas and Warp are imported (seconds), as the report commands do
    from ._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.sweep")
# (the imports below follow that handler on purpose: pyproject's per-file E402 exception)

import argparse
import time
from pathlib import Path

import pandas as pd

from ._version import add_version
from .analysis.rules import rule_set_words
from .batch import STOP_RESERVE
from .config import Sweep, load_toml, parse_override, resolve
from .cost_model import Estimate, check_time_bound, estimate, rate_model, shard_table, shards_for, time_estimate
from .describe import columns_markdown, config_markdown
from .executors import make_executor
from .files import atomic_write_json
from .finished import read_table
from .identity import BatchSpec, manifest, run_versions
from .params import ConfigError
from .plan import check_shard, describe_plan, nothing_left, plan, plan_document, read_plan, stored_plan
from .reports.figures import draw_phase_diagram
from .resources import check_resources, run_device
from .results import ResultsDir
from .resumable import check_contents, check_finished_rows, check_results_dir, prepare_results_dir, scan_results
from .rows import TIMING_COLUMNS, BatchResult  # noqa: F401  (TIMING_COLUMNS: public)
from .tables import finish


# ---------------------------------------------------------------------- driver
def run_sweep(
    cfg: Sweep,
    device: str,
    batches: list[BatchSpec],
    new_run: bool = False,
    executor=None,
    argv=None,
    deadline: float | None = None,
    time_line: str | None = None,
    planned: dict[int, float] | None = None,
) -> int:
    """Everything after validation: executor, lock, output directory, batches, tables, exit code.

    ``time_line``: the plan's ``time:`` line, estimated by the caller before anything was written (the
    command line does, to refuse a run past ``run.confirm_above_hours``); None: the uncalibrated one.
    ``planned``: that estimate's seconds per batch, which each batch's first progress line sets beside its own.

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
        executor = make_executor(cfg, device, batches, planned)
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
            return _run_locked(cfg, device, batches, new_run, executor, lock, argv, deadline, time_line)
        finally:
            lock.release()
    finally:
        executor.close()


def _run_locked(cfg, device, batches, new_run, executor, lock, argv, deadline=None, time_line=None) -> int:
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
        check_finished_rows(cfg, out, batches, finished)
        res = check_resources(cfg, batches, device, out, finished, stored=stored is not None)
    except ConfigError as e:
        lock.release()
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    try:
        if not (out / "config.json").exists():  # else it is the published set's, replaced with it (finish)
            atomic_write_json(out / "config.json", cfg.raw)
        atomic_write_json(out / "versions.json", run_versions(device))
        atomic_write_json(out / "plan.json", plan_document(cfg, batches))
        if time_line is None:
            time_line = time_estimate(cfg, batches, device, calibrate=False)
        print(describe_plan(cfg, batches, res, time_line), file=sys.stderr)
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


def undecided_lines(points: pd.DataFrame, cfg: Sweep) -> str:
    """The summary's account of the labels: the rule set, then each undecided point with its reasons."""
    lines = [f"labels under {rule_set_words(cfg.analysis.rule_set)} (analysis.rule_set; docs/model.md §5)"]
    und = points[points["undecided"].astype(bool)] if "undecided" in points else points.iloc[:0]
    for _, r in und.iterrows():
        why = str(r["why_undecided"]).split("; ")
        lines.append(f"undecided: N={r['N']} d={r['d']:g} Pe={r['Pe']:g}:")
        lines += [f"  - {w}" for w in why]
    if not len(und):
        lines.append("every label decided (why_undecided in points.csv is empty)")
    return "\n".join(lines)


def report(cfg: Sweep, out: Path, batches: list[BatchSpec], results: list[BatchResult], points: pd.DataFrame) -> int:
    """Print the summary; the exit code says whether everything asked for was computed."""
    rows = pd.read_csv(out / "replicas.csv")
    for _, r in rows[rows["status"] != "ok"].iterrows():
        print(
            f"replica N={r['N']} d={r['d']:g} Pe={r['Pe']:g} #{r['replica']}: {r['status']} at step {r['fail_step']}",
            file=sys.stderr,
        )
    cols = ["N", "d", "Pe", "L", "D_eff", "psi6_mean", "psi6_sem", "msd_alpha", "label_dynamical", "label_A", "label_B"]
    if len(points):
        print(points[cols].to_string(index=False))
        print(undecided_lines(points, cfg))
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
        "--yes",
        action="store_true",
        help="start a run estimated past run.confirm_above_hours (default 2 h of wall time) without stopping",
    )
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
    with sigterm_raises():
        try:
            return _main(a, argv, deadline)
        except Terminated:  # before the sweep's own handler was reached (planning)
            print("terminated (SIGTERM) before anything was written", file=sys.stderr)
            return EXIT_TERMINATED


def _main(a, argv, deadline) -> int:
    try:
        overrides = []
        if a.device is not None:
            overrides.append(("run.device", a.device))
        if a.out is not None:
            overrides.append(("run.output", a.out))
        if a.shard is not None:
            overrides.append(("run.shard", a.shard))
        if a.dry_run and a.for_device:  # planned as that GPU packs it: no CPU worker processes
            overrides.append(("run.processes", 1))
        cfg = load_sweep(a.config, a.set, overrides)
        device, batches, finished = setup(cfg, dry_run=a.dry_run, new_run=a.new_run)
        if a.dry_run:
            return dry_run(cfg, device, Path(cfg.run.output), batches, finished, a)
        # the time before the first step, of the batches still to run (a resumed run counts what is left):
        # a run past run.confirm_above_hours stops here, before anything is written, unless --yes or
        # --stop-after bounds it; a run of seconds is not worth a second of calibrating the CPU
        left = [b for b in batches if b.id not in finished]
        est = estimate(cfg, left, device, True, time_small=False) if left else None
        check_time_bound(est, cfg, a.yes, a.stop_after)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    command = ["python -m warp_pf.sweep", *(argv or sys.argv[1:])]
    line, per = (est.line(), est.per_batch) if isinstance(est, Estimate) else (est or "", None)
    return run_sweep(cfg, device, batches, a.new_run, argv=command, deadline=deadline, time_line=line, planned=per)


def load_sweep(path: str, sets: list[str], overrides=()) -> Sweep:
    """A grid.toml validated with the command line's ``--set KEY=VALUE`` and then ``overrides`` applied."""
    return resolve(load_toml(path), [*(parse_override(s) for s in sets), *overrides])


def setup(
    cfg: Sweep, device: str | None = None, dry_run: bool = False, new_run: bool = False
) -> tuple[str, list[BatchSpec], set[int]]:
    """(device, batches, finished batch ids): what a sweep checks and plans before it runs, shared with the
    SLURM entry (``ensembles/slurm_dask.py``, which names its workers' ``device``).  Refusals raise ConfigError:
    the shard, the device (``device`` None: the config's, checked to exist here), the output path, and for a
    dry run what the run would refuse about the RESULTS_DIR, else the resources."""
    check_shard(cfg)
    device = device or run_device(cfg)
    out = Path(cfg.run.output)
    check_output_path(out, check_contents)
    if dry_run:
        check_results_dir(out, cfg, new_run)
    batches = plan(cfg, device)
    finished = scan_results(out, cfg)[1] if out.is_dir() else set()
    if not dry_run:
        check_resources(cfg, batches, device, out, finished)
    return device, batches, finished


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
    done = nothing_left(out, batches, finished)
    if done is not None:  # not the plan of work that is done, "≤ 0 B still to write" and its time
        print(done)
        return EXIT_OK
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
