"""Merge shards: ``python -m warp_pf.merge DIR... --out DIR [--partial] [--set analysis.KEY=VALUE]``.

A sweep run as ``--shard i/k`` pieces (one RESULTS_DIR per piece, each complete alone) becomes
one result: ``points.csv``, ``replicas.csv`` and the figures of the whole sweep, built from the
shards' own tables (relabelled from their kept series when [analysis] differs).  The shards
must be finished runs of one config (same config hash: what is simulated) and one code
version, each shard at most once, no point in two of them.  Without ``--partial`` every point
of the sweep must be present; with it, the points present are written and the missing ones are
listed on stderr and in ``merge.json``.

Exit codes: 0 merged; 2 refused (one line naming the directory and the field); 3 merged with
``--partial`` and points missing (an unfinished shard's points count as missing then).  Shards
analysed with different [analysis] settings are refused unless ``--set`` says which to use: the
merge relabels every shard with one setting, recorded in ``merge.json``.  ``--out`` must be new,
empty or an earlier merge's directory, outside every shard.  The output directory holds ``config.json`` (the sweep's,
without a shard), ``merge.json`` (the sources: directory, shard, code version, git commit,
device; the missing points) and the tables and figures; it is written atomically file by file
and can be rebuilt at any time by running the merge again.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from . import config as C
from .analysis.phase_diagram import draw_phase_diagram
from .config import Sweep
from .files import atomic_write_csv, atomic_write_json
from .identity import BatchSpec, code_version
from .params import ConfigError
from .plan import point_order, read_plan, shard_assignment
from .sweep import check_output_path
from .tables import aggregate, finished_batch, sort_rows

EXIT_OK, EXIT_REFUSED, EXIT_INCOMPLETE = 0, 2, 3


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
    try:
        stored = json.loads((path / "config.json").read_text())
        cfg = C.reload(stored)
    except FileNotFoundError:
        raise _refuse(path, "config.json is missing (not a warp_pf RESULTS_DIR)") from None
    except ConfigError as e:
        raise _refuse(path, f"config.json is not a valid config ({e})") from None
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise _refuse(path, f"config.json is unreadable ({type(e).__name__})") from None
    batches, why = read_plan(path / "plan.json", cfg)
    if batches is None:
        hint = "an unstarted run, or a damaged one" if why == "is missing" else "damaged, or edited"
        raise _refuse(path, f"plan.json {why} ({hint}: rerun its sweep command, which packs its batches again)")
    try:
        versions = json.loads((path / "versions.json").read_text())
    except (OSError, ValueError):
        versions = {}
    return Shard(path, cfg, batches, versions)


def _first_difference(a: dict, b: dict) -> str:
    ka, kb = C.simulation_key(a), C.simulation_key(b)
    diff = sorted(k for k in set(ka) | set(kb) if ka.get(k) != kb.get(k))
    k = diff[0] if diff else "?"
    return f"{k} = {ka.get(k, 'default')!r} here, {kb.get(k, 'default')!r} there"


def unfinished(s: Shard) -> list[int]:
    """The batches of a shard without results (a shard stopped on time, or still running)."""
    return [b.id for b in s.batches if not (s.path / "tables" / f"batch_{b.id:03d}.json").exists()]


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
                doc = json.loads((s.path / "tables" / f"batch_{b.id:03d}.json").read_text())
                man = doc["manifest"]
            except (OSError, ValueError, KeyError, TypeError):
                raise _refuse(
                    s.path, f"unfinished: batch {b.id} has no results (resume it: rerun its sweep command)"
                ) from None
            ver = man.get("code_version")
            if v is None:
                v, v_from = ver, s.path
            elif ver != v:
                raise _refuse(s.path, f"code_version {ver!r} differs from {v_from}'s {v!r}")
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


def merge(dirs: list[Path], out: Path, overrides=(), partial: bool = False, log=print) -> int:
    """Merge the RESULTS_DIRs ``dirs`` into ``out``; returns the exit code (refusals raise ConfigError)."""
    if not dirs:
        raise ConfigError("no shard directories given")
    shards = [open_shard(Path(d)) for d in dirs]
    bad = [k for k, _ in overrides if not k.startswith("analysis.")]
    if bad:
        raise ConfigError(f"--set {bad[0]}: the merge can only change [analysis] keys (the rest was simulated)")
    state = [(s, unfinished(s)) for s in shards]
    waiting = [(s, ids) for s, ids in state if ids]
    for s, ids in waiting:
        if not partial:
            raise _refuse(s.path, f"unfinished: batch {ids[0]} has no results (resume it: rerun its sweep command)")
        print(
            f"partial: {s.path} (shard {s.name}) is unfinished (batches {ids}): its points are missing", file=sys.stderr
        )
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
    have = set().union(*(s.points() for s in shards))
    ks = sorted({int(s.name.split("/")[1]) for s in shards if "/" in s.name})
    miss = [(n, d, pe) for n, _, d, pe in point_order(cfg) if (n, d, pe) not in have]
    missing_shards: list[str] = []
    if miss and len(ks) == 1:
        k = ks[0]
        owner = shard_assignment(cfg, k)
        shard_of = {(n, d, pe): o for (n, _, d, pe), o in zip(point_order(cfg), owner, strict=True)}
        missing_shards = [f"{i}/{k}" for i in sorted({shard_of[p] for p in miss})]
    if miss and not partial:
        what = f"shards {', '.join(missing_shards)}" if missing_shards else f"{len(miss)} points"
        raise ConfigError(
            f"missing {what} of the sweep ({len(miss)} of {len(point_order(cfg))} points, first: "
            f"N = {miss[0][0] ** 2}, d = {miss[0][1]:g}, Pe = {miss[0][2]:g}); merge them too, or --partial"
        )
    frames: list[pd.DataFrame] = []
    problems: list[str] = []
    analysis = [(f"analysis.{k}", v) for k, v in cfg.raw["analysis"].items()]
    for s in shards:
        own = s.cfg.with_overrides(analysis)  # the shard's run (its manifests), the merge's labels
        for b in s.batches:
            try:
                fb = finished_batch(own, s.path, b)
            except FileNotFoundError:
                raise _refuse(
                    s.path, f"unfinished: batch {b.id} has no results (resume it: rerun its sweep command)"
                ) from None
            except ValueError as e:  # the table cannot be trusted: nothing is merged
                raise _refuse(s.path, f"tables/{e}; rerun its sweep command, which recomputes that batch") from None
            if fb.problem:
                hint = "rerun its sweep command: it rebuilds the trajectory from the batch's segments where it can"
                problems.append(f"{s.path}: {fb.problem} ({hint}, else says what to delete)")
            frames.append(fb.rows.assign(shard=s.cfg.run.shard))  # where it ran, beside its batch
    rows = sort_rows(frames)
    points = aggregate(rows, cfg)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", cfg.raw)
    atomic_write_csv(out / "replicas.csv", rows)
    atomic_write_csv(out / "points.csv", points)
    atomic_write_json(
        out / "merge.json",
        {
            "config_hash": cfg.config_hash,
            "code_version": code_version(),
            "sources": [
                {
                    "path": str(s.path),
                    "shard": s.cfg.run.shard,
                    "points": len(s.points()),
                    "versions": s.versions,
                }
                for s in shards
            ],
            "analysis": cfg.analysis_key,
            "unfinished": [str(s.path) for s, _ in waiting],
            "missing_points": [[n * n, d, pe] for n, d, pe in miss],
            "missing_shards": missing_shards,
            "problems": problems,
        },
    )
    if cfg.analysis.figure and len(points):
        draw_phase_diagram(points, out / "figures")
    log(f"merged {len(shards)} shard(s), {len(have)} points, {len(rows)} replicas into {out}/")
    for p in problems:
        print(f"incomplete: {p}", file=sys.stderr)
    if miss:
        print(
            f"partial: {len(miss)} of {len(point_order(cfg))} points missing"
            + (f" (shards {', '.join(missing_shards)})" if missing_shards else "")
            + "; listed in merge.json",
            file=sys.stderr,
        )
    if problems:
        print(f"exit {EXIT_INCOMPLETE}: merged, but {len(problems)} trajectory file(s) need attention", file=sys.stderr)
    return EXIT_INCOMPLETE if miss or problems else EXIT_OK


def check_out(out_arg: str, dirs: list[str]) -> Path:
    """The merge's output directory: new, empty or an earlier merge's; never inside a shard."""
    if not out_arg.strip():
        raise ConfigError("--out is empty; give the directory the merged tables go to")
    out = Path(out_arg)
    try:
        check_output_path(out)  # a file, under a file, not writable
    except ConfigError as e:
        if "not a warp_pf RESULTS_DIR" not in str(e):
            raise ConfigError(str(e).replace("run.output", "--out")) from None
    if out.is_dir() and any(out.iterdir()) and not (out / "merge.json").exists():
        raise ConfigError(f"--out {out}: a non-empty directory that holds no earlier merge; choose a new or empty one")
    here = out.resolve()
    for d in dirs:
        shard = Path(d).resolve()
        if here == shard or shard in here.parents:
            raise ConfigError(f"--out {out}: is inside the shard {d}; choose a directory outside the shards")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.merge",
        description="Merge the RESULTS_DIRs of a sharded sweep (--shard i/k) into one set of tables and figures. "
        "Exit codes: 0 merged, 2 refused, 3 merged with --partial and points missing.",
    )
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
    try:
        overrides = [C.parse_override(s) for s in a.set]
        out = check_out(a.out, a.dirs)
        return merge([Path(d) for d in a.dirs], out, overrides, a.partial)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED


if __name__ == "__main__":
    sys.exit(main())
