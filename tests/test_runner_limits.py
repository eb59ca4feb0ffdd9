"""The runner under hostile conditions: memory limits, a busy or foreign RESULTS_DIR in a dry run,
SIGTERM, the help text, sweeps far too long for a CPU."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_pf.sweep import ResultsLock, main

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
[system]
n = 3
[grid]
d = [0.1, 2.0]
Pe = [1.0]
replicas = 1
[protocol]
relax_steps = 100
equilibrate_steps = 100
production_steps = {prod}
sample_every = 50
checkpoint_every = 100
[numerics]
L = 41
[run]
device = "cpu"
output = "{out}"
[analysis]
figure = false
"""


def write(tmp_path: Path, name: str = "res", prod: int = 400) -> tuple[Path, Path]:
    out = tmp_path / name
    p = tmp_path / f"{name}.toml"
    p.write_text(SMALL.format(out=out, prod=prod))
    return p, out


def run_cli(*args, limit_as: int | None = None, **kw) -> subprocess.CompletedProcess:
    pre = None
    if limit_as is not None:

        def pre():
            import resource

            resource.setrlimit(resource.RLIMIT_AS, (limit_as, limit_as))

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "warp_pf.sweep", *map(str, args)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        preexec_fn=pre,
        timeout=300,
        **kw,
    )


@pytest.mark.slow  # a sweep in a subprocess: the full suite
def test_a_plan_that_cannot_fit_an_address_space_limit_is_refused_before_anything_is_written(tmp_path):
    """Under `ulimit -v 6 GB`, one replica of N = 90 000 on the CPU device (≈ 2 GB of φ buffers, 5.6 GB
    at its peak while built) cannot run: the dry run and the run refuse with exit 2 naming the memory,
    no traceback, no RESULTS_DIR (before: a traceback from the calibration, a half-made directory)."""
    cfg = tmp_path / "big.toml"
    out = tmp_path / "big"
    cfg.write_text(
        f'[system]\nn = 300\n[grid]\nd = [0.1]\nPe = [1.0]\nreplicas = 8\n[numerics]\nL = 41\n[run]\noutput = "{out}"\n'
        "[protocol]\nproduction_steps = 100000\n"
    )
    limit = 6 << 30
    t = time.perf_counter()
    for args in (["--dry-run"], []):
        r = run_cli(cfg, "--device", "cpu", *args, limit_as=limit)
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("Warp ")]  # Warp's no-driver note
        assert "Traceback" not in r.stderr and len(lines) == 1, r.stderr
        assert re.search(r"needs about 5\.\d GiB of host memory; \d\.\d GiB is available", r.stderr), r.stderr
    assert time.perf_counter() - t < 60
    # without the limit the dry run sizes it from a small stand-in, in seconds, and says it is for a GPU
    dry = run_cli(cfg, "--dry-run", "--device", "cpu")
    said = re.search(r"this is [0-9.]+ (h|days) of wall time \(.* of CPU-core time\): run it on a GPU", dry.stdout)
    assert dry.returncode == 0 and said and "--shard" in dry.stdout
    assert not out.exists()


def test_dry_run_refuses_what_the_run_would_refuse_about_the_output(tmp_path, capsys):
    cfg, out = write(tmp_path)
    assert main([str(cfg), "--set", "protocol.production_steps=800"]) == 0
    capsys.readouterr()
    # another config in it
    assert main([str(cfg), "--dry-run"]) == 2
    assert "different config" in capsys.readouterr().err
    assert main([str(cfg), "--dry-run", "--new-run"]) == 0  # the run would move it aside
    capsys.readouterr()
    # in use by another sweep
    with ResultsLock.acquire(out, ["another sweep"]):
        assert main([str(cfg), "--dry-run", "--set", "protocol.production_steps=800"]) == 2
        err = capsys.readouterr().err
        assert "in use by another sweep" in err and "another sweep" in err
    assert main([str(cfg), "--dry-run", "--set", "protocol.production_steps=800"]) == 0
    capsys.readouterr()
    # not writable (as root every directory is writable: use a path under a file instead)
    assert main([str(cfg), "--dry-run", "--out", str(cfg / "sub")]) == 2
    assert "is a file" in capsys.readouterr().err


@pytest.mark.slow  # a sweep in a subprocess: the full suite
def test_sigterm_is_handled_like_ctrl_c_and_keeps_what_is_finished(tmp_path):
    cfg, out = write(tmp_path, prod=200_000)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [sys.executable, "-m", "warp_pf.sweep", str(cfg)], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True
    )
    t0 = time.time()
    while not list(out.glob("batches/batch_000/ckpt_*.json")) and p.poll() is None and time.time() - t0 < 120:
        time.sleep(0.05)
    assert p.poll() is None, p.stderr.read()
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 143
    err = p.stderr.read()
    last = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[batch")][-1]
    assert last.startswith("terminated (SIGTERM): finished batches and the last checkpoints are kept"), err
    assert list(out.glob("batches/batch_000/ckpt_*.npz"))  # the checkpoint survives to resume from


def test_help_is_plain_text_with_the_exit_codes():
    r = run_cli("--help")
    assert r.returncode == 0
    assert "``" not in r.stdout and ":mod:" not in r.stdout and ":func:" not in r.stdout
    for code in ("0 all done", "2 refused", "3 ran to the end", "4 stopped on time", "143 by SIGTERM"):
        assert code in " ".join(r.stdout.split()), code


@pytest.mark.parametrize(
    "precision,h_sum,integrator", [("float32", "float", "euler"), ("float64", "fixed", "area_implicit")]
)
def test_the_planned_memory_is_what_the_simulator_allocates_on_the_cpu(precision, h_sum, integrator):
    """The planner's per-replica bytes (warp_pf.layout) against the simulator's own allocations, which
    are the same arrays on either device: φ and h exactly as planned, the per-cell arrays within
    the ``CELL_BYTES`` the planner counts for them (an upper bound: every value at 8 B)."""
    from warp_pf import Numerics, Simulator, layout

    nm = Numerics(L=41, precision=precision, h_sum=h_sum, integrator=integrator)
    sim = Simulator.lattice([(0.1, 1.0)] * 8, n=10, seeds=list(range(8)), numerics=nm, device="cpu")
    used = sim.allocated_bytes()
    est = 8 * layout.replica_device_bytes(100, 41, (sim.box.Lx, sim.box.Ly), precision, h_sum)
    assert 0 <= est - used <= 8 * 100 * layout.CELL_BYTES, (est, used)


def _device_bytes_taken(dev) -> int:
    """Device memory the application holds now [B]: with Warp's CUDA memory pool (on by default) the pool's
    count of bytes handed out to live allocations, else what the driver reports taken (total − free).

    Not the pool's reservation: the pool reserves device memory in large chunks (on the H200 of 2026-12-20
    the first 1 MiB allocation of a process took 32 MiB of free memory, a following 20 MiB took none), so a
    difference of free memory measures the pool's growth, not the arrays (that is how this test failed
    there: 33 554 432 B "used" for a plan of 19 502 080 B)."""
    import gc

    import warp as wp

    gc.collect()  # temporaries of the construction (relaxation, staging) are freed, not counted
    wp.synchronize_device(dev)  # frees on a stream settle before the counter is read
    if wp.is_mempool_enabled(dev):
        return int(wp.get_mempool_used_mem_current(dev))
    return int(dev.total_memory - dev.free_memory)


def test_the_planned_device_memory_is_what_the_simulator_allocates(cuda_device):
    """The planner's estimate (warp_pf.layout) against the device memory the simulator's construction
    takes on the GPU: the arrays the simulator holds, and what the CUDA allocator adds to each.

    GPU only: on the CPU there is no allocator to ask (the test above checks the same layout against the
    simulator's own arrays there; this one also counts the allocator's rounding and any device array the
    simulator holds outside ``allocated_bytes``).  Without a GPU the fixture skips it.

    The allocator's rounding is measured, not assumed: two probe allocations (1 B and 2 MiB + 1 B) give
    the most a single allocation is rounded up by (``g``), so the simulator's arrays (19 here) may take at
    most 19·g beyond their own bytes.  The tolerance is that rounding plus 256 KiB for Warp's own small
    buffers: where the allocator rounds finely (the pool's counter), a plan that forgot one φ buffer (8.7 MB
    here) or one h buffer (0.7 MB) fails it; without a pool the driver's free memory moves in 2 MiB pages and
    the check is as coarse as that."""
    import warp as wp

    from warp_pf import Numerics, Simulator, layout

    dev = wp.get_device(cuda_device)
    pool = wp.is_mempool_enabled(dev)
    # the first allocation of a process makes the pool (or the driver) reserve its first chunk: take it
    # with the probes, before anything is measured
    rounding = 0
    for size in (1, (2 << 20) + 1):
        start = _device_bytes_taken(dev)
        probe = wp.empty(size, dtype=wp.uint8, device=dev)
        rounding = max(rounding, _device_bytes_taken(dev) - start - size)
        del probe
    if not pool:  # the driver's free memory moves in pages of 2 MiB (and may not move at all for a probe)
        rounding = max(rounding, 2 << 20)

    before = _device_bytes_taken(dev)
    sim = Simulator.lattice([(0.1, 1.0)] * 8, n=10, seeds=list(range(8)), numerics=Numerics(L=41), device=cuda_device)
    used = _device_bytes_taken(dev) - before
    held = sim.allocated_bytes()
    arrays, todo = set(), list(vars(sim).values())  # its distinct Warp arrays (19 here: φ ×2, h ×3, 14 per cell)
    while todo:
        v = todo.pop()
        if isinstance(v, wp.array):
            arrays.add(v.ptr)
        elif isinstance(v, list | tuple):
            todo.extend(v)
        elif isinstance(v, dict):
            todo.extend(v.values())
    est = 8 * layout.replica_device_bytes(100, 41, (sim.box.Lx, sim.box.Ly), "float32")
    info = dict(est=est, used=used, held=held, arrays=len(arrays), rounding=rounding, pool=pool)
    # the plan covers the arrays the simulator holds (per-cell arrays counted at 8 B a value: an upper bound)
    assert 0 <= est - held <= 8 * 100 * layout.CELL_BYTES, info
    # the allocator took at least the arrays, and no more than their rounding and Warp's small buffers
    if pool:
        assert held <= used, info
    assert used <= est + len(arrays) * rounding + (256 << 10), info


@pytest.mark.parametrize("cli", ["sweep", "merge"])
def test_sigterm_while_the_cli_imports_is_reported_with_exit_143(tmp_path, cli):
    """The handler is installed before the CLI's imports (a second or more of NumPy, pandas, Warp, h5py): a job
    killed as it starts still says so (before: the signal's own end, -15 to Python, no message)."""
    cfg, out = write(tmp_path, prod=200_000)
    args = [str(cfg)] if cli == "sweep" else [str(tmp_path), "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-m", f"warp_pf.{cli}", *args],
        cwd=ROOT,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in p.stderr:  # -X importtime reports each module as it is imported: NumPy is the CLI's first
        if re.search(r"\|\s+numpy$", line.rstrip()):
            break
    p.send_signal(signal.SIGTERM)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 143, err[-2000:]
    want = "before anything was written" if cli == "sweep" else "before anything was merged"
    assert f"terminated (SIGTERM) {want}" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "args,message",
    [
        (["--dry-run", "--for-device", ""], "--for-device is empty; give the GPU to estimate for"),
        (["--for-device", "H100"], "plan only: add --dry-run"),
        (["--stop-after", "1e-300"], "--stop-after = 1e-300: leaves no time to compute (a stop keeps 5 s"),
        (["--stop-after", "5"], "allowed (5, 1e9) seconds"),
    ],
)
def test_options_that_would_be_ignored_or_leave_no_time_are_refused(tmp_path, capsys, args, message):
    cfg, out = write(tmp_path)
    assert main([str(cfg), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_stop_whose_time_planning_used_up_writes_nothing(tmp_path, capsys):
    from warp_pf import config as C
    from warp_pf.plan import plan
    from warp_pf.sweep import run_sweep

    cfg_path, out = write(tmp_path)
    cfg = C.resolve(C.load_toml(cfg_path))
    assert run_sweep(cfg, "cpu", plan(cfg, "cpu"), deadline=time.time() + 4.0) == 2
    assert "no batch could start; nothing was written" in capsys.readouterr().err
    assert not out.exists()
