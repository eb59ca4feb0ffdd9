"""The Dask executor gives the local executor's tables, also after a worker is killed."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from warp_pf import config as C
from warp_pf.sweep import TIMING_COLUMNS, finish, plan

distributed = pytest.importorskip("distributed")

TOML = """
[system]
n = 3
[grid]
d = [0.1, 2.0]
Pe = [1.0, 3.0]
replicas = 2
seed = 9
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = 1500
sample_every = 50
checkpoint_every = 250
[run]
device = "cpu"
max_batch = 2
output = "{out}"
"""


def _cfg(out: Path) -> dict:
    return C.resolve(__import__("tomllib").loads(TOML.format(out=out)))


def _run_local(out: Path) -> pd.DataFrame:
    from warp_pf.executors import LocalExecutor

    cfg = _cfg(out)
    batches = plan(cfg, "cpu")
    assert len(batches) == 4
    return finish(cfg, out, LocalExecutor().run(cfg, batches, out, "cpu"))


def _tables(out: Path):
    return [pd.read_csv(out / n).drop(columns=list(TIMING_COLUMNS)) for n in ("replicas.csv", "points.csv")]


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def local_tables(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "res"
    _run_local(out)
    return _tables(out)


def test_dask_localcluster_matches_local(tmp_path, client, local_tables):
    from warp_pf.dask_executor import DaskExecutor

    out = tmp_path / "res"
    cfg = _cfg(out)
    finish(cfg, out, DaskExecutor(client=client).run(cfg, plan(cfg, "cpu"), out, "cpu"))
    for a, b in zip(_tables(out), local_tables, strict=True):
        pd.testing.assert_frame_equal(a, b)


def test_killed_worker_loses_only_its_batch_progress(tmp_path, client, local_tables):
    from warp_pf.dask_executor import DaskExecutor

    out = tmp_path / "res"
    cfg = _cfg(out)
    result = {}

    def go():
        result["tables"] = DaskExecutor(client=client).run(cfg, plan(cfg, "cpu"), out, "cpu")

    th = threading.Thread(target=go)
    th.start()
    t0 = time.time()
    while not list(out.glob("batches/batch_*/seg_00001.npz")) and time.time() - t0 < 300:
        time.sleep(0.05)
    pids = client.run(os.getpid)
    victim = next(iter(pids.values()))
    os.kill(victim, signal.SIGKILL)
    th.join(timeout=600)
    assert "tables" in result, "the sweep did not finish after a worker was killed"
    finish(cfg, out, result["tables"])
    for a, b in zip(_tables(out), local_tables, strict=True):
        pd.testing.assert_frame_equal(a, b)
