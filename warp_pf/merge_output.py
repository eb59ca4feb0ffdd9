"""A merge's output directory (``python -m warp_pf.merge … --out DIR``): which --out a merge may write over,
how it is built beside --out and swapped into place, and how what a killed merge left is undone.

A merge replaces its --out whole, so it writes there only if --out is absent, empty or an earlier merge proven
by its ``merge.json`` (whose ``files`` are the only ones it replaces: :func:`check_out_contents`).  It builds the
new merge in the sibling ``.NAME.merging`` and swaps it with the earlier one in one step
(``renameat2(RENAME_EXCHANGE)``, :func:`_exchange`); where there is no such swap, the earlier merge waits in
``.NAME.replaced`` for the moment of the rename, and :func:`recover` puts it back after a kill.  The lock is
``.NAME.merge-lock`` beside --out (:class:`OutPaths`), since --out itself is renamed.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .config import Sweep
from .files import atomic_write_json
from .params import ConfigError
from .results import first_foreign
from .tables import write_tables


@dataclass
class Merged:
    """Everything a merge writes, computed (and every row checked) before anything is written."""

    cfg: Sweep
    rows: pd.DataFrame
    points: pd.DataFrame
    doc: dict
    n_shards: int
    n_points: int
    missing: list[str]  # the stderr line about missing points ('' when none)
    problems: list[str]  # trajectories that need attention
    notes: list[str]


@dataclass
class OutPaths:
    """--out and its siblings: the lock, the merge being built, the earlier merge during the swap."""

    out: Path

    @property
    def lock(self) -> Path:
        return self.out.parent / f".{self.out.name}.merge-lock"

    @property
    def building(self) -> Path:
        return self.out.parent / f".{self.out.name}.merging"

    @property
    def replaced(self) -> Path:
        return self.out.parent / f".{self.out.name}.replaced"


def _sync_dir(path: Path) -> None:
    """Make the renames in a directory durable (a crash after the merge returns keeps them)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def recover(paths: OutPaths) -> str:
    """Undo what a killed merge left (under the lock): the earlier merge back in place if the kill came
    between the two renames of the swap, its build and its aside removed.  Says what it did ('' if nothing)."""
    done = ""
    if paths.replaced.exists():
        if paths.out.exists():  # the swap was done; the earlier merge was being removed
            shutil.rmtree(paths.replaced)
        else:
            os.rename(paths.replaced, paths.out)
            _sync_dir(paths.out.parent)
            done = "the earlier merge is back in place"
    if paths.building.exists():
        shutil.rmtree(paths.building)
        done = done or "its partial output is removed"
    return done


def merged_files(out: Path) -> set[str] | None:
    """The files an earlier merge at ``out`` wrote, as its ``merge.json`` lists them (relative paths, merge.json
    included); None when there is no merge.json or it lists none (a merge of a warp_pf before the list)."""
    try:
        doc = json.loads((out / "merge.json").read_text())
    except (OSError, ValueError, RecursionError):
        return None
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files) or "merge.json" not in files:
        return None
    return set(files)


def check_out_contents(out: Path, given: str) -> None:
    """Refuse an --out that is not new, empty or an earlier merge proven by its ``merge.json``, whose listed files
    are then all it may hold (a merge replaces its --out whole): the first other file is named.  Writes nothing."""
    if not out.is_dir() or not any(out.iterdir()):
        return
    files = merged_files(out)
    if files is not None:
        dirs = {f"{p}/" for f in files for p in Path(f).parents if str(p) != "."}
        foreign = first_foreign(out, lambda rel: rel in files or rel in dirs)
        if foreign is None:
            return
        raise ConfigError(
            f"--out {given}: holds {foreign}, which the earlier merge there did not write (its merge.json does not "
            "list it), and a merge replaces its --out whole: move it away, or choose another --out"
        )
    if (out / "merge.json").exists():
        raise ConfigError(
            f"--out {given}: holds a merge whose merge.json lists no files (written by an older warp_pf, or damaged), "
            "so its files cannot be told from others: move the directory away (or delete it), or choose another --out"
        )
    foreign = first_foreign(out, lambda rel: rel.endswith("/")) or first_foreign(out, lambda rel: False)
    raise ConfigError(
        f"--out {given}: holds {foreign} and no merge.json, so it is no earlier merge, and a merge replaces its "
        "--out whole: move it away, or choose a new or empty --out"
    )


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one step (Linux ``renameat2(RENAME_EXCHANGE)``), so that neither path is ever
    absent.  False where the C library or the file system has no such swap (then two renames do it)."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def write_merge(paths: OutPaths, m: Merged) -> None:
    """Build the merge beside --out and swap it into place (see the module doc)."""
    build = paths.building
    build.mkdir()
    atomic_write_json(build / "config.json", m.cfg.raw)
    write_tables(build, m.rows, m.points)
    if m.cfg.analysis.figure and len(m.points):
        # the figure module switches matplotlib's backend: imported here, where the merge draws, not on import
        from .reports.figures import draw_phase_diagram

        draw_phase_diagram(m.points, build / "figures", sweep=m.cfg)
    files = [p.relative_to(build).as_posix() for p in build.rglob("*") if not p.is_dir()]
    # last: a build without it is not a merge; the files it lists are the only ones a later merge replaces
    atomic_write_json(build / "merge.json", {**m.doc, "files": sorted([*files, "merge.json"])})
    _sync_dir(build)
    if paths.out.exists():  # an earlier merge (or an empty directory)
        if _exchange(build, paths.out):  # the new merge at --out, the earlier one where the build was
            _sync_dir(paths.out.parent)
            shutil.rmtree(build)
            return
        os.rename(paths.out, paths.replaced)  # no swap here: aside for the moment of the rename (recover())
        _sync_dir(paths.out.parent)
    os.rename(build, paths.out)
    _sync_dir(paths.out.parent)
    if paths.replaced.exists():
        shutil.rmtree(paths.replaced)
