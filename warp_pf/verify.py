"""Check a published RESULTS_DIR: ``python -m warp_pf.verify DIR [SHARD ...]``.

A sweep's RESULTS_DIR or a merge's output is checked as a reader of its tables would want it checked, without
writing anything:

1. **the seal**: ``config.json``, ``points.csv``, ``replicas.csv`` and ``batches.csv`` against ``seal.json``
   (size and SHA-256 of each, :mod:`warp_pf.published`);
2. **every row against its series**: for a sweep, every batch of its ``plan.json`` as a resume checks it
   (:func:`warp_pf.tables.finished_batch`: the table's checksums, the trajectory's kept series against theirs,
   each row re-derived from those series by the labelling code); for a merge, its shards (the paths its
   ``merge.json`` records, or those given) as the merge checked them (:func:`warp_pf.merge.prepare`);
3. **the tables against the rows**: ``replicas.csv``, ``points.csv`` and ``batches.csv`` made again from the
   checked rows, byte for byte, and the first cell that differs named.

Exit codes: 0 verified; 2 something differs (a file, a row or a cell, named: edited or damaged); 3 not
everything could be checked (no seal, a batch unfinished, a trajectory that cannot be read, the shards of a
merge not found, results of another warp_pf version), each listed; 1 an I/O error; 143 SIGTERM.  What this
proves, and what a forger who rewrites the series too still gets past: docs/results.md.
"""

from __future__ import annotations

import sys

from .cli import (
    EXIT_ERROR,
    EXIT_INCOMPLETE,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TERMINATED,
    Terminated,
    exit_early_on_sigterm,
    sigterm_raises,
)

if __name__ == "__main__":  # python -m warp_pf.verify: SIGTERM during the imports below gets its message too
    exit_early_on_sigterm("anything was verified")
    # --version answered before NumPy, pandas and Warp are imported (seconds), as the other command lines do
    from ._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.verify")
# (the imports below follow that handler on purpose: pyproject's per-file E402 exception)

import argparse
import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

from ._version import add_version
from .config import reload
from .finished import checked_lines
from .identity import code_version
from .labels import aggregate, in_point_context
from .merge import prepare
from .params import ConfigError
from .paths import FileRefused, load_json, read_regular
from .plan import read_plan
from .published import SET, read_seal, seal_problems
from .tables import finished_batch, sort_rows, table_bytes

#: the columns that say which row of each table a cell is in
_KEYS = {"points.csv": ("N", "d", "Pe"), "replicas.csv": ("shard", "N", "d", "Pe", "replica"), "batches.csv": ()}


@dataclass
class Findings:
    """What a check found: lines for stdout, differences (exit 2) and what could not be checked (exit 3)."""

    lines: list[str] = field(default_factory=list)
    differ: list[str] = field(default_factory=list)
    unchecked: list[str] = field(default_factory=list)


def verify(out: Path, shards: list[Path] | None = None) -> Findings:
    """Check ``out`` (the module doc); refusals to check at all raise ConfigError."""
    if not out.is_dir():
        raise ConfigError(f"{out}: not a directory")
    f = Findings()
    _check_seal(out, f)
    if (out / "merge.json").exists():
        expected = _merge_expected(out, shards, f)
    elif (out / "config.json").exists():
        if shards:
            raise ConfigError(f"{out}: is a sweep's RESULTS_DIR, not a merge: it is checked against its own series")
        expected = _sweep_expected(out, f)
    else:
        raise ConfigError(f"{out}: holds neither merge.json nor config.json: not a warp_pf RESULTS_DIR")
    if expected is None:
        return f
    same = True
    for name, data in expected.items():
        if name == "config.json":  # the input the rows were labelled under: the seal checks it
            continue
        diff = _first_difference(out, name, data)
        if diff:
            f.differ.append(diff)
            same = False
    if same:
        f.lines.append("tables: replicas.csv, points.csv and batches.csv are what the checked rows give, byte for byte")
    return f


def _check_seal(out: Path, f: Findings) -> None:
    try:
        seal = read_seal(out)
    except FileRefused as e:
        f.differ.append(f"seal.json {e}")
        return
    if seal is None:
        f.unchecked.append(
            "no seal.json: its tables were written before tables were sealed (or it was removed); they are "
            "checked against their rows alone"
        )
        return
    problems = seal_problems(out, seal)
    f.differ += problems
    if seal.get("code_version") != code_version():
        f.unchecked.append(
            f"sealed by warp_pf {seal.get('code_version')!r}; this is warp_pf {code_version()!r}: its rows are "
            "re-derived by this version's labelling code (verify with the version that wrote it to check its own)"
        )
    if not problems:
        f.lines.append(f"sealed: {', '.join(SET)} match seal.json (size and SHA-256)")


def _sweep_expected(out: Path, f: Findings) -> dict[str, bytes] | None:
    try:
        cfg = reload(load_json(out / "config.json", 64 << 20))
    except (OSError, ValueError, TypeError, AttributeError, KeyError) as e:
        f.differ.append(f"config.json cannot be read as a config ({e})")
        return None
    batches, why = read_plan(out / "plan.json", cfg)
    if batches is None:
        f.differ.append(f"plan.json {why}")
        return None
    frames, checked, unfinished, before = [], {}, [], len(f.differ)
    for b in batches:
        try:
            fb = finished_batch(cfg, out, b)
        except FileNotFoundError:
            unfinished.append(b.id)
            continue
        except ValueError as e:
            f.differ.append(f"tables/{e}")
            continue
        checked.setdefault(fb.checked, []).append(b.id)
        if fb.problem:
            f.unchecked.append(fb.problem)
        frames.append(fb.rows)
    f.lines += [f"checked: {line}" for line in checked_lines(checked)]
    if unfinished:
        f.unchecked.append(f"batches {unfinished} are unfinished (no table): the tables hold the others")
    if len(f.differ) > before:
        return None  # rows that cannot be trusted: the tables made from them would differ for that reason alone
    rows = in_point_context(sort_rows(frames), cfg)  # as the sweep's tables.finish builds them
    return table_bytes(cfg, rows, aggregate(rows, cfg))


def _merge_expected(out: Path, shards: list[Path] | None, f: Findings) -> dict[str, bytes] | None:
    try:
        doc = load_json(out / "merge.json", 64 << 20)
        sources = [Path(s["path"]) for s in doc["sources"]]
        analysis = [(f"analysis.{k}", v) for k, v in doc["analysis"].items() if k != "rules"]
        partial = bool(doc.get("missing_points"))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        f.differ.append(f"merge.json cannot be read as a merge's record ({type(e).__name__}: {e})")
        return None
    if doc.get("code_version") != code_version():
        f.unchecked.append(
            f"merged by warp_pf {doc.get('code_version')!r}; this is warp_pf {code_version()!r}: its rows are not "
            "checked against their shards (verify with the version that merged them)"
        )
        return None
    dirs = shards or sources
    gone = [str(d) for d in dirs if not d.is_dir()]
    if gone:
        f.unchecked.append(
            f"its rows are not checked against their series: the shards {gone} are not there (give them: "
            f"python -m warp_pf.verify {out} SHARD ...)"
        )
        return None
    try:
        m = prepare(dirs, out, analysis, partial)
    except ConfigError as e:  # a shard's table or plan that a merge would refuse
        f.differ.append(str(e))
        return None
    f.lines += [n for n in m.notes if n.startswith(("checked:", "relabelled:"))]
    f.unchecked += m.problems
    return table_bytes(m.cfg, m.rows, m.points)


def _first_difference(out: Path, name: str, want: bytes) -> str:
    """'' when ``out/name`` holds ``want``; else where they first differ (a row and column where both are CSV)."""
    try:
        have = read_regular(out / name, 1 << 34)
    except FileNotFoundError:
        return f"{name} is missing"
    except (OSError, FileRefused) as e:
        return f"{name} {e.strerror if isinstance(e, OSError) else e}"
    if have == want:
        return ""
    got, exp = (list(csv.reader(io.StringIO(b.decode("utf-8", "replace")))) for b in (have, want))
    if not got or got[0] != exp[0]:
        return f"{name} has the columns {got[0] if got else []}, where its rows give {exp[0]}"
    if len(got) != len(exp):
        return f"{name} has {len(got) - 1} rows, where its checked rows give {len(exp) - 1}"
    header = exp[0]
    for i, (a, b) in enumerate(zip(got[1:], exp[1:], strict=True)):
        for col, x, y in zip(header, a, b, strict=False):
            if x != y:
                key = ", ".join(f"{k} = {b[header.index(k)]}" for k in _KEYS.get(name, ()) if k in header)
                return (
                    f"{name} row {i}{f' ({key})' if key else ''} has {col} = {x!r} where its checked rows give "
                    f"{y!r}: edited or damaged"
                )
    return f"{name} differs from what its checked rows give (in its bytes, not its cells)"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.verify",
        description="Check a published RESULTS_DIR (a sweep's or a merge's) without writing: its tables against "
        "seal.json, every row against the series it was computed from, the tables against the rows. Exit codes: "
        "0 verified, 2 something differs (named), 3 not everything could be checked (listed), 1 an I/O error, "
        "143 SIGTERM.",
    )
    add_version(p)
    p.add_argument("dir", metavar="DIR", help="the RESULTS_DIR or merge output to check")
    p.add_argument("shards", nargs="*", metavar="SHARD", help="a merge's shards, where merge.json's paths are not")
    a = p.parse_args(argv)
    with sigterm_raises():
        try:
            f = verify(Path(a.dir), [Path(s) for s in a.shards] or None)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_REFUSED
        except Terminated:
            print("terminated (SIGTERM): nothing was written", file=sys.stderr)
            return EXIT_TERMINATED
        except OSError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_ERROR
    for line in f.lines:
        print(line)
    for d in f.differ:
        print(f"differs: {a.dir}: {d}", file=sys.stderr)
    for u in f.unchecked:
        print(f"unchecked: {a.dir}: {u}", file=sys.stderr)
    if f.differ:
        print(f"exit {EXIT_REFUSED}: {a.dir} is not what was published ({len(f.differ)} found)", file=sys.stderr)
        return EXIT_REFUSED
    if f.unchecked:
        print(f"exit {EXIT_INCOMPLETE}: what could be checked agrees; {len(f.unchecked)} not checked", file=sys.stderr)
        return EXIT_INCOMPLETE
    print(f"verified: {a.dir}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
