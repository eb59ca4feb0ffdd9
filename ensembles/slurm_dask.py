"""Run a sweep on a SLURM cluster: one GPU per job, Dask workers started by dask-jobqueue.

    pip install -e ".[slurm]"
    python ensembles/slurm_dask.py ensembles/paper_n100.toml --jobs 8 --walltime 04:00:00

Each SLURM job holds one GPU and runs one single-threaded Dask worker.  Workers are
retired before the job's wall time (``--lifetime``), so a batch that is cut off
resumes from its last checkpoint on the next worker: keep
``protocol.checkpoint_every`` well under what a GPU does in the lifetime (the bench
figure in docs/performance.md gives steps/s).  Results land in ``run.output``, which must be
on a file system that every node sees.
"""

from __future__ import annotations

import argparse
import sys

from dask_jobqueue import SLURMCluster
from distributed import Client

from warp_pf.cli import EXIT_REFUSED
from warp_pf.dask_executor import DaskExecutor
from warp_pf.errors import ConfigError
from warp_pf.sweep import load_sweep, run_sweep, setup


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("--jobs", type=int, default=4, help="SLURM jobs = GPUs = Dask workers")
    p.add_argument("--partition", default="gpu")
    p.add_argument("--account", default=None)
    p.add_argument("--walltime", default="04:00:00")
    p.add_argument("--lifetime", default="3h45m", help="retire workers before the wall time")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--new-run", action="store_true", help="move an existing run with another config aside")
    a = p.parse_args(argv)
    # the batches run on the SLURM workers (one GPU each), not on this login node
    remote = [("run.device", "cuda:0"), ("run.executor", "dask"), ("run.scheduler", "slurm"), ("run.workers", 0)]
    try:  # the sweep's own checks and plan (shard, output path, batches, resources), planned for the workers' GPU
        cfg = load_sweep(a.config, a.set, remote)
        _, batches, _ = setup(cfg, "cuda:0")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_REFUSED
    cluster = SLURMCluster(
        queue=a.partition,
        account=a.account,
        cores=4,
        processes=1,  # one worker per job, one GPU per worker
        memory="32GB",
        walltime=a.walltime,
        job_extra_directives=["--gres=gpu:1"],
        worker_extra_args=["--nthreads", "1", "--lifetime", a.lifetime, "--lifetime-stagger", "5m"],
    )
    cluster.scale(jobs=a.jobs)
    client = Client(cluster)
    # each job sees its own GPU as cuda:0 (SLURM sets CUDA_VISIBLE_DEVICES); same lock, checks and tables as the CLI
    return run_sweep(cfg, "cuda:0", batches, a.new_run, executor=DaskExecutor(client=client, retries=10))


if __name__ == "__main__":
    sys.exit(main())
