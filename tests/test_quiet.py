"""Quiet and quick: no CUDA-driver warning where no GPU is expected, ``--version`` without Warp in well under
a second, one line for a bench box smaller than L, and one range per point parameter for the API and a grid."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_pf import config as C
from warp_pf.params import ConfigError, check_point
from warp_pf.warp_runtime import NO_DRIVER_WARNING, cuda_driver_present

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout, check=False
    )


@pytest.mark.skipif(cuda_driver_present(), reason="the NVIDIA driver loads here: a GPU is expected")
def test_no_cuda_driver_warning_where_no_gpu_is_expected_and_the_plan_says_the_cpu(tmp_path):
    """Warp's start-up prints the driver warning from C, once per process: three times in a demo of two
    worker processes.  Without the driver it is dropped, and the plan says once that the device is the CPU."""
    r = _run("-c", "from warp_pf.warp_runtime import init_warp; init_warp(); print('ok')")
    assert r.returncode == 0 and r.stdout.strip() == "ok"
    assert NO_DRIVER_WARNING not in r.stderr and "CUDA" not in r.stderr, r.stderr
    cfg = tmp_path / "grid.toml"
    cfg.write_text('[system]\nn = 3\n[grid]\nd = [0.1]\nPe = [1.0]\nreplicas = 1\n[protocol]\npreset = "explore"\n')
    r = _run("-m", "warp_pf.sweep", str(cfg), "--dry-run", "--out", str(tmp_path / "res"))
    assert r.returncode == 0, r.stderr
    both = r.stdout + r.stderr
    assert "CUDA" not in both and both.count("device: the CPU (no NVIDIA driver on this machine)") == 1, both


def test_other_lines_of_warps_start_up_are_passed_on(capfd):
    """Only the driver line is dropped: anything else Warp's native start-up writes to stderr still shows
    (here a line the stand-in writes beside the warning)."""
    import os

    from warp_pf import warp_runtime as W

    def fake_init():
        os.write(2, f"{NO_DRIVER_WARNING}. GPU execution will not be available.\nWarp error: something else\n".encode())

    real = W.wp.init
    W.wp.init = fake_init
    try:
        W._init_without_driver_warning()
    finally:
        W.wp.init = real
    err = capfd.readouterr().err
    assert err == "Warp error: something else\n"


@pytest.mark.parametrize(
    "module",
    [
        "warp_pf.sweep",
        "warp_pf.merge",
        "warp_pf.verify",
        "warp_pf.kernel_stats",
        "warp_pf.reports.phase_diagram",
        "warp_pf.reports.movie",
    ],
)
def test_version_answers_in_under_a_second_without_importing_warp(module):
    code = (
        "import runpy, sys, time; sys.argv = ['x', '--version']; t = time.perf_counter()\n"
        "try:\n"
        f"    runpy.run_module({module!r}, run_name='__main__')\n"
        "except SystemExit as e:\n"
        "    assert e.code in (0, None), e.code\n"
        "print(round(time.perf_counter() - t, 3), 'warp' in sys.modules, 'scipy' in sys.modules)"
    )
    t = time.perf_counter()
    r = _run("-c", code)
    wall = time.perf_counter() - t  # Python's own start-up included
    assert r.returncode == 0, r.stderr
    first, inner, warp, scipy = r.stdout.splitlines()[0], *r.stdout.splitlines()[1].split()
    assert first == f"python -m {module} (warp_pf 0.1.0)"
    assert warp == "False" and scipy == "False"
    assert float(inner) < 0.5 and wall < 1.0, (inner, wall)


def test_the_bench_refuses_a_box_smaller_than_the_subdomain_in_one_line():
    r = _run("-m", "warp_pf.bench", "--B", "1", "--n", "2", "--device", "cpu")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: --n 2: the box 32×27 is smaller than the subdomain L = 41; allowed --n ≥ 3"
    ], r.stderr


@pytest.mark.parametrize("pe,d", [(-1.0, 1.0), (1001.0, 1.0), (1.0, 0.0), (1.0, 101.0)])
def test_one_range_per_point_parameter_for_the_api_and_a_grid(pe, d):
    with pytest.raises(ConfigError) as api:
        check_point(d, pe)
    with pytest.raises(ConfigError) as grid:
        C.resolve({"grid": {"d": [d], "Pe": [pe]}})
    allowed = str(api.value).split("allowed ")[1]
    assert str(grid.value).endswith(f"allowed {allowed}"), (str(api.value), str(grid.value))
    assert allowed in ("[0, 1000]", "[1e-06, 100]")
