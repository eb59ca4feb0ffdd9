"""Merge shards: ``python -m warp_pf.merge DIR... --out DIR [--partial] [--set analysis.KEY=VALUE]``.

A sweep run as ``--shard i/k`` pieces (one RESULTS_DIR per piece, each complete alone) becomes
one result: ``points.csv``, ``replicas.csv`` and the figures of the whole sweep, built from the
shards' own tables (relabelled from their kept series when [analysis] differs).  The shards
must be finished runs of one config (same config hash: what is simulated) and one code
version, each shard at most once, no point in two of them.  Without ``--partial`` every point
of the sweep must be present; with it, the points present are written and the missing ones are
listed on stderr and in ``merge.json``.

Every row is checked before it is merged, as a sweep checks it before it reuses it
(:func:`warp_pf.tables.finished_batch`): a shard's ``plan.json`` must be its config's packing
(seeds and boxes included), each batch's table must be that batch's, its rows the plan's replicas
and equal to the checksum the table records (a table written before checksums existed is checked
against its trajectory instead).  A table that fails is refused, naming the file; a trajectory
that is missing or damaged, or whose kept series differ from their checksum, is reported as the
sweep reports it (exit 3, the file named): the tables are merged from the verified rows, and a
batch that had to be relabelled from it keeps the labels it was computed with.

The output is the merge's alone and is never half written.  It is built in a sibling directory
(``.NAME.merging``) and swapped with an earlier merge in one step (``renameat2(RENAME_EXCHANGE)``),
which is then removed, so a kill at any point leaves either the earlier complete merge or the new
one at ``--out``, never a mixture and never nothing; where the file system has no such swap, the
earlier merge is moved aside (``.NAME.replaced``) for the moment of the rename, and the next merge
(even one refused for its shards) puts it back.  A lock on ``.NAME.merge-lock`` beside ``--out``
(an exclusive ``flock``, released when the process ends, also on SIGKILL) lets one merge at a time
write there; a second is refused naming the holder.

Exit codes: 0 merged; 2 refused (one line naming the directory and the field; nothing written but
the lock file); 3 merged, but points are missing (``--partial``; an unfinished shard's points count
as missing then) or a trajectory needs attention (listed); 1 an I/O error (rerun); 143 SIGTERM.
Shards analysed with different [analysis] settings are refused unless ``--set`` says which to use:
the merge relabels every shard with one setting, recorded in ``merge.json``.  ``--out`` must be new,
empty or an earlier merge proven by its ``merge.json``, holding nothing but the files that lists
(anything else is refused, naming the first such file, before any compute or write), and outside
every shard.  The output holds ``config.json`` (the sweep's, without a shard), ``merge.json`` (the
sources: directory, shard, code version, git commit, device; the missing points; the problems; the
files the merge wrote) and the tables and figures.
"""

from __future__ import annotations

import sys

from .cli import (
    EXIT_ERROR,
    EXIT_INCOMPLETE,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TERMINATED,
    ResultsLock,
    Terminated,
    check_output_path,
    exit_early_on_sigterm,
    lock_holder,
    sigterm_raises,
)

if __name__ == "__main__":  # python -m warp_pf.merge: SIGTERM during the imports below gets its message too
    exit_early_on_sigterm("anything was merged")
    # --version answered before NumPy, pandas and Warp are imported (seconds), as the report commands do
    from ._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.merge")
# (the imports below follow that handler on purpose: pyproject's per-file E402 exception)

import argparse
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ._version import add_version
from .config import Sweep, parse_override, reload, simulation_key
from .finished import analysis_changes, changes_text, checked_lines
from .identity import BatchSpec, RowsNotDerived, code_version
from .merge_output import Merged, OutPaths, check_out_contents, recover, write_merge
from .params import ConfigError
from .paths import FileRefused, is_link_loop, load_json
from .plan import point_order, read_plan, shard_assignment
from .tables import aggregate, finished_batch, in_point_context, sort_rows


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


@dataclass
class Shard:
    """One RESULTS_DIR to merge: its config, its plan and what its batches say about it."""

    path: Path
    cfg: Sweep
    batches: list[BatchSpec]
    versions: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.cfg.run.shard or "whole sweep"

    def points(self) -> set[tuple[int, float, float]]:
        return {(b.n, d, pe) for b in self.batches for d, pe in zip(b.d, b.Pe, strict=True)}


def _refuse(path: Path, what: str) -> ConfigError:
    return ConfigError(f"{path}: {what}")


def open_shard(path: Path) -> Shard:
    """Read a RESULTS_DIR's config and plan; refuse one that is not a finished warp_pf run."""
    if not path.is_dir():
        raise _refuse(path, "not a directory")
    if (path / "merge.json").exists():
        raise _refuse(path, "is a merge's output, not a shard: merge the shards listed in its merge.json instead")
    holder = lock_holder(path)
    if holder:
        raise _refuse(path, f"is in use by a sweep ({holder}); wait for it to finish")
    try:
        stored = load_json(path / "config.json")
        cfg = reload(stored)
    except FileNotFoundError:
        raise _refuse(path, "config.json is missing (not a warp_pf RESULTS_DIR)") from None
    except FileRefused as e:  # a FIFO, a device, a symbolic link loop, too large or too deep, not JSON
        raise _refuse(path, f"config.json {e}") from None
    except ConfigError as e:
        raise _refuse(path, f"config.json is not a valid config ({e})") from None
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise _refuse(path, f"config.json is unreadable ({type(e).__name__})") from None
    batches, why = read_plan(path / "plan.json", cfg)
    if batches is None:
        hint = "an unstarted run, or a damaged one" if why == "is missing" else "damaged, or edited"
        raise _refuse(path, f"plan.json {why} ({hint}: rerun its sweep command, which packs its batches again)")
    try:
        versions = load_json(path / "versions.json", 1 << 20)
    except (OSError, ValueError):  # provenance only: recorded, never compared
        versions = {}
    return Shard(path, cfg, batches, versions)


def _first_difference(a: dict, b: dict) -> str:
    ka, kb = simulation_key(a), simulation_key(b)
    diff = sorted(k for k in set(ka) | set(kb) if ka.get(k) != kb.get(k))
    k = diff[0] if diff else "?"
    return f"{k} = {ka.get(k, 'default')!r} here, {kb.get(k, 'default')!r} there"


def unfinished(s: Shard) -> list[int]:
    """The batches of a shard without results (a shard stopped on time, or still running)."""
    # lexists: a link that does not resolve (a loop) is a table that is there and refused when read, not a
    # batch still to run
    return [b.id for b in s.batches if not os.path.lexists(s.path / "tables" / f"batch_{b.id:03d}.json")]


def check_shards(shards: list[Shard]) -> None:
    """Refuse shards that cannot form one result (see the module doc)."""
    first = shards[0]
    h, v = first.cfg.config_hash, None
    seen: dict[str, Path] = {}
    owner: dict[tuple, Path] = {}
    for s in shards:
        if s.cfg.config_hash != h:
            raise _refuse(
                s.path,
                f"config differs from {first.path}'s ({_first_difference(s.cfg.raw, first.cfg.raw)}): another sweep",
            )
        for b in s.batches:
            try:
                doc = load_json(s.path / "tables" / f"batch_{b.id:03d}.json")
                man = doc["manifest"]
                ver = man.get("code_version")
            except FileRefused as e:
                raise _refuse(
                    s.path, f"tables/batch_{b.id:03d}.json {e} (rerun its sweep command to recompute it)"
                ) from None
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                raise _refuse(
                    s.path, f"tables/batch_{b.id:03d}.json is unreadable (rerun its sweep command to recompute it)"
                ) from None
            if v is None:
                v, v_from = ver, s.path
            if ver != v:
                raise _refuse(s.path, f"code_version {ver!r} differs from {v_from}'s {v!r}")
            elif ver != code_version():  # the tables' manifests name the code that computed them
                raise _refuse(
                    s.path,
                    f"computed by warp_pf {ver!r}, and this is warp_pf {code_version()!r}: merge with the warp_pf "
                    "that computed the shards (or rerun them with this one)",
                )
            if man.get("config_hash") != h or man.get("shard", "") != s.cfg.run.shard:
                raise _refuse(s.path, f"tables/batch_{b.id:03d}.json belongs to another run (its manifest differs)")
        if s.name in seen:
            raise _refuse(s.path, f"shard {s.name} is given twice (also {seen[s.name]})")
        seen[s.name] = s.path
        for p in sorted(s.points()):
            if p in owner:
                raise _refuse(
                    s.path,
                    f"point (N = {p[0] ** 2}, d = {p[1]:g}, Pe = {p[2]:g}) is also in {owner[p]}: shards overlap",
                )
            owner[p] = s.path


def prepare(dirs: list[Path], out: Path, overrides=(), partial: bool = False) -> Merged:
    """Read and check the shards, and compute the merged tables; refusals raise ConfigError."""
    if not dirs:
        raise ConfigError("no shard directories given")
    bad = [k for k, _ in overrides if not k.startswith("analysis.")]
    if bad:
        raise ConfigError(f"--set {bad[0]}: the merge can only change [analysis] keys (the rest was simulated)")
    shards = [open_shard(Path(d)) for d in dirs]
    state = [(s, unfinished(s)) for s in shards]
    waiting = [(s, ids) for s, ids in state if ids]
    notes = []
    for s, ids in waiting:
        if not partial:
            raise _refuse(s.path, f"unfinished: batch {ids[0]} has no results (resume it: rerun its sweep command)")
        notes.append(f"partial: {s.path} (shard {s.name}) is unfinished (batches {ids}): its points are missing")
    shards = [s for s, ids in state if not ids]
    if not shards:
        raise ConfigError("no finished shard to merge")
    check_shards(shards)
    given = {k for k, _ in overrides}
    for s in shards[1:]:  # the analysis the merge relabels with must not depend on the order of the shards
        a, b = shards[0].cfg.raw["analysis"], s.cfg.raw["analysis"]
        diff = [k for k in sorted(a) if k != "figure" and a[k] != b[k] and f"analysis.{k}" not in given]
        if diff:
            k = diff[0]
            raise _refuse(
                s.path,
                f"analysis.{k} = {b[k]!r} here, {a[k]!r} in {shards[0].path}: say which to use "
                f"(--set analysis.{k}=VALUE); the merge relabels every shard with it",
            )
    cfg = shards[0].cfg.with_overrides([("run.shard", ""), ("run.output", str(out)), *overrides])
    order = point_order(cfg)
    have = set().union(*(s.points() for s in shards))
    ks = sorted({int(s.name.split("/")[1]) for s in shards if "/" in s.name})
    miss = [(n, d, pe) for n, _, d, pe in order if (n, d, pe) not in have]
    missing_shards: list[str] = []
    if miss and len(ks) == 1:
        k = ks[0]
        shard_of = {(n, d, pe): o for (n, _, d, pe), o in zip(order, shard_assignment(cfg, k), strict=True)}
        missing_shards = [f"{i}/{k}" for i in sorted({shard_of[p] for p in miss})]
    named = f"{'shard' if len(missing_shards) == 1 else 'shards'} {', '.join(missing_shards)}"
    if miss and not partial:
        what = named if missing_shards else _count(len(miss), "point")
        raise ConfigError(
            f"missing {what} of the sweep ({len(miss)} of {_count(len(order), 'point')}, first: "
            f"N = {miss[0][0] ** 2}, d = {miss[0][1]:g}, Pe = {miss[0][2]:g}); merge them too, or --partial"
        )
    frames: list[pd.DataFrame] = []
    problems: list[str] = []
    analysis = [(f"analysis.{k}", v) for k, v in cfg.raw["analysis"].items()]
    sources = []
    for s in shards:
        own = s.cfg.with_overrides(analysis)  # the shard's run (its manifests), the merge's labels
        legacy, checked, relabelled = [], {}, {}
        for b in s.batches:
            try:
                fb = finished_batch(own, s.path, b)
            except FileNotFoundError:
                raise _refuse(
                    s.path, f"unfinished: batch {b.id} has no results (resume it: rerun its sweep command)"
                ) from None
            except RowsNotDerived as e:  # checksums made again over other rows: its sweep refuses it too
                raise _refuse(
                    s.path, f"tables/{e}; delete that table and rerun its sweep command to recompute the batch"
                ) from None
            except ValueError as e:  # the table cannot be trusted: nothing is merged
                raise _refuse(s.path, f"tables/{e}; rerun its sweep command, which recomputes that batch") from None
            if fb.rows.attrs.get("checksums") is None:
                legacy.append(b.id)
            checked.setdefault(fb.checked, []).append(b.id)
            if fb.relabelled is not None:
                relabelled.setdefault(json.dumps(analysis_changes(fb.relabelled, cfg.analysis_key)), []).append(b.id)
            if fb.problem:
                hint = "rerun its sweep command: it rebuilds the trajectory from the batch's segments where it can"
                problems.append(f"{s.path}: {fb.problem} ({hint}, else says what to delete)")
            frames.append(fb.rows.assign(shard=s.cfg.run.shard))  # where it ran, beside its batch
        notes += [f"checked: {s.path} ({s.name}): {line}" for line in checked_lines(checked)]
        notes += [
            f"relabelled: {s.path} ({s.name}): batches {ids} from their kept series ({changes_text(json.loads(c))})"
            for c, ids in relabelled.items()
        ]
        sources.append(
            {
                "path": str(s.path),
                "shard": s.cfg.run.shard,
                "points": len(s.points()),
                "versions": s.versions,
                "tables_without_checksums": legacy,
                "checked": checked,
                "relabelled": [{"batches": ids, "changes": json.loads(c)} for c, ids in relabelled.items()],
            }
        )
    rows = in_point_context(sort_rows(frames), cfg)
    points = aggregate(rows, cfg)
    doc = {
        "config_hash": cfg.config_hash,
        "code_version": code_version(),
        "sources": sources,
        "analysis": cfg.analysis_key,
        "unfinished": [str(s.path) for s, _ in waiting],
        "missing_points": [[n * n, d, pe] for n, d, pe in miss],
        "missing_shards": missing_shards,
        "problems": problems,
    }
    line = ""
    if miss:
        line = f"partial: {len(miss)} of {_count(len(order), 'point')} missing" + (
            f" ({named})" if missing_shards else ""
        )
    return Merged(cfg, rows, points, doc, len(shards), len(have), line, problems, notes)


def merge(dirs: list[Path], out: Path, overrides=(), partial: bool = False, log=print, argv=None) -> int:
    """Merge the RESULTS_DIRs ``dirs`` into ``out``; returns the exit code (refusals raise ConfigError).

    What a killed merge left beside --out is undone before anything can refuse, so that even a merge refused for
    its shards puts back an earlier merge that a kill between two renames left aside."""
    given = str(out)
    paths = OutPaths(Path(out).resolve())  # the directory itself, also where --out is a symbolic link

    def locked() -> ResultsLock:
        paths.out.parent.mkdir(parents=True, exist_ok=True)
        lock = ResultsLock.take(
            paths.out,
            paths.lock,
            lambda holder: (
                f"--out {given} is in use by another merge ({holder}); wait for it to finish, or choose another --out"
            ),
            argv or ["python -m warp_pf.merge", *map(str, dirs), "--out", given],
        )
        done = recover(paths)
        if done:
            print(f"an earlier merge into {given} was interrupted: {done}", file=sys.stderr)
        return lock

    if paths.replaced.exists() or paths.building.exists():  # rare: else a refusal writes nothing, not even a lock
        with locked():
            check_out_contents(paths.out, given)  # what is back at --out, before any compute
    m = prepare(dirs, Path(out), overrides, partial)
    with locked():
        check_out_contents(paths.out, given)
        try:
            write_merge(paths, m)
        except BaseException:  # SIGTERM, an I/O error: the earlier merge or none, and no build left behind
            recover(paths)
            raise
    for note in m.notes:
        if note.startswith(("note:", "checked:", "relabelled:")):
            log(note)
        else:
            print(note, file=sys.stderr)
    log(f"merged {_count(m.n_shards, 'shard')}, {_count(m.n_points, 'point')}, {len(m.rows)} replicas into {given}/")
    for p in m.problems:
        print(f"incomplete: {p}", file=sys.stderr)
    if m.missing:
        print(m.missing + "; listed in merge.json", file=sys.stderr)
    if m.problems:
        print(
            f"exit {EXIT_INCOMPLETE}: merged, but {_count(len(m.problems), 'trajectory file')} "
            f"{'needs' if len(m.problems) == 1 else 'need'} attention (listed in merge.json)",
            file=sys.stderr,
        )
    return EXIT_INCOMPLETE if m.missing or m.problems else EXIT_OK


def check_out(out_arg: str, dirs: list[str]) -> Path:
    """The merge's output path: creatable, not a file, never inside a shard nor holding one (its contents are
    checked under the merge's lock, :func:`check_out_contents`)."""
    if not out_arg.strip():
        raise ConfigError("--out is empty; give the directory the merged tables go to")
    out = Path(out_arg)
    if not Path(os.path.abspath(out)).name:
        raise ConfigError(f"--out {out}: the file system's root; choose a directory below it")
    try:
        check_output_path(out)  # a loop, a file, under a file, not writable
    except ConfigError as e:
        raise ConfigError(str(e).replace("run.output", "--out")) from None
    here = out.resolve()
    for d in dirs:
        if is_link_loop(d):
            raise ConfigError(f"{d}: is a loop of symbolic links, not a directory")
        shard = Path(d).resolve()
        if here == shard or shard in here.parents:
            raise ConfigError(f"--out {out}: is inside the shard {d}; choose a directory outside the shards")
        if here in shard.parents:
            raise ConfigError(f"--out {out}: holds the shard {d}, and a merge replaces its --out whole")
    check_out_contents(here, out_arg)  # before any compute or write (again under the lock, after recover())
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.merge",
        description="Merge the RESULTS_DIRs of a sharded sweep (--shard i/k) into one set of tables and figures. "
        "Exit codes: 0 merged, 2 refused, 3 merged with points missing (--partial) or a trajectory that needs "
        "attention, 1 an I/O error, 143 SIGTERM.",
    )
    add_version(p)
    p.add_argument("dirs", nargs="+", metavar="DIR", help="the shards' RESULTS_DIRs")
    p.add_argument("--out", required=True, help="where the merged tables and figures go")
    p.add_argument("--partial", action="store_true", help="merge the points present; list the missing ones")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="analysis.KEY=VALUE",
        help="relabel with another analysis setting (recomputed from the kept series; repeatable)",
    )
    a = p.parse_args(argv)
    with sigterm_raises():
        return _main(a, argv)


def _main(a, argv) -> int:
    try:
        overrides = [parse_override(s) for s in a.set]
        out = check_out(a.out, a.dirs)
        command = ["python -m warp_pf.merge", *(sys.argv[1:] if argv is None else argv)]
        return merge([Path(d) for d in a.dirs], out, overrides, a.partial, argv=command)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    except Terminated:
        print(
            f"terminated (SIGTERM): {a.out} holds the earlier merge or none, never a mixture; rerun to merge",
            file=sys.stderr,
        )
        return EXIT_TERMINATED
    except OSError as e:
        print(f"error: {e}\n{a.out} holds the earlier merge or none, never a mixture; rerun to merge", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
