"""The command lines' shared parts: exit codes, SIGTERM, the results lock and the output-path check.

``python -m warp_pf.sweep``, ``python -m warp_pf.merge`` and the SLURM entry (``ensembles/slurm_dask.py``) share
them, so a refusal, a lock held by another process or a ``timeout`` reads and exits the same in each.

This module imports the standard library only (and :mod:`warp_pf.errors`) at import time: the sweep and the merge
import it first and install :func:`exit_early_on_sigterm` before their own imports (NumPy, pandas, Warp: about a
second), so a job killed while it starts still says so and exits 143.  What a sweep's output directory may
hold is the sweep's rule (:func:`warp_pf.resumable.check_contents`, given to :func:`check_output_path`).
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ConfigError
from .paths import existing_ancestor

#: 0 done; 1 an I/O error (rerun to resume); 2 refused before anything was written; 3 ran to the end, but
#: something asked for is missing or needs attention (listed); 4 stopped on time (--stop-after); 130 Ctrl-C;
#: 143 SIGTERM (what ``timeout`` and SLURM send)
EXIT_OK, EXIT_ERROR, EXIT_REFUSED, EXIT_INCOMPLETE, EXIT_STOPPED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


# ---------------------------------------------------------------------- SIGTERM
def exit_early_on_sigterm(before: str) -> None:
    """While the command line starts (its imports, before it installs :func:`sigterm_raises`): SIGTERM prints
    ``terminated (SIGTERM) before <before>`` and exits 143."""

    def handler(signum, frame):
        print(f"terminated (SIGTERM) before {before}", file=sys.stderr)
        raise SystemExit(EXIT_TERMINATED)

    signal.signal(signal.SIGTERM, handler)


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``timeout`` and SLURM send): handled like Ctrl-C."""


def _raise_terminated(signum, frame):
    raise Terminated


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` inside the block (the handler before it is put back after)."""
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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
    def take(cls, out: Path, path: Path, busy: Callable[[str], str], argv: list[str] | None = None) -> ResultsLock:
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


# ---------------------------------------------------------------------- output directory
def check_output_path(out: Path, contents: Callable[[Path], None] | None = None) -> None:
    """Refuse an output path that cannot be a RESULTS_DIR (writes nothing): a file, a path below a file, a
    directory this user cannot write in.  ``contents(out)``, for a directory that exists, refuses what it holds
    before anything is written there (the sweep's rule, :func:`warp_pf.resumable.check_contents`; a merge checks
    its --out under its lock instead)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"run.output = {str(out)!r} is a file, not a directory")
    anc = existing_ancestor(out)
    if not anc.is_dir():
        raise ConfigError(f"run.output = {str(out)!r}: {anc} is a file, so the directory cannot be created")
    if contents is not None and out.is_dir():  # before the probe below: nothing is written into one not ours
        contents(out)
    try:  # os.access is not enough (root, read-only mounts, /proc): try it
        fd, probe = tempfile.mkstemp(dir=anc, prefix=".warp_pf-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ConfigError(f"run.output = {str(out)!r}: cannot write in {anc} ({e.strerror or e})") from None
