"""Where batches run: in this process (``local``), in worker processes on the CPU (``local`` with
``run.processes`` > 1, the CPU default when there are several cores), or on a Dask cluster (``dask``).

An executor takes the planned batches and runs each through :func:`warp_pf.batch.run_batch`,
which writes the batch's results itself (atomically, idempotently), so an executor only
has to call it somewhere and may call it again after a failure: a rerun picks up the
batch's last checkpoint.  The tables are then built from the files
(:func:`warp_pf.tables.finish`), whatever ran the batches.  Adding an engine means adding
one class with ``open``, ``run`` and ``close`` (``run`` passes the ``deadline`` of ``--stop-after``
on to every batch, which checkpoints and stops before it); this module depends on the batch module
only, never on the CLI.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

from .batch import batch_turns, run_batch
from .config import Sweep, reload
from .progress import Progress
from .resources import run_processes
from .results import ResultsDir
from .rows import BatchResult
from .simulator import CPU_THREADS_ENV
from .turns import interleave


class Executor(Protocol):
    def open(self) -> None: ...

    def run(
        self, cfg: Sweep, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]: ...

    def close(self) -> None: ...


@contextmanager
def every_core(device: str) -> Iterator[None]:
    """On the CPU, simulators made here run their steps on every core they have work for
    (``WARP_PF_CPU_THREADS = auto``, :func:`warp_pf.simulator.resolve_threads`), unless the variable is
    set already: batches run in this process one at a time, so one batch may take them all.  The
    threads give the one-thread results bit for bit."""
    if device != "cpu" or CPU_THREADS_ENV in os.environ:
        yield
        return
    os.environ[CPU_THREADS_ENV] = "auto"
    try:
        yield
    finally:
        os.environ.pop(CPU_THREADS_ENV, None)


def _label(spec, n_batches: int) -> str:
    return f"batch {spec.id} ({spec.id + 1} of {n_batches}; N={spec.n**2}, L={spec.L}, B={spec.B})"


#: what a batch's first line says while it is built (the first run of a configuration compiles its kernels)
START_NOTE = "building its replicas (the first run of a subdomain size compiles its kernels first)"


def _announce(bar: Progress, out, spec) -> None:
    """The first line of a batch that will be built: not of one whose finished table is there (reused once
    checked; a table that fails its checks is recomputed without this line)."""
    if not ResultsDir(out).batch(spec.id).table.exists():
        bar.start(START_NOTE)


class LocalExecutor:
    """Batches in this process, each with a progress bar: one after the other, or with
    ``run.concurrent = k`` up to k at once in turns (:func:`warp_pf.turns.interleave`), each on a
    CUDA stream of its own, so batches too small to fill the card share it.  ``planned``: each batch's
    estimated seconds (:attr:`warp_pf.cost_model.Estimate.per_batch`), which its first progress line
    corrects.  On the CPU a batch's steps run on every core (:func:`every_core`)."""

    def __init__(self, concurrent: int = 1, planned: dict[int, float] | None = None):
        self.concurrent = int(concurrent)
        self.planned = dict(planned or {})

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def run(
        self, cfg: Sweep, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]:
        steps = cfg.protocol.total_steps
        k = min(self.concurrent, max(len(batches), 1))
        stopped = False  # a batch stopped on time (--stop-after): the ones not started wait for the resume

        def task(b):
            def turns():
                nonlocal stopped
                if stopped:
                    return BatchResult(b.id, "not started")
                bar = Progress(
                    steps,
                    b.B * b.n**2 * b.L**2,
                    _label(b, len(batches)),
                    position=b.id % k if k > 1 else None,
                    planned=self.planned.get(b.id),
                )
                if not bar.tty:
                    _announce(bar, out, b)
                try:
                    res = yield from batch_turns(cfg, b, out, device, progress=bar, deadline=deadline, stream=k > 1)
                finally:
                    bar.close()
                stopped = stopped or res.action == "stopped"
                return res

            return turns

        with every_core(device):
            return interleave([task(b) for b in batches], k)


def _batch_in_process(
    raw: dict, spec, out: str, deadline: float | None, n_batches: int, planned: float | None = None
) -> BatchResult:
    """One batch in a worker process, with plain progress lines (bars of several processes would garble).

    The sweep travels as its resolved table (``Sweep.raw``, plain JSON types) and is resolved again
    here: the typed Sweep holds read-only mappings that do not pickle."""
    import sys

    # one thread a worker: the workers share the cores (a WARP_PF_CPU_THREADS of the parent is not theirs)
    os.environ[CPU_THREADS_ENV] = "1"
    cfg = reload(raw)
    bar = Progress(
        cfg.protocol.total_steps,
        spec.B * spec.n**2 * spec.L**2,
        _label(spec, n_batches),
        stream=sys.stderr,
        tty=False,
        planned=planned,
    )
    _announce(bar, out, spec)
    return run_batch(cfg, spec, out, "cpu", progress=bar, deadline=deadline)


class ProcessExecutor:
    """Batches on the CPU in ``processes`` worker processes at once, each on one thread (one core).
    Each worker runs :func:`warp_pf.batch.run_batch`, which
    writes its batch's files itself, atomically: the tables are bitwise those of a sequential run,
    and a killed sweep resumes as any other.  Workers are started fresh (``spawn``), never forked
    from a process that has Warp loaded."""

    def __init__(self, processes: int, planned: dict[int, float] | None = None):
        self.processes = int(processes)
        self.pool = None
        self.planned = dict(planned or {})

    def open(self) -> None:
        pass

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None

    def run(
        self, cfg: Sweep, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        k = min(self.processes, max(len(batches), 1))
        self.pool = ProcessPoolExecutor(max_workers=k, mp_context=mp.get_context("spawn"))
        try:
            # the largest first, so the last to finish is a small one
            order = sorted(batches, key=lambda b: -b.B * b.N * b.L**2)
            futures = {
                b.id: self.pool.submit(
                    _batch_in_process, cfg.raw, b, str(out), deadline, len(batches), self.planned.get(b.id)
                )
                for b in order
            }
            print(
                f"started {k} worker process(es) for {len(batches)} batch(es); each says when it starts",
                file=sys.stderr,
                flush=True,
            )
            return [futures[b.id].result() for b in batches]
        except BaseException:
            # Ctrl-C / SIGTERM: the workers (which got Ctrl-C too, or are ended here) keep their last checkpoints
            for p in list(getattr(self.pool, "_processes", {}).values()):
                p.terminate()
            raise
        finally:
            self.close()


def make_executor(
    cfg: Sweep, device: str = "cuda", batches: list | None = None, planned: dict[int, float] | None = None
) -> Executor:
    """The executor of ``cfg`` (``planned``: each batch's estimated seconds, for its first progress line)."""
    kind = cfg.run.executor
    if kind == "local":
        p = run_processes(cfg, device, batches or [])
        return ProcessExecutor(p, planned) if p > 1 else LocalExecutor(cfg.run.concurrent, planned)
    if kind == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor(cfg.run.scheduler, cfg.run.workers)
    raise ValueError(kind)
