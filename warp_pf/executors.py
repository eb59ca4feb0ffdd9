"""Where batches run: in this process (``local``) or on a Dask cluster (``dask``).

An executor takes the planned batches and returns their replica tables.  Every
batch writes its own results (atomically, idempotently) through
:func:`warp_pf.sweep.run_batch`, so an executor only has to call it somewhere and
may call it again after a failure: a rerun picks up the batch's last checkpoint.
Adding an engine means adding one class with a ``run`` method.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import pandas as pd


class Executor(Protocol):
    def run(self, cfg: dict, batches: list, out: Path, device: str) -> list[pd.DataFrame]: ...


class LocalExecutor:
    """Batches one after the other, in this process, with a progress bar."""

    def run(self, cfg: dict, batches: list, out: Path, device: str) -> list[pd.DataFrame]:
        from .sweep import Progress, run_batch

        pr = cfg["protocol"]
        steps = pr["relax_steps"] + pr["equilibrate_steps"] + pr["production_steps"]
        tables = []
        L = cfg["numerics"]["L"]
        for b in batches:
            bar = Progress(steps, b.B * b.n**2 * L * L, f"batch {b.id + 1}/{len(batches)} (N={b.n**2}, B={b.B})")
            try:
                tables.append(run_batch(cfg, b, out, device, progress=bar))
            finally:
                bar.close()
        return tables


def make_executor(cfg: dict) -> Executor:
    kind = cfg["run"]["executor"]
    if kind == "local":
        return LocalExecutor()
    if kind == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor(cfg["run"]["scheduler"], cfg["run"]["workers"])
    raise ValueError(kind)
