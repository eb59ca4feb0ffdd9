"""End-to-end sweep on the CPU: tables, H5MD layout, figure, exit codes, resume, schema, hostile input.

The crash and corruption cases (SIGKILL at several points, damaged checkpoints, segments,
tables and trajectories) are in tests/test_resume.py.
"""

from __future__ import annotations

import ast
import csv
import json
import os
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from warp_pf import config as C
from warp_pf import cost_model as CM
from warp_pf import plan as P
from warp_pf import resources as R
from warp_pf.rows import CSV_TIMING
from warp_pf.sweep import ResultsLock, main

TIMING_COLUMNS = tuple(CSV_TIMING.values())  # the per-batch timing replicas.csv repeats: where, not what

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
[numerics]
L = 41
[run]
device = "cpu"
output = "{out}"
"""

REPLICA_COLUMNS = [
    "N",
    "L",
    "d",
    "Pe",
    "alpha",
    "K",
    "v0",
    "replica",
    "seed",
    "status",
    "border_max",
    "D_eff",
    "psi6_mean",
    "psi6_sem",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "psi6_first",
    "psi6_second",
    "defects_first",
    "defects_second",
    "stationary",
    "msd_early",
    "msd_late",
    "msd_alpha",
    "psi6_tau",
    "psi6_spans",
    "label_dynamical",
    "label_A",
    "label_B",
    "why_undecided",
    "batch_wall_time",
    "batch_site_updates_per_s",
]
POINT_COLUMNS = [
    "N",
    "d",
    "Pe",
    "L",
    "alpha",
    "K",
    "v0",
    "replicas",
    "n_ok",
    "D_eff",
    "D_eff_se",
    "psi6_mean",
    "psi6_sem",
    "psi6_sem_se",
    "psi6_replica_spread",
    "msd_alpha",
    "psi6_tau",
    "psi6_spans",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "n_intermittent",
    "n_nonstationary",
    "label_dynamical",
    "label_A",
    "label_B",
    "label_structural",
    "undecided",
    "why_undecided",
]


def write(tmp_path, name="grid.toml", replicas=2, prod=400, ck=200, fields=200, out=None, extra=""):
    out = out or str(tmp_path / "res")
    p = tmp_path / name
    p.write_text(TINY.format(replicas=replicas, prod=prod, ck=ck, fields=fields, out=out) + extra)
    return p, Path(out)


def table_text(path: Path) -> list[list[str]]:
    """A CSV's cells as written (no parsing of numbers), timing columns dropped."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in rows]


def test_tiny_grid_end_to_end(tmp_path, capsys):
    cfg, out = write(tmp_path)
    old = os.umask(0o022)
    try:
        assert main([str(cfg)]) == 0
    finally:
        os.umask(old)
    reps = pd.read_csv(out / "replicas.csv")
    pts = pd.read_csv(out / "points.csv")
    assert set(REPLICA_COLUMNS) <= set(reps.columns)
    assert list(pts.columns) == POINT_COLUMNS
    assert len(reps) == 8 and len(pts) == 4
    assert (reps["status"] == "ok").all() and (reps["L"] == 41).all()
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
        assert f["fields/step"][()].tolist() == [400, 600]
        assert json.loads(f.attrs["warp_pf_manifest"])["seed"] == reps["seed"].tolist()
    assert (out / "figures" / "phase_diagram.png").stat().st_size > 10_000
    assert (out / "figures" / "phase_diagram.pdf").exists()
    assert (out / "versions.json").exists() and (out / "config.json").exists()
    assert not (out / "batches").exists()  # cleaned once finished
    # result files follow the umask (0644 under 022), not mkstemp's 0600
    for f in ("replicas.csv", "points.csv", "config.json", "tables/batch_000.json", "trajectories/batch_000.h5"):
        assert stat.S_IMODE((out / f).stat().st_mode) == 0o644, f
    # progress was reported during production, with the rate of this process
    err = capsys.readouterr().err
    assert re.search(r"step 700/700 .* site-upd/s ETA", err), err
    # the figure tool adds |Ψ6| series/PDFs and MSD curves from the same directory
    from warp_pf.reports.phase_diagram import main as figures

    assert figures([str(out), "--points", "0.1,1.0", "2.0,3.0"]) == 0
    for name in ("psi6_series", "msd"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    # rerunning a finished sweep recomputes nothing and rewrites the tables bit for bit
    before = {n: (out / n).read_bytes() for n in ("replicas.csv", "points.csv")}
    h5_mtime = (out / "trajectories" / "batch_000.h5").stat().st_mtime_ns
    assert main([str(cfg)]) == 0
    assert {n: (out / n).read_bytes() for n in before} == before
    assert (out / "trajectories" / "batch_000.h5").stat().st_mtime_ns == h5_mtime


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
        # the hostile invocations that used to be accepted or crash
        ("[grid]\nd = [0.1]\nPe = {start = 0, stop = 3, step = 3e-8}\n", r"grid\.Pe: .* expands to 1e\+08 values"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[numerics]\nL = 21\n", r"numerics\.L = 21 cannot hold a cell of radius"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[model]\nlam = 0\n", r"model\.lam = 0 removes the area constraint"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[model]\nDr = 0\n", r"model\.Dr = 0 leaves Pe .* undefined"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[model]\neps = 0\n", r"model\.eps = 0"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[model]\nxi = 0.5\n", r"model\.xi = 0\.5: an interface narrower"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[numerics]\nborder_tol = 2.0\n", r"border_tol = 2 is not below model\.phi0"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[system]\ninit_radius = 17\n", r"ratio \(r/R\)² = 2\.01 is outside"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[system]\ninit_radius = 14.6\n[numerics]\nL = 37\n", r"14\.6 does not fit"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[analysis]\ndeff_window = [0.5, 0.50001]\n", r"holds 0 of the 20000 lags"),
        (
            "[grid]\nd = [2.0]\nPe = [3.0]\n[system]\nn = 3\n",
            r"'auto' gives L = 61 at \(d, Pe\) = \(2, 3\); the box 48×41",
        ),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[run]\noutput = ''\n", r"run\.output is empty"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[run]\nexecutor = 'dask'\nworkers = 4096\n", r"run\.workers = 4096 is out"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[run]\nworkers = 2\n", r"run\.scheduler and run\.workers are for"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[run]\ndevice = 'gpu'\n", r"run\.device = 'gpu': allowed"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[system]\nn = [3, 3]\n", r"system\.n: repeated values \[3\]"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\npoints = [[0.1, 1.0]]\n", r"grid\.points and grid\.d/grid\.Pe are exclusive"),
        ("[grid]\npoints = [[0.1, 1.0], [0.1, 1.0]]\n", r"grid\.points: repeated points \[\[0\.1, 1\.0\]\]"),
        ("[grid]\npoints = [[0.1, 1.0, 2.0]]\n", r"grid\.points\[0\] = .*: expected a pair"),
        ("[grid]\npoints = [[0.1, nan]]\n", r"grid\.points\[0\] Pe = nan: must be finite"),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[grid.Pe_for_n]\n7 = [1.0]\n", r"grid\.Pe_for_n\.7: keys must be values"),
        ("[grid]\nd = [0.1]\n[grid.Pe_for_n]\n6 = [1.0]\n[system]\nn = [6, 8]\n", r"grid\.Pe is required .*n = \[8\]"),
        (
            "[grid]\nd = [0.1]\nPe = [1.0]\n[protocol]\nproduction_steps = 1000\nsample_every = 100\n"
            "fields_every = 2000\n",
            r"fields_every = 2000 gives no snapshot",
        ),
        ("[grid]\nd = [0.1]\nPe = [1.0]\n[protocol]\nrelax_steps = 150\nfields_every = 2000\n", r"needs relax_steps"),
    ],
)
def test_bad_config_fails_fast_and_writes_nothing(tmp_path, capsys, body, message):
    out = tmp_path / "never"
    p = tmp_path / "bad.toml"
    if "output" in body:
        p.write_text(body)
    elif "[run]" in body:  # [run] is the last table of these bodies
        p.write_text(body + f'output = "{out}"\n')
    else:
        p.write_text(body + f'\n[run]\noutput = "{out}"\n')
    t = time.perf_counter()
    assert main([str(p)]) == 2
    assert time.perf_counter() - t < 5
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert err.startswith("error: ") and err.count("\n") == 1, err  # one line, no traceback
    assert not out.exists()


def _hostile(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[grid]\nd = [0.1]\nPe = [1.0]\n[numerics]\nL = 41\n[run]\ndevice = 'cpu'\n")
    (tmp_path / "latin1.toml").write_bytes("[grid]\nd = [0.1] # défaut\n".encode("latin-1"))
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)))
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("my thesis")
    return good


@pytest.mark.parametrize(
    "args,message",
    [
        (["{t}/latin1.toml"], r"latin1\.toml: not UTF-8 text \(byte 0xe9 at offset \d+\)"),
        (["{t}/binary.toml"], r"binary\.toml: binary file"),
        (["{t}/adir"], r"adir is a directory; expected a grid\.toml file"),
        (["{t}/missing.toml"], r"missing\.toml: no such file"),
        (["/dev/zero"], r"/dev/zero is not a regular file"),
        (["{t}/good.toml", "--out", "{t}/afile"], r"run\.output = '.*afile' is a file, not a directory"),
        (["{t}/good.toml", "--out", "{t}/afile/res"], r"afile is a file, so the directory cannot be created"),
        (["{t}/good.toml", "--out", "/proc/warp_pf_results"], r"cannot write in /proc"),
        (["{t}/good.toml", "--out", "{t}/other"], r"holds notes\.txt, and is not a warp_pf RESULTS_DIR"),
        (["{t}/good.toml", "--out", ""], r"run\.output is empty"),
        (["{t}/good.toml", "--device", "cuda:abc"], r"run\.device = 'cuda:abc': allowed"),
        (["{t}/good.toml", "--set", "grid.d"], r"--set 'grid\.d': expected section\.key=value"),
        (["{t}/good.toml", "--set", "grid=1"], r"--set grid: expected section\.key"),
        (["{t}/good.toml", "--set", "grid.d.x=1"], r"--set grid\.d\.x: \[grid\.d\] is not a table"),
        (["{t}/good.toml", "--set", "foo.bar=1"], r"unknown section\(s\) \['foo'\]"),
    ],
)
def test_hostile_invocations_get_one_line_and_exit_2(tmp_path, capsys, args, message):
    _hostile(tmp_path)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    args = [a.format(t=tmp_path) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "res")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before  # nothing written


def test_system_too_large_for_host_memory_is_refused(tmp_path, capsys, monkeypatch):
    cfg, out = write(tmp_path, replicas=1)
    monkeypatch.setattr(R, "host_available", lambda: 300 << 20)
    assert main([str(cfg)]) == 2
    assert re.search(r"needs about .* of host memory; 300\.0 MiB is available", capsys.readouterr().err)
    assert not out.exists()


def test_field_snapshots_that_do_not_fit_the_disk_are_refused_also_by_the_dry_run(tmp_path, capsys, monkeypatch):
    """fields_every = 50 over 2·10⁷ steps: ≈ 290 GB of snapshots for 3 replicas of N = 36."""
    import shutil

    p = tmp_path / "fields.toml"
    p.write_text(
        "[grid]\nd = [0.1]\nPe = [1.0]\n[protocol]\nfields_every = 50\nsample_every = 50\n"
        f"[run]\ndevice = 'cpu'\noutput = '{tmp_path / 'res'}'\n"
    )
    monkeypatch.setattr(R, "host_available", lambda: 1 << 40)
    monkeypatch.setattr(R.shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(1 << 41, 1 << 40, 100 << 30))
    for args in ([str(p)], [str(p), "--dry-run"]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert re.search(r"needs up to \d+\.\d GiB of disk .* of which field snapshots 2\d\d\.\d GiB", err), err
        assert "100.0 GiB is free; raise protocol.fields_every" in err
    assert not (tmp_path / "res").exists()


def test_cuda_device_missing_is_refused(tmp_path, capsys):
    from warp_pf.warp_runtime import init_warp

    init_warp()
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("CUDA present")
    cfg, out = write(tmp_path, replicas=1)
    assert main([str(cfg), "--device", "cuda"]) == 2
    assert "no CUDA device is available" in capsys.readouterr().err
    assert not out.exists()


def test_changed_config_is_refused_unless_new_run(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[2.0]"]) == 2
    assert "different config" in capsys.readouterr().err
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[2.0]", "--new-run"]) == 0
    assert len(list(tmp_path.glob("res.old-*"))) == 1
    assert pd.read_csv(out / "points.csv")["Pe"].tolist() == [2.0]


def test_results_of_another_grid_are_refused_without_config_json(tmp_path, capsys):
    """The issue's silent-wrong-data case: config.json removed, rerun with another grid."""
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    points = (out / "points.csv").read_bytes()
    (out / "config.json").unlink()
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[2.0]"]) == 2
    err = capsys.readouterr().err
    assert "results of another config or code version: tables/batch_000.json" in err, err
    assert (out / "points.csv").read_bytes() == points and not (out / "config.json").exists()
    # the same grid is recognised from the manifests and reuses the batch
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    assert (out / "points.csv").read_bytes() == points


def test_corrupt_config_json_is_refused_with_a_message(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    out.mkdir()
    (out / "config.json").write_bytes(b'{"grid": {"d": [0.1')
    assert main([str(cfg)]) == 2  # no .lock and no config: no sweep's directory, nothing written there
    err = capsys.readouterr().err
    assert "holds config.json, and is not a warp_pf RESULTS_DIR" in err and err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]
    (out / ".lock").touch()  # a sweep's RESULTS_DIR (its lock is the first thing it writes) whose config.json broke
    assert main([str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "unreadable config.json" in err and "--new-run" in err and err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == [".lock", "config.json"]


def test_second_sweep_into_a_locked_results_dir_is_refused(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    with ResultsLock.acquire(out, ["python -m warp_pf.sweep", "first.toml"]):
        assert main([str(cfg)]) == 2
        err = capsys.readouterr().err
        assert re.search(rf"in use by another sweep \(host .*, pid {os.getpid()}, started .*first\.toml\)", err), err
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0  # free again


def test_dry_run_prints_plan_limits_and_writes_nothing(tmp_path, capsys, monkeypatch):
    cfg, out = write(tmp_path)
    assert main([str(cfg), "--dry-run", "--set", "run.max_batch=3"]) == 0
    txt = capsys.readouterr().out
    assert "3 batch(es)" in txt and "cell-site updates" in txt and "MiB" in txt
    assert re.search(r"host ≤ .* available\)", txt) and re.search(r"disk: ≤ .* free at", txt)
    assert re.search(r"time: ≈ .*\(this CPU's .* cell-site updates per CPU-second of one core, measured just now", txt)
    assert "2 field snapshots" in txt and "0% of them spent on L > 41" in txt
    assert not out.exists()
    # a GPU gets an estimate only from a measured rate
    monkeypatch.setattr(CM, "MEASURED_RATES", {})
    monkeypatch.setattr(R, "device_free", lambda device: (80 << 30, "NVIDIA H100 80GB HBM3"))
    cfgd = C.resolve(C.load_toml(cfg))
    assert CM.time_estimate(cfgd, P.plan(cfgd, "cpu"), "cuda:0", True) == (
        "time: no measured GPU rate for NVIDIA H100 80GB HBM3, so no estimate (warp_pf.cost_model.MEASURED_RATES)"
    )
    monkeypatch.setitem(CM.MEASURED_RATES, "H100", 1e10)
    assert "at 1.00e+10 cell-site updates/s (NVIDIA H100 80GB HBM3's bench rates at N = 100" in CM.time_estimate(
        cfgd, P.plan(cfgd, "cpu"), "cuda:0", True
    )


def test_overrides_and_ranges():
    raw = {"grid": {"d": {"start": 0.1, "stop": 0.5, "step": 0.2}, "Pe": [1.0]}}
    cfg = C.resolve(raw, [C.parse_override("protocol.production_steps=1e5"), C.parse_override("run.device=cpu")])
    assert cfg.grid.d == (0.1, 0.3, 0.5)
    assert cfg.protocol.production_steps == 100000 and isinstance(cfg.protocol.production_steps, int)
    assert cfg.run.device == "cpu"
    with pytest.raises(C.ConfigError, match=r"protocol\.production_steps = 100000\.5: expected an integer"):
        C.resolve(raw, [("protocol.production_steps", 100000.5)])
    # Δt = 1.2 passes the stability check only with the area-implicit integrator
    with pytest.raises(C.ConfigError, match=r"numerics\.dt = 1\.2 is past the forward-Euler"):
        C.resolve(raw, [("numerics.dt", 1.2)])
    cfg = C.resolve(raw, [("numerics.dt", 1.2), ("numerics.integrator", "area_implicit")])
    assert cfg.numerics_at(41).integrator == "area_implicit"


def test_explicit_points_and_per_n_pe_grid():
    cfg = C.resolve({"grid": {"points": [[0.1, 1.6], [0.1, 2.4], [2.0, 0.6]]}, "system": {"n": [6, 8]}})
    assert cfg.points(6) == [(0.1, 1.6), (0.1, 2.4), (2.0, 0.6)] == cfg.points(8)
    assert cfg.grid.d is None and cfg.grid.Pe is None
    with pytest.raises(C.ConfigError, match=r"grid\.points\[1\] d = 0\.0 is out of range"):
        C.resolve({"grid": {"points": [[0.1, 1.0], [0.0, 1.0]]}})
    with pytest.raises(C.ConfigError, match=r"grid\.d is required .*or give grid\.points"):
        C.resolve({"grid": {}})
    raw = {
        "system": {"n": [6, 10]},
        "grid": {"d": [0.1], "Pe": [1.0, 2.0], "Pe_for_n": {"6": {"start": 1.8, "stop": 2.2, "step": 0.05}}},
    }
    cfg = C.resolve(raw)
    assert [pe for _, pe in cfg.points(6)] == [1.8, 1.85, 1.9, 1.95, 2.0, 2.05, 2.1, 2.15, 2.2]
    assert cfg.points(10) == [(0.1, 1.0), (0.1, 2.0)]
    cfg = C.resolve(raw, [C.parse_override("grid.Pe_for_n.10=[3.0]")])
    assert cfg.points(10) == [(0.1, 3.0)]
    with pytest.raises(C.ConfigError, match=r"grid\.Pe_for_n\.6: repeated values \[1\.0\]"):
        C.resolve(raw, [("grid.Pe_for_n.6", [1.0, 1.0])])
    with pytest.raises(C.ConfigError, match=r"grid\.Pe_for_n\.06: keys must be"):
        C.resolve(raw, [("grid.Pe_for_n.06", [1.0])])
    with pytest.raises(C.ConfigError, match=r"grid\.Pe_for_n\.6 = -1\.0 is out of range"):
        C.resolve(raw, [("grid.Pe_for_n.6", [-1.0])])
    # every N's batches and seeds follow the per-N grid
    cfg = C.resolve(raw)
    batches = P.plan(cfg, "cpu")
    want = {(6, pe) for _, pe in cfg.points(6)} | {(10, 1.0), (10, 2.0)}
    assert {(b.n, pe) for b in batches for pe in b.Pe} == want
    assert all(len(set(b.seed)) == b.B for b in batches)


def test_auto_subdomain_packs_batches_by_L_and_reports_the_cost(tmp_path, capsys):
    """numerics.L = 'auto': each point's L from params.subdomain_for; batches never mix L."""
    from warp_pf.params import ModelParams, subdomain_for

    extra = "\n".join(["[model]", "R = 8.0", "lam = 3000.0"])  # R = 8: L = 29 / 35 / 41 on a small box
    body = TINY.format(replicas=1, prod=400, ck=200, fields=200, out=tmp_path / "res")
    body = body.replace("[numerics]\nL = 41\n", "").replace("d = [0.1, 2.0]\nPe = [1.0, 3.0]\n", "")
    body = body.replace("[grid]\n", "[grid]\npoints = [[0.1, 1.0], [2.0, 3.0], [1.0, 1.0]]\n")
    cfg = tmp_path / "auto.toml"
    cfg.write_text(body + extra)
    c = C.resolve(C.load_toml(cfg))
    m = ModelParams(R=8.0, lam=3000.0)
    assert [subdomain_for(m, *p) for p in ((0.1, 1.0), (2.0, 3.0), (1.0, 1.0))] == [29, 41, 29]
    batches = P.plan(c, "cpu")
    assert [(b.L, b.d, b.Pe) for b in batches] == [(29, [0.1, 1.0], [1.0, 1.0]), (41, [2.0], [3.0])]
    assert main([str(cfg), "--dry-run"]) == 0
    txt = capsys.readouterr().out
    assert "L = 29, box 48×41, 2 replicas" in txt and "L = 41, box 48×41, 1 replicas" in txt
    assert re.search(r"L = 29: 841, L = 41: 1681\); 0% of them spent on L > 41", txt)
    assert main([str(cfg)]) == 0
    reps = pd.read_csv(tmp_path / "res" / "replicas.csv").set_index("d")
    assert reps["L"].to_dict() == {0.1: 29, 1.0: 29, 2.0: 41}
    assert pd.read_csv(tmp_path / "res" / "points.csv").set_index("d")["L"].to_dict() == {0.1: 29, 1.0: 29, 2.0: 41}
    with h5py.File(tmp_path / "res" / "trajectories" / "batch_000.h5") as f:
        assert f["fields/value"].shape[-2:] == (29, 29)
    # the share spent on L > 41 (cost ∝ L²)
    big = C.resolve(C.load_toml(cfg), [("model.R", 12.0), ("model.lam", 6000.0), ("system.n", 5)])
    text = P.describe_plan(big, P.plan(big, "cpu"))
    share = 3721 / (3721 + 2 * 1681)
    assert f"{100 * share:.0f}% of them spent on L > 41" in text


def test_blown_up_point_is_marked_the_rest_goes_on_and_the_exit_code_says_so(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    cfg.write_text(cfg.read_text().replace("[numerics]\nL = 41\n", "[numerics]\nL = 41\nforce_unstable = true\n"))
    assert main([str(cfg), "--set", "grid.d=[0.005, 1.0]", "--set", "grid.Pe=[1.0]"]) == 3
    err = capsys.readouterr().err
    assert "failed point: N=9 d=0.005 Pe=1: no healthy replica" in err and "exit 3" in err
    reps = pd.read_csv(out / "replicas.csv").set_index("d")
    assert reps.loc[0.005, "status"] != "ok" and reps.loc[0.005, "label_A"] == reps.loc[0.005, "status"]
    assert reps.loc[1.0, "status"] == "ok" and np.isfinite(reps.loc[1.0, "D_eff"])
    pts = pd.read_csv(out / "points.csv").set_index("d")
    assert pts.loc[0.005, "label_A"] == "failed" and pts.loc[0.005, "n_ok"] == 0


def test_the_parameter_table_is_read_by_named_columns_only():
    """The layering itself is tests/test_layers.py's; here: the batch reads the parameter table by name."""
    assert not re.search(r"table\[[^\]]*,\s*\d+\]", (ROOT / "warp_pf" / "batch.py").read_text())


def _project_imports(path):
    """(module imported, at top level?) for every import of the project's own modules in a file."""
    tree = ast.parse(path.read_text())
    funcs = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
    inside = {id(m) for f in funcs for m in ast.walk(f)}
    top = {id(n) for n in ast.walk(tree)} - inside
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            name = "." * node.level + (node.module or "")
            if node.level or name.split(".")[0] in ("warp_pf", "analysis"):
                out.append((name, id(node) in top))
        elif isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names if a.name.split(".")[0] in ("warp_pf", "analysis")]
    return out


def test_the_analysis_reads_arrays_and_files_only_and_imports_are_at_the_top():
    """warp_pf.analysis imports nothing of warp_pf but itself (observables on arrays); the installed package
    never imports the clone's drivers (top-level analysis/); the project's own modules are imported at the top of
    a file, where a reader sees the dependency (the optional Dask executor and the merge's figure aside)."""
    for path in sorted((ROOT / "warp_pf" / "analysis").glob("*.py")):
        for name, _ in _project_imports(path):
            assert name.startswith(".") and not name.startswith(".."), (path.name, name)
    for path in sorted((ROOT / "warp_pf").rglob("*.py")):
        for name, at_top in _project_imports(path):
            assert not name.startswith("analysis"), (path.name, name)
            # the optional Dask executor; and the merge's figure (the figure module switches matplotlib's backend)
            late = {".dask_executor", ".reports.figures"}
            assert at_top or name in late, f"{path.relative_to(ROOT)}: in-function import of {name}"


def test_more_local_dask_workers_than_cores_is_refused(tmp_path, capsys, monkeypatch):
    cfg, out = write(tmp_path, replicas=1)
    monkeypatch.setattr(R.os, "cpu_count", lambda: 2)
    assert main([str(cfg), "--set", "run.executor='dask'", "--set", "run.workers=8"]) == 2
    assert "run.workers = 8: a LocalCluster of single-threaded workers on this host can use at most its 2 cores" in (
        capsys.readouterr().err
    )
    assert not out.exists()


def test_results_of_another_code_version_are_refused(tmp_path, capsys):
    cfg, out = write(tmp_path, replicas=1, prod=400, fields=0)
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 0
    t = out / "tables" / "batch_000.json"
    doc = json.loads(t.read_text())
    doc["manifest"]["code_version"] = "0.0.1"
    t.write_text(json.dumps(doc))
    assert main([str(cfg), "--set", "grid.d=[1.0]", "--set", "grid.Pe=[1.0]"]) == 2
    err = capsys.readouterr().err
    assert "tables/batch_000.json (computed by warp_pf 0.0.1, this is" in err and "--new-run" in err, err


def test_device_memory_is_checked_before_anything_runs(tmp_path, monkeypatch):
    """One replica of N = 9, L = 41 takes 213.9 KiB of device memory: two φ buffers of padded 52 × 52
    subdomains, three h buffers of the 48 × 41 box, the per-cell arrays (warp_pf.layout)."""
    cfg = C.resolve(C.load_toml(write(tmp_path, replicas=2)[0]))
    # φ in two padded 52² buffers a cell, h in three box buffers, 96 B a cell of per-cell arrays (layout.CELL_BYTES)
    assert R.bytes_per_replica(cfg, 3, (48, 41), 41) == 2 * 9 * 52 * 52 * 4 + 3 * 48 * 41 * 4 + 9 * 96
    stored = P.plan(cfg, "cpu")  # planned elsewhere: one batch of 8
    monkeypatch.setattr(R, "device_free", lambda device: (1 << 20, "Tiny GPU"))
    assert [b.B for b in P.plan(cfg, "cuda:0")] == [2, 2, 2, 2]  # half of 1 MiB holds 2
    with pytest.raises(C.ConfigError, match=r"batch 0 \(8 replicas of N = 9\) needs 1\.7 MiB .*resume there"):
        R.check_resources(cfg, stored, "cuda:0", tmp_path / "res", stored=True)
    monkeypatch.setattr(R, "device_free", lambda device: (100 << 10, "Tiny GPU"))
    with pytest.raises(C.ConfigError, match=r"one replica of N = 9 with L = 41 needs 214\.0 KiB of device memory; "):
        R.check_resources(cfg, P.plan(cfg, "cuda:0"), "cuda:0", tmp_path / "res")


def test_time_estimate_uses_the_rate_measured_at_each_batch_size(monkeypatch):
    monkeypatch.setitem(CM.MEASURED_RATES, "H100", {8: 4e10, 64: 8e10, 256: 1e11})
    assert CM.measured_rate("NVIDIA H100 80GB HBM3", 64) == 8e10
    assert CM.measured_rate("NVIDIA H100 80GB HBM3", 1) == 4e10  # clamped below the smallest measured B
    assert CM.measured_rate("NVIDIA H100 80GB HBM3", 128) == pytest.approx(9e10)  # halfway in log B
    assert CM.measured_rate("NVIDIA H100 80GB HBM3", None) == 1e11
    assert CM.measured_rate("NVIDIA A100", 64) is None


def test_the_analysis_the_config_and_the_identity_import_without_warp():
    """What reads results and checks them (the analysis, the config, a batch's identity) needs no GPU stack."""
    code = (
        "import sys, warp_pf.analysis.phases, warp_pf.analysis.msd, warp_pf.analysis.structure, "
        "warp_pf.reports.figures, warp_pf.results, warp_pf.config, warp_pf.identity; "
        "print(sorted(m for m in sys.modules if m == 'warp' or m == 'warp_pf.simulator'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("keep", ["full", "series"])
def test_every_float_dataset_of_a_trajectory_carries_its_unit(tiny_results, keep):
    import h5py

    from warp_pf.h5md import UNITS

    with h5py.File(tiny_results(keep) / "trajectories" / "batch_000.h5") as f:
        floats = []
        f.visititems(
            lambda name, o: floats.append(name) if isinstance(o, h5py.Dataset) and o.dtype.kind == "f" else None
        )
        missing = [n for n in floats if "unit" not in f[n].attrs]
        assert not missing, missing
        assert f["observables/msd/value"].attrs["unit"] == "δx^2" and f["parameters/v0"].attrs["unit"] == "δx/δt"
        assert f["observables/psi6/time"].attrs["unit"] == "δt"
        assert all(f[p].attrs["unit"] == u for p, u in UNITS.items() if p in f)


def test_parameters_are_written_at_the_precision_of_their_inputs(tiny_results):
    import csv

    from warp_pf.files import PARAMETER_COLUMNS

    for name in ("points.csv", "replicas.csv"):
        with open(tiny_results("full") / name) as f:
            for row in csv.DictReader(f):
                for c in PARAMETER_COLUMNS:
                    assert len(row[c].lstrip("-").replace(".", "").lstrip("0").split("e")[0]) <= 15, (name, c, row[c])
                # v0 = Pe · D_r · R with the defaults D_r = 1e-4, R = 12: 3.0 → 0.0036 exactly as written
                assert row["v0"] == f"{float(row['Pe']) * 1e-4 * 12:.15g}"
