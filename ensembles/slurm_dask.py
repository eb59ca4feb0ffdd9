"""Run a sweep on a SLURM cluster: one GPU per job, Dask workers started by dask-jobqueue.

    pip install -e ".[slurm]"
    python ensembles/slurm_dask.py ensembles/paper_n100.toml --jobs 8 --walltime 04:00:00

Each SLURM job holds one GPU and runs one single-threaded Dask worker.  Workers are
retired before the job's wall time (``--lifetime``), so a batch that is cut off
resumes from its last checkpoint on the next worker: keep
``protocol.checkpoint_every`` well under what a GPU does in the lifetime (the bench
figure in the README gives steps/s).  Results land in ``run.output``, which must be
on a file system that every node sees.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dask_jobqueue import SLURMCluster
from distributed import Client

from warp_pf import config as C
from warp_pf.dask_executor import DaskExecutor
from warp_pf.io import atomic_write_json
from warp_pf.sweep import check_output_dir, describe_plan, finish, plan


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("--jobs", type=int, default=4, help="SLURM jobs = GPUs = Dask workers")
    p.add_argument("--partition", default="gpu")
    p.add_argument("--account", default=None)
    p.add_argument("--walltime", default="04:00:00")
    p.add_argument("--lifetime", default="3h45m", help="retire workers before the wall time")
    p.add_argument("--set", action="append", default=[])
    a = p.parse_args(argv)
    cfg = C.resolve(C.load_toml(a.config), [C.parse_override(s) for s in a.set] + [("run.device", "cuda:0")])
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
    out = Path(cfg["run"]["output"])
    check_output_dir(out, cfg, new_run=False)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", cfg)
    batches = plan(cfg, "cuda:0")
    print(describe_plan(cfg, batches))
    # each job sees its own GPU as cuda:0 (SLURM sets CUDA_VISIBLE_DEVICES)
    tables = DaskExecutor(client=client, retries=10).run(cfg, batches, out, "cuda:0")
    points = finish(cfg, out, tables)
    print(points.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
