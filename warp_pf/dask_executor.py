"""Dask distributed executor: one task per batch, written to RESULTS_DIR by the task itself.

``run.executor = "dask"`` with either ``run.scheduler = "tcp://host:8786"`` (an existing
cluster, e.g. started by dask-jobqueue on SLURM) or ``run.workers = K`` (a LocalCluster of
K single-threaded worker processes; with CUDA, worker k is pinned to GPU k mod #GPUs).

A task is :func:`warp_pf.sweep.run_batch`: idempotent and checkpointed, so a lost
worker only loses its batch's progress since the last checkpoint; Dask reschedules
the task (``retries``) and the rerun resumes from that checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd


def _device_for_worker(device: str) -> str:
    """Spread workers over the GPUs of their host: worker k takes cuda:(k mod #GPUs).

    Only the default device (``cuda:0``, what ``auto`` and ``cuda`` resolve to) is
    spread; an explicit other ``cuda:N`` is honoured as given.
    """
    if device != "cuda:0":
        return device
    import warp as wp

    from .simulator import init_warp

    init_warp()
    n = wp.get_cuda_device_count()
    if n <= 1:
        return device
    try:
        from distributed import get_worker

        name = get_worker().name
        k = int(name) if str(name).isdigit() else abs(hash(str(name)))
    except (ImportError, ValueError):
        return device
    return f"cuda:{k % n}"


def _task(cfg: dict, spec, out: str, device: str) -> pd.DataFrame:
    from .sweep import run_batch

    return run_batch(cfg, spec, out, _device_for_worker(device))


class DaskExecutor:
    """Run batches as Dask tasks on an existing scheduler or a LocalCluster."""

    def __init__(self, scheduler: str = "", workers: int = 0, client=None, retries: int = 3):
        self.scheduler, self.workers, self.client, self.retries = scheduler, workers, client, retries

    def _client(self):
        from distributed import Client, LocalCluster

        if self.client is not None:
            return self.client, None
        if self.scheduler:
            return Client(self.scheduler), None
        cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        return Client(cluster), cluster

    def run(self, cfg: dict, batches: list, out: Path, device: str) -> list[pd.DataFrame]:
        from distributed import as_completed

        client, cluster = self._client()
        try:
            futs = [
                client.submit(
                    _task,
                    cfg,
                    b,
                    str(out),
                    device,
                    key=f"warp_pf-batch-{b.id}-{Path(out).name}",
                    retries=self.retries,
                    pure=False,
                )
                for b in batches
            ]
            done = 0
            for f in as_completed(futs):
                done += 1
                f.result()
                print(f"[dask] {done}/{len(futs)} batches finished", flush=True)
            return [f.result() for f in futs]
        finally:
            if self.client is None:
                client.close()
                if cluster is not None:
                    cluster.close()
