"""Result files written so that a crash never leaves a partial one: atomic writes, checksums, npz.

Every file is written under a temporary name in its final directory, synced and
renamed, with the permissions an ordinary ``open`` would give (``0o666 & ~umask``);
checkpoints and segments are npz files whose SHA-256 is recorded beside them and
verified on load.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import shutil
import tempfile
import threading
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from .paths import FileRefused, check_regular

_umask_lock = threading.Lock()


def current_umask() -> int:
    """The process umask (read without changing it for longer than a moment)."""
    with _umask_lock:
        old = os.umask(0o022)
        os.umask(old)
    return old


def file_mode() -> int:
    """Mode of a newly created result file: what ``open(path, "w")`` would give."""
    return 0o666 & ~current_umask()


@contextmanager
def temporary(path: Path, suffix: str):
    """A temporary file next to ``path`` (same file system), renamed to ``path`` on success."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        os.fchmod(fd, file_mode())  # mkstemp creates 0600; results are meant to be shared like any file
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            raise DiskFull(e.errno, path) from None
        raise


class DiskFull(OSError):
    """A write that found no space (ENOSPC, EDQUOT): names the file it was writing and the space left where
    it goes; the partial file is already removed."""

    def __init__(self, err: int, path: Path):
        try:
            free = f"{shutil.disk_usage(path.parent).free / 2**20:.1f} MiB free"
        except OSError:
            free = "free space unknown"
        why = "no space left on the device" if err == errno.ENOSPC else "the disk quota is exceeded"
        super().__init__(err, f"{why} writing {path} ({free} in {path.parent}; the partial file is removed)")
        self.filename = None  # the message names it already

    def __str__(self) -> str:
        return self.strerror


@contextmanager
def atomic_open(path: str | os.PathLike):
    """A binary file that appears at ``path`` only once it is completely written and synced."""
    path = Path(path)
    with temporary(path, ".tmp") as (fd, _tmp):
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path) as f:
        f.write(data)


def atomic_write_json(path: str | os.PathLike, obj, indent: int | None = 1) -> None:
    """``obj`` as JSON (NumPy scalars and arrays converted); ``indent=None`` for long numeric series.

    Floats are written with Python's shortest round-trip repr, so reading the file back
    gives the same bits (NaN and ±inf as the JSON extensions ``NaN``/``Infinity``).
    """
    atomic_write_bytes(path, json_bytes(obj, indent))


def json_bytes(obj, indent: int | None = 1) -> bytes:
    """What :func:`atomic_write_json` writes for ``obj``."""
    return (json.dumps(obj, indent=indent, sort_keys=True, default=jsonable) + "\n").encode()


#: columns computed from the config's decimal inputs (d, Pe and the model's constants): known to 15
#: significant digits, so a CSV writes them there (v0 = Pe·D_r·R = 0.0012, not 0.0012000000000000001)
PARAMETER_COLUMNS = ("d", "Pe", "alpha", "K", "v0")


def atomic_write_csv(path: str | os.PathLike, df: pd.DataFrame) -> None:
    """A table with every measured float at full precision (shortest repr that reads back to the same
    bits) and the :data:`PARAMETER_COLUMNS` at the 15 digits of the inputs they come from."""
    atomic_write_bytes(path, csv_bytes(df))


def csv_bytes(df: pd.DataFrame) -> bytes:
    """What :func:`atomic_write_csv` writes for ``df`` (so a table can be compared with the file it should be)."""
    df = df.copy()
    for c in PARAMETER_COLUMNS:
        if c in df and pd.api.types.is_float_dtype(df[c]):
            df[c] = [float(f"{x:.15g}") for x in df[c]]
    return df.to_csv(index=False).encode()


def sync_dir(path: str | os.PathLike) -> None:
    """Make the renames in a directory durable (a crash after they return keeps them)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 24) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _savez_deflated(f, arrays: dict) -> None:
    """An ``.npz`` (what ``np.load`` reads) with every array deflated at zlib level 1: fast enough for a
    checkpoint every few seconds of GPU time, and most of what deflate can gain on these fields."""
    with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as z:
        for name, a in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(a), allow_pickle=False)


def atomic_save_npz(path: str | os.PathLike, compress: bool = True, **arrays) -> str:
    """Write an ``.npz`` atomically (deflated unless ``compress=False``); returns the SHA-256 of the file as
    written (for later verification)."""
    path = Path(path)
    with temporary(path, ".tmp") as (fd, tmp):
        with os.fdopen(fd, "w+b") as f:
            if compress:
                _savez_deflated(f, arrays)
            else:
                np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
            f.seek(0)
            h = hashlib.sha256()
            while block := f.read(1 << 24):
                h.update(block)
    return h.hexdigest()


def load_verified_npz(path: str | os.PathLike, sha256: str) -> dict:
    """All arrays of an ``.npz`` whose SHA-256 must be ``sha256``; raises ``ValueError`` if the file
    is missing, changed or unreadable."""
    try:
        check_regular(path)  # a FIFO would block the read, a device never end
        data = Path(path).read_bytes()
    except FileRefused as e:
        raise ValueError(f"{Path(path).name} {e}") from None
    except OSError as e:
        raise ValueError(f"{Path(path).name}: cannot be read ({e.strerror or e})") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise ValueError(f"{Path(path).name}: contents differ from what was written (checksum mismatch)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:  # any decoding failure means the file is unusable
        raise ValueError(f"{Path(path).name}: unreadable ({type(e).__name__}: {e})") from None


def jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))
