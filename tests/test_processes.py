"""Batches in processes of their own on the CPU (run.processes) and the CPU time estimate."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_pf import config as C
from warp_pf import plan as P
from warp_pf import resources as R
from warp_pf.params import ConfigError
from warp_pf.sweep import main

from .conftest import TINY_SWEEP
from .test_sweep import TIMING_COLUMNS

pytestmark = pytest.mark.slow  # sweeps in worker processes: the full suite, not the fast subset


def _cfg(tmp_path, name, processes, replicas=2):
    text = TINY_SWEEP.format(out=tmp_path / name, keep="series").replace("replicas = 1", f"replicas = {replicas}")
    p = tmp_path / f"{name}.toml"
    p.write_text(text + f"processes = {processes!r}\n".replace("'", '"'))
    return p


def _cells(path: Path, drop=()):
    with open(path) as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in drop]
    return [[r[i] for i in keep] for r in rows]


def test_batches_in_two_processes_give_the_sequential_tables_bit_for_bit(tmp_path, capsys):
    one, two = _cfg(tmp_path, "one", 1), _cfg(tmp_path, "two", 2)
    assert main([str(one)]) == 0
    assert main([str(two)]) == 0
    err = capsys.readouterr().err
    assert "2 at once in processes of their own on the CPU (run.processes = 2" in err
    # 2 points × 2 replicas cut into 2 batches per (N, L) group: the two points differ in L? then 1 group each
    plan2 = P.read_plan(tmp_path / "two" / "plan.json", C.resolve(C.load_toml(two)))[0]
    plan1 = P.read_plan(tmp_path / "one" / "plan.json", C.resolve(C.load_toml(one)))[0]
    assert len(plan2) > len(plan1)
    drop = {"batch", *TIMING_COLUMNS}
    for name in ("replicas.csv", "points.csv"):
        assert _cells(tmp_path / "one" / name, drop) == _cells(tmp_path / "two" / name, drop), name


def test_processes_are_refused_where_they_cannot_run(tmp_path, monkeypatch):
    monkeypatch.setattr(R, "cpu_cores", lambda: 2)
    cfg = C.resolve(C.load_toml(_cfg(tmp_path, "x", 3)))
    with pytest.raises(ConfigError, match=r"run.processes = 3: this machine lets the sweep use 2 core\(s\); allowed"):
        R.cpu_processes(cfg, "cpu")
    with pytest.raises(ConfigError, match=r"run.processes = 3: allowed 'auto' or 1 on cuda:0"):
        R.cpu_processes(cfg, "cuda:0")
    auto = C.resolve(C.load_toml(_cfg(tmp_path, "y", "auto")))
    assert R.cpu_processes(auto, "cpu") == 2 and R.cpu_processes(auto, "cuda:0") == 1
    # "auto" splits a group only while each part keeps SPLIT_MIN_UPDATES: a tiny sweep stays one batch a group
    assert all(P.cpu_parts(auto, "cpu", 3, 41, 2) == 1 for _ in range(1))
    monkeypatch.setattr(R, "SPLIT_MIN_UPDATES", 1.0)
    assert P.cpu_parts(auto, "cpu", 3, 41, 2) == 2
    with pytest.raises(ConfigError, match=r"run.processes = 2 with run.concurrent = 2: one or the other"):
        C.resolve({**C.load_toml(_cfg(tmp_path, "z", 2)), "run": {"processes": 2, "concurrent": 2}})


def _seconds(text: str) -> float:
    """A duration as cost_model.fmt_duration writes it, in seconds."""
    v, unit = re.fullmatch(r"([\d.]+) (s|min|h|days)", text.strip()).groups()
    return float(v) * {"s": 1, "min": 60, "h": 3600, "days": 86400}[unit]


@pytest.mark.slow
def test_the_cpu_estimate_holds_beside_a_cpu_hog(tmp_path, capsys):
    """A busy machine: a busy loop on every core while the dry run calibrates and while the sweep runs.
    The estimated wall time (at the load expected: the hogs measured now plus the run's own process) holds
    the real time within 3× (the calibration times CPU seconds, so the hog changes the load factor, not
    the rate)."""
    # steps enough, and samples, snapshots and checkpoints few enough, to outweigh what the estimate does not
    # count: a run's fixed costs (plan, tables, re-deriving its rows) and its host work per sample
    text = TINY_SWEEP.format(out=tmp_path / "res", keep="series")
    for key, was, now in (("production_steps", 400, 30000), ("sample_every", 50, 500),
                          ("checkpoint_every", 400, 10000), ("fields_every", 100, 0)):  # fmt: skip
        text = text.replace(f"{key} = {was}", f"{key} = {now}")
    text = text.replace("[2.0, 3.0]", "[0.1, 1.0]")  # soft fast cells leave an L = 41 subdomain over this run
    cfg = tmp_path / "grid.toml"
    # the estimate counts the steps and each batch's start-up, not the phase-diagram figure a run ends with
    # (≈ 2 s here, more than this run's steps take): left out, as a run that wants only its tables would
    cfg.write_text(text + "processes = 1\n[analysis]\nfigure = false\n")
    # the estimate is of the steps, not of compiling kernels a first run of this subdomain size does on the way
    # (seconds, more than the run, on a cold kernel cache: CI's, where another worker may not have built them yet)
    warm = tmp_path / "warm.toml"
    warm.write_text(TINY_SWEEP.format(out=tmp_path / "warm", keep="series") + "processes = 1\n")
    assert main([str(warm)]) == 0
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(R.cpu_cores())]
    try:
        assert main([str(cfg), "--dry-run"]) == 0
        cap = capsys.readouterr()
        line = next(ln for ln in (cap.out + cap.err).splitlines() if ln.startswith("time:"))
        wall = _seconds(re.search(r"≈ ([\d.]+ (?:s|min|h|days)) of wall time", line).group(1))
        t = time.perf_counter()
        assert main([str(cfg)]) == 0
        real = time.perf_counter() - t
    finally:
        for h in hogs:
            h.kill()
    print(f"\n{line}\nreal: {real:.1f} s")
    assert wall / 3 <= real <= 3 * wall, (line, real)
