"""The Dask executor gives the local executor's tables bit for bit, also after a worker is killed."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from warp_pf import config as C
from warp_pf.params import ConfigError
from warp_pf.plan import plan
from warp_pf.tables import finish

from .test_sweep import table_text

pytestmark = pytest.mark.slow  # a Dask LocalCluster: the full suite, not the fast subset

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
[numerics]
L = 41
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
    LocalExecutor().run(cfg, batches, out, "cpu")
    return finish(cfg, out, batches)


def _tables(out: Path):
    return [table_text(out / n) for n in ("replicas.csv", "points.csv")]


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
    results = DaskExecutor(client=client).run(cfg, plan(cfg, "cpu"), out, "cpu")
    assert [r.action for r in results] == ["computed"] * 4
    finish(cfg, out, plan(cfg, "cpu"))
    assert _tables(out) == local_tables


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
    assert len(result["tables"]) == 4
    finish(cfg, out, plan(cfg, "cpu"))
    assert _tables(out) == local_tables


def test_unreachable_scheduler_is_refused_before_anything_is_written(tmp_path):
    from warp_pf.dask_executor import DaskExecutor

    ex = DaskExecutor(scheduler="tcp://127.0.0.1:9", timeout=2)
    with pytest.raises(ConfigError, match=r"run\.scheduler = 'tcp://127\.0\.0\.1:9' cannot be reached"):
        ex.open()


def test_cli_with_a_local_cluster_gives_the_local_tables(tmp_path):
    from warp_pf.sweep import main

    cfg = tmp_path / "grid.toml"
    body = TOML.format(out=tmp_path / "local").replace("production_steps = 1500", "production_steps = 400")
    cfg.write_text(body.replace("max_batch = 2", "max_batch = 4"))
    assert main([str(cfg)]) == 0
    dask = ["--out", str(tmp_path / "dask"), "--set", "run.executor='dask'", "--set", "run.workers=1"]
    assert main([str(cfg), *dask]) == 0
    assert _tables(tmp_path / "dask") == _tables(tmp_path / "local")
    # an unreachable scheduler is refused before the output directory is even created
    bad = [
        "--out",
        str(tmp_path / "never"),
        "--set",
        "run.executor='dask'",
        "--set",
        "run.scheduler='tcp://127.0.0.1:9'",
    ]
    assert main([str(cfg), *bad]) == 2
    assert not (tmp_path / "never").exists()
