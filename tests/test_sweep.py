"""End-to-end sweep on the CPU: tables, H5MD layout, figure, crash-resume, config errors."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from warp_pf import config as C
from warp_pf.sweep import TIMING_COLUMNS, main

ROOT = Path(__file__).resolve().parents[1]

TINY = """
[system]
n = 3
[grid]
d = [0.1, 2.0]
Pe = [1.0, 3.0]
replicas = {replicas}
seed = 4
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = {prod}
sample_every = 50
checkpoint_every = {ck}
fields_every = {fields}
[run]
device = "cpu"
output = "{out}"
"""

REPLICA_COLUMNS = [
    "N",
    "d",
    "Pe",
    "alpha",
    "K",
    "v0",
    "replica",
    "seed",
    "status",
    "D_eff",
    "psi6_mean",
    "psi6_sem",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "label_dynamical",
    "label_A",
    "label_B",
    "wall_time",
    "site_updates_per_s",
]
POINT_COLUMNS = [
    "N",
    "d",
    "Pe",
    "alpha",
    "K",
    "v0",
    "replicas",
    "n_ok",
    "D_eff",
    "psi6_mean",
    "psi6_sem",
    "psi6_replica_spread",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "label_dynamical",
    "label_A",
    "label_B",
    "wall_time",
    "site_updates_per_s",
]


def write(tmp_path, name="grid.toml", replicas=2, prod=400, ck=200, fields=200, out=None, extra=""):
    out = out or str(tmp_path / "res")
    p = tmp_path / name
    p.write_text(TINY.format(replicas=replicas, prod=prod, ck=ck, fields=fields, out=out) + extra)
    return p, Path(out)


def test_tiny_grid_end_to_end(tmp_path, capsys):
    cfg, out = write(tmp_path)
    assert main([str(cfg)]) == 0
    reps = pd.read_csv(out / "replicas.csv")
    pts = pd.read_csv(out / "points.csv")
    assert set(REPLICA_COLUMNS) <= set(reps.columns)
    assert set(POINT_COLUMNS) <= set(pts.columns)
    assert len(reps) == 8 and len(pts) == 4
    assert (reps["status"] == "ok").all()
    assert np.allclose(reps["v0"], reps["Pe"] * 1e-4 * 12)
    assert np.allclose(reps["alpha"], 0.1 / reps["d"]) and np.allclose(reps["K"], 2 * reps["alpha"])
    assert reps["psi6_mean"].between(0, 1).all() and np.isfinite(reps["D_eff"]).all()
    # H5MD layout
    with h5py.File(out / "trajectories" / "batch_000.h5") as f:
        assert "h5md" in f and f["h5md"].attrs["version"].tolist() == [1, 1]
        pos = f["particles/cells/position"]
        assert set(pos) == {"step", "time", "value"}
        assert pos["value"].shape == (8, 8, 9, 2)  # (samples, replicas, cells, xy)
        assert np.all(np.diff(pos["step"][()]) == 50)
        assert np.allclose(pos["time"][()], pos["step"][()] * 0.5)
        assert f["particles/cells/box"].attrs["dimension"] == 2
        assert np.allclose(f["particles/cells/box/edges"][()], [48, 41])
        assert f["observables/psi6/value"].shape == (8, 8)
        assert f["observables/defects/value"].shape == (8, 8)
        assert f["parameters/d"].shape == (8,)
        assert f["fields/value"].shape == (2, 8, 9, 41, 41)
    assert (out / "figures" / "phase_diagram.png").stat().st_size > 10_000
    assert (out / "figures" / "phase_diagram.pdf").exists()
    assert (out / "versions.json").exists() and (out / "config.json").exists()
    assert not (out / "batches" / "batch_000").exists()  # cleaned once finished
    # the figure tool adds |Ψ6| series/PDFs and MSD curves from the same directory
    from analysis.phase_diagram import main as figures

    assert figures([str(out), "--points", "0.1,1.0", "2.0,3.0"]) == 0
    for name in ("psi6_series", "msd"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    # rerunning a finished sweep recomputes nothing and leaves the tables as they were
    before = (out / "replicas.csv").read_bytes()
    assert main([str(cfg)]) == 0
    assert (out / "replicas.csv").read_bytes() == before


def _run_cli(cfg, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "warp_pf.sweep", str(cfg), *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_kill_9_mid_run_then_resume_gives_identical_tables(tmp_path):
    ref_cfg, ref_out = write(tmp_path, "ref.toml", replicas=1, prod=2000, ck=250, fields=0, out=str(tmp_path / "ref"))
    cfg, out = write(tmp_path, "grid.toml", replicas=1, prod=2000, ck=250, fields=0, out=str(tmp_path / "res"))
    p = _run_cli(cfg)
    seg = out / "batches" / "batch_000" / "seg_00002.npz"
    t0 = time.time()
    while not seg.exists() and p.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not (out / "replicas.csv").exists()
    assert (out / "batches" / "batch_000" / "checkpoint.npz").exists()
    assert main([str(cfg)]) == 0  # resume
    assert main([str(ref_cfg)]) == 0  # uninterrupted
    for name in ("replicas.csv", "points.csv"):
        a = pd.read_csv(out / name).drop(columns=list(TIMING_COLUMNS))
        b = pd.read_csv(ref_out / name).drop(columns=list(TIMING_COLUMNS))
        pd.testing.assert_frame_equal(a, b)
    with h5py.File(out / "trajectories/batch_000.h5") as fa, h5py.File(ref_out / "trajectories/batch_000.h5") as fb:
        assert np.array_equal(fa["particles/cells/position/value"][()], fb["particles/cells/position/value"][()])


@pytest.mark.parametrize(
    "body,message",
    [
        ("[grid]\nd = [0.1]\nPe = = [1.0]\n", r"TOML syntax error: .*line 3"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[protocol]\nsample_evry = 10\n", r"unknown key\(s\) protocol\.sample_evry"),
        ("[grid]\nd = [0.1]\nPe = [-1.0]\n", r"grid\.Pe = -1\.0 is out of range; allowed \[0, 1000\]"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[numerics]\ndt = 2.0\n", r"numerics\.dt = 2 is past the forward-Euler"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[numerics]\nprecision = 'half'\n", r"numerics\.precision = 'half'"),
        ("[grid]\nPe = [1.0]\n", r"grid\.d is required"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[protocol]\nproduction_steps = 1001\n", r"multiple of protocol\.sample_every"),
    ],
)
def test_bad_config_fails_fast_and_writes_nothing(tmp_path, capsys, body, message):
    out = tmp_path / "never"
    p = tmp_path / "bad.toml"
    p.write_text(body + f'\n[run]\noutput = "{out}"\n' if "[run]" not in body else body)
    t = time.perf_counter()
    assert main([str(p)]) == 2
    assert time.perf_counter() - t < 5
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert not out.exists()


def test_changed_config_is_refused_unless_new_run(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[2.0]"]) == 2
    assert "different config" in capsys.readouterr().err
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[2.0]", "--new-run"]) == 0
    assert len(list(tmp_path.glob("res.old-*"))) == 1
    assert pd.read_csv(out / "points.csv")["Pe"].tolist() == [2.0]


def test_dry_run_prints_plan_and_writes_nothing(tmp_path, capsys):
    cfg, out = write(tmp_path)
    assert main([str(cfg), "--dry-run", "--set", "run.max_batch=3"]) == 0
    txt = capsys.readouterr().out
    assert "3 batch(es)" in txt and "cell-site updates" in txt and "MiB" in txt
    assert not out.exists()


def test_overrides_and_ranges():
    raw = {"grid": {"d": {"start": 0.1, "stop": 0.5, "step": 0.2}, "Pe": [1.0]}}
    cfg = C.resolve(raw, [C.parse_override("protocol.production_steps=1e5"), C.parse_override("run.device=cpu")])
    assert cfg["grid"]["d"] == [0.1, 0.3, 0.5]
    assert cfg["protocol"]["production_steps"] == 100000 and isinstance(cfg["protocol"]["production_steps"], int)
    assert cfg["run"]["device"] == "cpu"
    with pytest.raises(C.ConfigError, match=r"protocol\.production_steps = 100000\.5: expected an integer"):
        C.resolve(raw, [("protocol.production_steps", 100000.5)])
    # Δt = 1.2 passes the stability check only with the area-implicit integrator
    with pytest.raises(C.ConfigError, match=r"numerics\.dt = 1\.2 is past the forward-Euler"):
        C.resolve(raw, [("numerics.dt", 1.2)])
    cfg = C.resolve(raw, [("numerics.dt", 1.2), ("numerics.integrator", "area_implicit")])
    assert C.numerics_of(cfg).integrator == "area_implicit"


def test_blown_up_replica_is_marked_and_the_rest_goes_on(tmp_path):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0, extra="[numerics]\nforce_unstable = true\n")
    assert main([str(cfg), "--set", "grid.d=[0.005, 1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    reps = pd.read_csv(out / "replicas.csv").set_index("d")
    assert reps.loc[0.005, "status"] != "ok" and reps.loc[0.005, "label_A"] == reps.loc[0.005, "status"]
    assert reps.loc[1.0, "status"] == "ok" and np.isfinite(reps.loc[1.0, "D_eff"])
    pts = pd.read_csv(out / "points.csv").set_index("d")
    assert pts.loc[0.005, "label_A"] == "failed" and pts.loc[0.005, "n_ok"] == 0
