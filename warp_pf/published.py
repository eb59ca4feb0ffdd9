"""The tables a RESULTS_DIR publishes, as one sealed set: ``config.json``, ``points.csv``, ``replicas.csv``,
``batches.csv`` and ``seal.json``, replaced together so that a kill at any moment leaves the old set or the new
one, never a mixture.

**The seal.**  ``seal.json`` records, for each file of the set, its size and SHA-256 (:func:`seal_document`),
with what computed it (the config hash, the [analysis] settings and rules, the code version).  It is written
last in the set, so a set whose seal is missing or disagrees is not what a sweep or a merge published
(``python -m warp_pf.verify`` checks it, :func:`seal_problems`).

**One switch.**  A sweep's RESULTS_DIR holds its set in a generation directory ``.published-N/``; the names at
its top are relative symbolic links through one pointer, ``points.csv → .published/points.csv``, and
``.published → .published-N`` names the current generation.  :func:`publish` writes the new set into
``.published-(N+1)/`` (each file atomically, the seal last), then replaces the pointer with one ``rename``
(:func:`_switch`), which POSIX makes atomic: every name switches at once.  Before the first switch of a
RESULTS_DIR written by an older warp_pf (plain files at the top) or copied with its links followed, the
files a reader sees are first given a generation of their own, as they are, and each name is made a link
into it — every step there leaves the same bytes visible (:func:`_links_in_place`).  Generations the pointer
does not name are removed afterwards (:func:`tidy`, also at a sweep's start: what a kill left).

Where the file system has no symbolic links, the files are written in place one after another, the seal last
(a kill between them leaves a mixture that the seal then disagrees with).  A merge's output is a directory
swapped in whole (:mod:`warp_pf.merge_output`): there the set is plain files and the seal (:func:`write_plain`).
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
from pathlib import Path

from .files import atomic_write_bytes, json_bytes, sync_dir
from .paths import FileRefused, load_json, read_regular

SET = ("config.json", "points.csv", "replicas.csv", "batches.csv")
SEAL = "seal.json"
SEAL_FORMAT = 1
POINTER = ".published"
_GENERATION = re.compile(r"\.published-(\d+)")
_NO_LINKS = (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


def seal_document(files: dict[str, bytes], about: dict) -> dict:
    """The seal of a set: ``about`` (what computed it) and each file's size [bytes] and SHA-256."""
    return {
        "format": SEAL_FORMAT,
        **about,
        "files": {n: {"size": len(b), "sha256": hashlib.sha256(b).hexdigest()} for n, b in sorted(files.items())},
    }


def write_plain(out: Path, files: dict[str, bytes], about: dict) -> None:
    """The set as plain files in ``out`` (a merge's build directory, swapped in whole): each atomically, the seal
    last."""
    for name, data in files.items():
        atomic_write_bytes(out / name, data)
    atomic_write_bytes(out / SEAL, json_bytes(seal_document(files, about)))


# ---------------------------------------------------------------------- the sweep's set: generations and a pointer
def _generations(out: Path) -> dict[int, Path]:
    found = {}
    for p in out.iterdir() if out.is_dir() else ():
        m = _GENERATION.fullmatch(p.name)
        if m and p.is_dir() and not p.is_symlink():
            found[int(m.group(1))] = p
    return found


def current(out: Path) -> Path | None:
    """The generation directory the pointer names (None: no pointer, or one that names no generation)."""
    pointer = out / POINTER
    if not pointer.is_symlink():
        return None
    target = os.readlink(pointer)
    if not _GENERATION.fullmatch(target) or not (out / target).is_dir():
        return None
    return out / target


def _is_link(out: Path, name: str) -> bool:
    p = out / name
    return p.is_symlink() and os.readlink(p) == f"{POINTER}/{name}"


def _replace_with_link(path: Path, target: str) -> None:
    tmp = path.with_name(f".{path.name}.link.tmp")
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, path)


def _switch(out: Path, generation: Path) -> None:
    """Point ``.published`` at ``generation``: one rename, so every link through it moves at once."""
    _replace_with_link(out / POINTER, generation.name)
    sync_dir(out)


def _new_generation(out: Path) -> Path:
    taken = _generations(out)
    n = max(taken, default=0) + 1
    gen = out / f".published-{n}"
    gen.mkdir()
    return gen


def _links_in_place(out: Path, names: list[str]) -> None:
    """Make every name of the set a link through the pointer, without changing what a reader sees: where one is
    not yet such a link (plain files of an older warp_pf, a copy that followed the links) or the pointer is
    missing, what is visible now is first given a generation of its own and the pointer set to it."""
    if all(_is_link(out, n) for n in names) and current(out) is not None:
        return
    pointer = out / POINTER
    if pointer.exists() and not pointer.is_symlink():  # a copy made the pointer a directory: aside, tidied later
        n = max(_generations(out), default=0) + 1
        os.rename(pointer, out / f".published-{n}")
    seen = _new_generation(out)
    for name in names:
        p = out / name
        if p.is_file():  # what a reader sees under that name now (through a link too)
            try:
                os.link(p, seen / name)
            except OSError:
                shutil.copy2(p, seen / name)
    sync_dir(seen)
    _switch(out, seen)
    for name in names:
        if not _is_link(out, name):
            _replace_with_link(out / name, f"{POINTER}/{name}")
    sync_dir(out)


def publish(out: Path, files: dict[str, bytes], about: dict) -> None:
    """Replace the set in the RESULTS_DIR ``out`` by ``files`` and their seal, in one switch (the module doc).
    Called under the sweep's lock."""
    out = Path(out)
    names = [*files, SEAL]
    try:
        _links_in_place(out, names)
    except OSError as e:
        if e.errno not in _NO_LINKS:
            raise
        return _publish_in_place(out, files, about)  # no symbolic links here
    gen = _new_generation(out)
    write_plain(gen, files, about)
    sync_dir(gen)
    _switch(out, gen)
    tidy(out)


def _publish_in_place(out: Path, files: dict[str, bytes], about: dict) -> None:
    for name in [*files, SEAL]:
        if (out / name).is_symlink():
            os.unlink(out / name)
    write_plain(out, files, about)


def tidy(out: Path) -> None:
    """Remove the generations the pointer does not name and the links a kill left half made (under the lock)."""
    keep = current(out)
    for gen in _generations(out).values():
        if gen != keep:
            shutil.rmtree(gen, ignore_errors=True)
    for tmp in out.glob(".*.link.tmp"):
        if tmp.is_symlink():
            tmp.unlink()


# ---------------------------------------------------------------------- checking a seal
def read_seal(out: Path) -> dict | None:
    """``seal.json`` of ``out`` (None: there is none); ``FileRefused`` when it cannot be read as one."""
    try:
        seal = load_json(out / SEAL, 16 << 20)
    except FileNotFoundError:
        return None
    except OSError as e:
        raise FileRefused(f"is unreadable ({e.strerror or e})") from None
    if not isinstance(seal, dict) or seal.get("format") != SEAL_FORMAT or not isinstance(seal.get("files"), dict):
        raise FileRefused(f"is not a seal of format {SEAL_FORMAT}")
    return seal


def seal_problems(out: Path, seal: dict, names=SET) -> list[str]:
    """How the files of ``out`` differ from their seal: each of ``names`` must be listed, present, of its size
    and SHA-256 (a predicate for each file, '' if none differs)."""
    problems = []
    listed = seal["files"]
    for name in names:
        rec = listed.get(name)
        if not isinstance(rec, dict) or not isinstance(rec.get("sha256"), str):
            problems.append(f"{name} is not in seal.json (a seal lists every file of the set)")
            continue
        try:
            data = read_regular(out / name, 1 << 34)
        except FileNotFoundError:
            problems.append(f"{name} is missing (seal.json lists it)")
            continue
        except (OSError, FileRefused) as e:
            problems.append(f"{name} {e.strerror if isinstance(e, OSError) else e}")
            continue
        if len(data) != rec.get("size") or hashlib.sha256(data).hexdigest() != rec["sha256"]:
            problems.append(
                f"{name} differs from what seal.json records ({len(data)} bytes, {rec.get('size')} sealed): edited "
                "or damaged"
            )
    return problems
