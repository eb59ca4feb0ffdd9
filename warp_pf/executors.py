"""Where batches run: in this process (``local``) or on a Dask cluster (``dask``).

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

from pathlib import Path
from typing import Protocol

from .batch import BatchResult, batch_turns
from .config import Sweep
from .progress import Progress
from .turns import interleave


class Executor(Protocol):
    def open(self) -> None: ...

    def run(
        self, cfg: Sweep, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]: ...

    def close(self) -> None: ...


class LocalExecutor:
    """Batches in this process, each with a progress bar: one after the other, or with
    ``run.concurrent = k`` up to k at once in turns (:func:`warp_pf.turns.interleave`), each on a
    CUDA stream of its own, so batches too small to fill the card share it."""

    def __init__(self, concurrent: int = 1):
        self.concurrent = int(concurrent)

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
                label = f"batch {b.id} ({b.id + 1} of {len(batches)}; N={b.n**2}, L={b.L}, B={b.B})"
                bar = Progress(steps, b.B * b.n**2 * b.L**2, label, position=b.id % k if k > 1 else None)
                try:
                    res = yield from batch_turns(cfg, b, out, device, progress=bar, deadline=deadline, stream=k > 1)
                finally:
                    bar.close()
                stopped = stopped or res.action == "stopped"
                return res

            return turns

        return interleave([task(b) for b in batches], k)


def make_executor(cfg: Sweep) -> Executor:
    kind = cfg.run.executor
    if kind == "local":
        return LocalExecutor(cfg.run.concurrent)
    if kind == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor(cfg.run.scheduler, cfg.run.workers)
    raise ValueError(kind)
