"""Dask distributed executor: one task per batch, written to RESULTS_DIR by the task itself.

``run.executor = "dask"`` with either ``run.scheduler = "tcp://host:8786"`` (an existing
cluster, e.g. started by dask-jobqueue on SLURM) or ``run.workers = K`` (a LocalCluster of
K single-threaded worker processes; with CUDA, worker k is pinned to GPU k mod #GPUs).

A task is :func:`warp_pf.batch.run_batch`: idempotent and checkpointed, so a lost
worker only loses its batch's progress since the last checkpoint; Dask reschedules
the task (``retries``) and the rerun resumes from that checkpoint.  Task keys carry the
batch's manifest id and the output path, so two sweeps on one scheduler never share a key.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .batch import run_batch
from .config import Sweep
from .identity import manifest, manifest_id
from .params import ConfigError
from .rows import BatchResult
from .warp_runtime import init_warp


def _device_for_worker(device: str) -> str:
    """Spread workers over the GPUs of their host: worker k takes cuda:(k mod #GPUs).

    Only the default device (``cuda:0``, what ``auto`` and ``cuda`` resolve to) is
    spread; an explicit other ``cuda:N`` is honoured as given.
    """
    if device != "cuda:0":
        return device
    import warp as wp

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


def _task(cfg: Sweep, spec, out: str, device: str, deadline: float | None = None) -> BatchResult:
    return run_batch(cfg, spec, out, _device_for_worker(device), deadline=deadline)


class DaskExecutor:
    """Run batches as Dask tasks on an existing scheduler or a LocalCluster."""

    def __init__(self, scheduler: str = "", workers: int = 0, client=None, retries: int = 3, timeout: float = 30):
        self.scheduler, self.workers, self.retries, self.timeout = scheduler, workers, retries, timeout
        self.client, self._own, self._cluster = client, False, None

    def open(self) -> None:
        """Connect (or start the LocalCluster); refuses with a message if the scheduler cannot be reached."""
        if self.client is not None:
            return
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("run.executor = 'dask' needs the dask extra: pip install -e '.[dask]'") from None
        try:
            if self.scheduler:
                self.client = Client(self.scheduler, timeout=self.timeout)
            else:
                self._cluster = LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None
                )
                self.client = Client(self._cluster)
        except (OSError, TimeoutError) as e:
            raise ConfigError(
                f"run.scheduler = {self.scheduler!r} cannot be reached ({type(e).__name__}: {e})"
                if self.scheduler
                else f"the LocalCluster of run.workers = {self.workers} did not start ({e})"
            ) from None
        self._own = True

    def close(self) -> None:
        if self._own and self.client is not None:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()
            self.client, self._cluster, self._own = None, None, False

    def run(
        self, cfg: Sweep, batches: list, out: Path, device: str, deadline: float | None = None
    ) -> list[BatchResult]:
        from distributed import as_completed

        opened_here = self.client is None
        self.open()
        where = hashlib.sha256(str(Path(out).absolute()).encode()).hexdigest()[:8]
        try:
            futs = [
                self.client.submit(
                    _task,
                    cfg,
                    b,
                    str(out),
                    device,
                    deadline,
                    key=f"warp_pf-batch-{b.id}-{manifest_id(manifest(cfg, b))}-{where}",
                    retries=self.retries,
                    pure=False,
                )
                for b in batches
            ]
            done = 0
            for f in as_completed(futs):
                done += 1
                res = f.result()
                for m in res.messages:
                    print(f"[dask] batch {res.id}: {m}", flush=True)
                print(f"[dask] {done}/{len(futs)} batches finished", flush=True)
            return [f.result() for f in futs]
        finally:
            if opened_here:
                self.close()
