"""Paths and files from outside (standard library only, like :mod:`warp_pf.errors`): where a directory that is
still to be made would live, and files read as a hostile user may have made them.

Every JSON document warp_pf reads from a RESULTS_DIR (config.json, plan.json, the tables, merge.json, the
checkpoint records) goes through :func:`load_json`: a FIFO, a device, a socket or a loop of symbolic links is
refused before it is opened (a FIFO would block the reader, ``/dev/zero`` never end), a file larger than
:data:`MAX_JSON_BYTES` before it is read, and a document nested deeper than :data:`MAX_NESTING` before anything
recurses through it — each with one line (:class:`FileRefused`), never a hang or a traceback.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path


def existing_ancestor(p: Path) -> Path:
    """``p`` or its nearest existing parent (where a directory to be made would live)."""
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def is_link_loop(p: str | os.PathLike) -> bool:
    """Whether ``p`` is (or passes through) a loop of symbolic links, which nothing can open or resolve."""
    try:
        os.stat(p)
    except OSError as e:
        return e.errno == errno.ELOOP
    return False


# ---------------------------------------------------------------------- files that may be hostile
#: levels of arrays and tables any file warp_pf reads may nest (its own use at most 4: a table's rows, a plan's
#: batches' lists, a config's points); deeper is refused before anything recurses through it
MAX_NESTING = 32
#: the largest JSON document warp_pf reads (a table or plan.json of a large sweep is a few MiB)
MAX_JSON_BYTES = 256 << 20


class FileRefused(ValueError):
    """A file that is refused before (or instead of) being parsed: not a regular file, a loop of symbolic links,
    too large, nested too deeply or not JSON.  The message is a predicate for the file's name
    (``f"{path.name} {e}"``)."""


_KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a directory",
}


def _kind(mode: int) -> str:
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def check_regular(path: str | os.PathLike) -> os.stat_result:
    """The ``os.stat`` of ``path``, refused with :class:`FileRefused` unless it is a regular file (a FIFO would
    block the reader, a device never end) and its symbolic links resolve (a loop); ``FileNotFoundError`` if it
    does not exist.  Nothing is opened."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise FileRefused("is a loop of symbolic links") from None
        raise
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(f"is {_kind(st.st_mode)}, not a regular file")
    return st


def read_regular(path: str | os.PathLike, limit: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them (:class:`FileRefused` otherwise, and for
    what :func:`check_regular` refuses); opened without blocking, and checked again once open, so a FIFO put in
    its place between the check and the open is refused too."""
    check_regular(path)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"is {_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise FileRefused(f"is {st.st_size} bytes, more than the {limit} a warp_pf file may hold")
        chunks, n = [], 0
        while n <= limit:  # a file that grows while it is read (or a /proc file of size 0) stops at the limit
            block = os.read(fd, min(1 << 20, limit + 1 - n))
            if not block:
                break
            chunks.append(block)
            n += len(block)
        if n > limit:
            raise FileRefused(f"holds more than the {limit} bytes a warp_pf file may hold")
        return b"".join(chunks)
    finally:
        os.close(fd)


def nesting_depth(obj, limit: int = MAX_NESTING) -> int:
    """How deeply lists and dicts nest in ``obj`` (0: a scalar), counted without recursion and stopping at
    ``limit + 1`` (so a hostile document costs no more than its size)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            o = list(o.values())
        if isinstance(o, list | tuple):
            deepest = max(deepest, d)
            if d > limit:
                return d
            stack.extend((x, d + 1) for x in o)
    return deepest


def check_nesting(obj, limit: int = MAX_NESTING) -> None:
    """:class:`FileRefused` when ``obj`` nests lists or dicts deeper than ``limit`` levels."""
    if nesting_depth(obj, limit) > limit:
        raise FileRefused(f"nests arrays or tables deeper than {limit} levels")


def parse_json(text: str | bytes):
    """JSON text parsed, refused (:class:`FileRefused`) when it is not JSON, not UTF-8, or nests deeper than
    :data:`MAX_NESTING` (the parser's recursion is cut before it reaches Python's limit)."""
    try:
        obj = json.loads(text)
    except RecursionError:
        raise FileRefused(f"nests arrays or tables deeper than {MAX_NESTING} levels") from None
    except UnicodeDecodeError:
        raise FileRefused("is unreadable (not UTF-8 text)") from None
    except ValueError as e:
        raise FileRefused(f"is unreadable (not JSON: {e})") from None
    check_nesting(obj)
    return obj


def load_json(path: str | os.PathLike, limit: int = MAX_JSON_BYTES):
    """A JSON file read as :func:`read_regular` reads it and parsed as :func:`parse_json` parses it."""
    return parse_json(read_regular(path, limit))
