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

from .batch import BatchResult, run_batch
from .progress import Progress


class Executor(Protocol):
    def open(self) -> None: ...

    def run(
        self, cfg: dict, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]: ...

    def close(self) -> None: ...


class LocalExecutor:
    """Batches one after the other, in this process, with a progress bar."""

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def run(self, cfg: dict, batches: list, out: Path, device: str, deadline: float | None = None) -> list[BatchResult]:
        pr = cfg["protocol"]
        steps = pr["relax_steps"] + pr["equilibrate_steps"] + pr["production_steps"]
        results = []
        for b in batches:
            label = f"batch {b.id + 1}/{len(batches)} (N={b.n**2}, L={b.L}, B={b.B})"
            bar = Progress(steps, b.B * b.n**2 * b.L**2, label)
            try:
                results.append(run_batch(cfg, b, out, device, progress=bar, deadline=deadline))
            finally:
                bar.close()
        return results


def make_executor(cfg: dict) -> Executor:
    kind = cfg["run"]["executor"]
    if kind == "local":
        return LocalExecutor()
    if kind == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor(cfg["run"]["scheduler"], cfg["run"]["workers"])
    raise ValueError(kind)
