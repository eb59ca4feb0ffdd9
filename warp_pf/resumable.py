"""Whether a sweep may resume in a RESULTS_DIR: what in it belongs to another config, shard or code version.

A sweep reruns in its RESULTS_DIR to resume it, and reuses every finished batch whose table is this config's;
it refuses one that holds results of another config (its ``config.json``'s physics differs), another shard or
another code version (the manifests of its tables, batch directories and trajectories say so), unless
``--new-run`` moves it aside (:func:`prepare_results_dir`, under the sweep's lock).  The dry run asks the same
without writing (:func:`check_results_dir`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .cli import ResultsLock, lock_holder
from .config import SCHEMA, Sweep, physics_key
from .h5md import h5md_manifest
from .identity import code_version
from .params import ConfigError
from .results import RESULTS_DIR_PATHS, ResultsDir, first_foreign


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


def results_dir_problems(out: Path, cfg: Sweep) -> list[str]:
    """Why ``out`` holds results this config must not resume (another config, shard or code version)."""
    problems = []
    stored = out / "config.json"
    if stored.exists():
        try:
            old = json.loads(stored.read_text())
            a, b = physics_key(old), cfg.physics_key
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
    spec = SCHEMA.get(sec, {}).get(name)
    return f"{spec[1]!r} (default)" if spec is not None else "not set"


def _aside(out: Path) -> Path:
    base = out.with_name(out.name + time.strftime(".old-%Y%m%d-%H%M%S"))
    aside, k = base, 1
    while aside.exists():
        aside, k = base.with_name(f"{base.name}.{k}"), k + 1
    return aside


def check_contents(out: Path) -> None:
    """Refuse a directory a sweep must not run in (writes nothing): it must be empty or a sweep's own — proven by
    its ``.lock`` (the first thing a sweep writes there, never removed), a ``config.json`` that is a warp_pf
    config or a batch's directory or table (what :func:`warp_pf.batch.run_batch` writes first and last) — and hold
    nothing but what warp_pf writes there (:data:`warp_pf.results.RESULTS_DIR_PATHS`); else the first foreign
    entry is named."""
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
