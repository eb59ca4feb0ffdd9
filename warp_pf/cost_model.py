"""The cost model: how long batches take on a device, and how many shards fit a time slot.

A GPU's rate (cell-site updates per second, B·N·L²·steps / s) comes only from
:data:`MEASURED_RATES`; the CPU's is measured now on a small stand-in of the largest batch
(:func:`calibrate_cpu`).  The API the rest of the package uses:

* :func:`rate_model` → a :class:`RateModel` (``known``, ``rate(cells)``, ``seconds(cfg, batches)``,
  ``source()``) of this sweep's device or of a named GPU;
* :func:`estimate` → an :class:`Estimate` (wall time with its processes, CPU-core time apart, each
  batch's share), :func:`time_estimate` its line for the plan, :func:`check_time_bound` the refusal
  of a run estimated past ``run.confirm_above_hours``;
* :func:`shard_table` and :func:`shards_for`: each shard's size and time, the shard count that fits.

Two times, never mixed: **wall time** (what a clock on the wall shows: on the CPU with the run's
processes side by side, each on a core slowed by the load expected) and **CPU-core time** (the
cores' time the steps consume, the sum over the batches; with 2 processes about twice the wall
time).  A CPU estimate expects the load its own processes add to the one measured now
(:func:`expected_load`): planning measures one thread beside whatever else runs, the run then
adds its own processes.

A new way to time the CPU (or several processes sharing it) changes :func:`calibrate_cpu` and the
:class:`RateModel` it feeds; nothing outside this module depends on how a rate is obtained.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import resources
from .config import Sweep
from .geometry import Box, triangular_lattice
from .identity import BatchSpec
from .params import ConfigError
from .plan import plan, point_order, shard_assignment
from .simulator import Simulator

__all__ = [
    "MEASURED_KERNELS",
    "MEASURED_RATES",
    "CpuRate",
    "Estimate",
    "RateModel",
    "calibrate_cpu",
    "check_time_bound",
    "estimate",
    "expected_load",
    "makespan",
    "measured_rate",
    "rate_model",
    "shard_table",
    "shards_for",
    "time_estimate",
]

# Cell-site updates per second (B·N·L²·steps / s) measured with ``python -m warp_pf.bench`` on the
# production path (float32, forward Euler, N = 100, block_dim 128), keyed by a substring of the
# device name and then by the batch size B (a batch of few replicas cannot fill the GPU).  The one
# place the time estimate takes a GPU rate from; a device without an entry gets no estimate.
# docs/performance.md gives the card, Warp version and command of each number.
MEASURED_RATES: dict[str, float | dict[int, float]] = {
    # NVIDIA H100 80GB HBM3, Warp 1.19.0, 2026-12-14, the first rewrite of the step (commit fbeb9c8:
    # B = 1, 8 at block 256, B = 64, 256 at block 128); not yet measured with the final kernels
    "H100": {1: 9.1e9, 8: 4.4e10, 64: 9.8e10, 256: 1.16e11},
    # NVIDIA H200 (141 GB HBM3e, 132 SMs like the H100), Warp 1.19.0, 2026-12-20, the final kernels (main at
    # commit 2624406), one run each, block 128 (docs/data/gpu_h200_2026-12-20/: bench_f32.json, B = 21 of
    # bench_conc_n100.json at k = 1, bench_b432.json).  Not monotonic in B: B = 64 is 6.06 waves of blocks
    # (the seventh nearly empty), B = 21 two full ones (docs/performance.md)
    "H200": {1: 1.45e10, 8: 8.64e10, 21: 1.05e11, 64: 1.04e11, 256: 1.14e11, 432: 1.15e11},
}
# which kernels each entry measured (the dry run says so beside its estimate)
MEASURED_KERNELS = {
    "H100": "the first rewrite of the step, fbeb9c8; the final kernels are measured on an H200 only",
    "H200": "the final kernels, 2624406",
}


def measured_rate(device_name: str, B: float | None = None) -> float | None:
    """The measured rate of a device for a batch of B replicas of N = 100 (log-interpolated in B, clamped)."""
    for key, rates in MEASURED_RATES.items():
        if key.lower() in device_name.lower():
            if not isinstance(rates, dict):
                return float(rates)
            bs = sorted(rates)
            x = np.log(np.clip(B if B else bs[-1], bs[0], bs[-1]))
            return float(np.interp(x, np.log(bs), [rates[b] for b in bs]))
    return None


@dataclass(frozen=True)
class CpuRate:
    """This CPU's rate for a batch, as :func:`calibrate_cpu` measured it.

    idle : cell-site updates per second of CPU time (what one core gives the run when nothing else
        competes: the steps' own cost, independent of the machine's load)
    load : wall time / CPU time of the same steps now (1 on an idle core; 2 when another process
        takes half of it): how much slower the run would be if the load stays as it is now
    """

    idle: float
    load: float

    @property
    def now(self) -> float:
        """Cell-site updates per wall-clock second at the load measured now."""
        return self.idle / self.load


def expected_load(load_one: float, processes: int, cores: int, loadavg: float | None = None) -> tuple[float, float]:
    """(wall time / CPU time each of ``processes`` processes should see, the other runnable processes assumed).

    ``load_one`` is the load factor one thread measured now (:class:`CpuRate`).  With ``o`` other
    runnable processes on ``cores`` cores, fair sharing gives one thread max(1, (o + 1)/cores) — so a
    measured factor above 1 says o = cores · load_one − 1 — and ``processes`` of the run's own
    max(1, (o + processes)/cores).  A factor of 1 only says o ≤ cores − 1; then the 1-minute load
    average (which counts the planning thread itself, so one less) stands for o.  The run's first
    seconds measure the factor it really gets (:class:`warp_pf.progress.Progress`)."""
    cores, processes = max(int(cores), 1), max(int(processes), 1)
    if load_one > 1.02:
        others = cores * load_one - 1.0
    else:
        others = min(cores - 1.0, max(0.0, (loadavg if loadavg is not None else 1.0) - 1.0))
    return max(1.0, (others + processes) / cores), others


def calibrate_cpu(cfg: Sweep, spec: BatchSpec, seconds: float = 0.6, repeats: int = 5) -> CpuRate:
    """This CPU's rate, measured now on a small stand-in for ``spec`` (:class:`CpuRate`).

    Two replicas of the batch's first points, L and numerics, but only as many cells as a box that
    holds the subdomain needs (the step costs ∝ N·L² per replica, so the rate carries over to any
    N): a second or so and a few MB, whatever the sweep's size.  The steps are timed in CPU time of
    this thread (one thread, whose Warp CPU launches run on it), in ``repeats`` rounds whose median
    is taken, so other processes on the machine change the load factor, not the rate: a busy
    machine no longer makes a sweep look 20 times longer than it runs.  Ten steps a launch, as a
    run's chunks amortise their launches too."""

    B = min(2, spec.B)
    n = next((k for k in range(2, spec.n + 1) if min(cfg.box(k)) > spec.L), spec.n)
    box = Box(*cfg.box(n))
    sim = Simulator.from_centres(
        triangular_lattice(n, box),
        box,
        list(zip(spec.d[:B], spec.Pe[:B], strict=True)),
        seeds=spec.seed[:B],
        model=cfg.model,
        numerics=cfg.numerics_at(spec.L),
        init_radius=cfg.system.init_radius,
        jitter=cfg.system.jitter,
        device="cpu",
        force=True,
        threads=1,  # one thread's CPU time is what is timed, whatever WARP_PF_CPU_THREADS says
    )
    sim.advance(10, chunk=10)  # compile
    sites = sim.B * sim.N * sim.L**2
    rates, loads = [], []
    for _ in range(repeats):
        steps, c0, w0 = 0, time.thread_time(), time.perf_counter()
        while steps < 10 or (time.thread_time() - c0 < seconds / repeats and steps < 1000):
            sim.advance(10, chunk=10)
            steps += 10
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        rates.append(sites * steps / max(cpu, 1e-9))
        loads.append(max(1.0, wall / max(cpu, 1e-9)))
    return CpuRate(float(np.median(rates)), float(np.median(loads)))


def makespan(seconds: list[float], processes: int) -> float:
    """Wall time of jobs of these ``seconds`` on ``processes`` workers, largest first to the least busy
    (the order :class:`warp_pf.executors.ProcessExecutor` submits them in)."""
    busy = [0.0] * max(1, processes)
    for s in sorted(seconds, reverse=True):
        busy[busy.index(min(busy))] += s
    return max(busy)


def fmt_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


#: below this many cell-site updates a CPU run is not timed before it starts (a second of calibration for a run of
#: seconds; every test's sweep is this small): even a slow core (SLOW_CPU_RATE, a third of this machine's
#: 3.5e7) does them in well under a minute
TIMED_ABOVE = 3e8
SLOW_CPU_RATE = 1e7

STARTUP_SECONDS = {"cuda": 20.0, "cpu": 2.0}  # per batch: kernel compilation (cached after the first) and capture


class RateModel:
    """Cell-site updates/s of a device for a batch, and where the number comes from.

    A GPU's rate comes only from :data:`MEASURED_RATES` (measured at N = 100, so a batch is looked
    up by its number of cells, B·N/100 replicas of N = 100); the CPU's is measured now on a small
    stand-in (:func:`calibrate_cpu`, a :class:`CpuRate`), and its batches run ``processes`` at a time."""

    def __init__(self, name: str, gpu: bool, cpu: CpuRate | None = None, processes: int = 1):
        self.name, self.gpu, self.cpu, self.processes = name, gpu, cpu, max(1, int(processes))

    @property
    def known(self) -> bool:
        return self.cpu is not None if not self.gpu else measured_rate(self.name) is not None

    def rate(self, cells: int) -> float:
        """Cell-site updates/s with ``cells`` cells on the device at once (all replicas of the batches);
        on the CPU one process's rate on an idle core."""
        return measured_rate(self.name, cells / 100) if self.gpu else float(self.cpu.idle)

    def batch_seconds(self, cfg: Sweep, b: BatchSpec, load: float = 1.0) -> float:
        """Wall time of one batch alone: its steps at the rate of its cells (on the CPU one core slowed by
        ``load``) and its start-up."""
        steps = cfg.protocol.total_steps
        if not self.gpu:
            return b.B * b.N * b.L**2 * steps / self.rate(b.B * b.N) * load + STARTUP_SECONDS["cpu"]
        return b.B * b.N * b.L**2 * steps / self.rate(b.B * b.N) + STARTUP_SECONDS["cuda"]

    def core_seconds(self, cfg: Sweep, batches: list[BatchSpec]) -> float:
        """CPU-core time the batches' steps consume (the CPU only: each batch's steps at the idle rate of
        one core, summed; its start-ups included), whatever the load and however many processes."""
        return sum(self.batch_seconds(cfg, b) for b in batches)

    def seconds(self, cfg: Sweep, batches: list[BatchSpec], load: float = 1.0) -> float:
        """Wall time of the batches, start-ups included; with ``run.concurrent = k`` on a GPU, k batches
        at a time share the card at the rate of their cells together (a model: the card's rate at
        that many cells in one batch; on the H200, 2026-12-20, k = 2 and 4 ran 9–11 % faster than it,
        likely as one batch's stream fills the other's last wave of blocks, so the estimate errs long), the
        start-ups one after another.
        On the CPU the batches run ``processes`` at a time, each on a core slowed by ``load``."""
        steps = cfg.protocol.total_steps
        if not self.gpu:
            return makespan([self.batch_seconds(cfg, b, load) for b in batches], self.processes)
        start = STARTUP_SECONDS["cuda"]
        k = resources.device_share(cfg)
        waves = [batches[i : i + k] for i in range(0, len(batches), k)]
        compute = sum(sum(b.B * b.N * b.L**2 for b in w) * steps / self.rate(sum(b.B * b.N for b in w)) for w in waves)
        return compute + start * len(batches)

    def source(self) -> str:
        if self.gpu:
            what = next((v for k, v in MEASURED_KERNELS.items() if k.lower() in self.name.lower()), "")
            return (
                f"{self.name}'s bench rates at N = 100, by cells a batch{f' ({what})' if what else ''}, "
                f"+ {STARTUP_SECONDS['cuda']:g} s start per batch; batches of a few hundred cells or fewer "
                "run slower in a sweep (its sampling and launches: the demo, N = 16, B = 8, ran at 2.8e9 on the H200)"
            )
        return (
            f"this CPU's {self.cpu.idle:.2e} cell-site updates per CPU-second of one core, measured just now on a "
            "small stand-in of the largest batch"
        )


def rate_model(cfg: Sweep, batches: list[BatchSpec], device: str, calibrate: bool, for_device: str | None = None):
    """The :class:`RateModel` of this sweep's device (or of ``for_device``, a GPU name such as 'H100',
    for planning from a machine without it); None where the CPU is not to be timed."""
    if for_device:
        return RateModel(for_device, gpu=True)
    if device.startswith("cuda"):
        free = resources.device_free(device)
        return RateModel(free[1] if free else device, gpu=True)
    if not calibrate or not batches:
        return None
    cpu = calibrate_cpu(cfg, max(batches, key=lambda b: b.B * b.N * b.L**2))
    return RateModel("CPU", gpu=False, cpu=cpu, processes=resources.run_processes(cfg, device, batches))


@dataclass(frozen=True)
class Estimate:
    """How long the batches of a run take, in the units it says.

    wall : seconds of wall time, start-ups included (on the CPU: ``processes`` at once, each at the
        load expected, :func:`expected_load`)
    wall_idle : the same with the cores to itself (load 1; equal to ``wall`` on a GPU)
    core : CPU-core seconds the steps consume (the sum over the batches; None on a GPU)
    processes, load, others, cores : the CPU's processes at once, the load factor expected, the other
        runnable processes it assumed, the cores available
    per_batch : each batch's own wall time at that load (the first progress line of a batch compares its
        measured time with it)
    rate : cell-site updates per second of the device (a GPU's mean over the batches; one CPU core's
        idle rate); source : where the rate comes from; device : the device's name
    """

    wall: float
    wall_idle: float
    core: float | None
    processes: int
    load: float
    others: float
    cores: int
    rate: float
    source: str
    device: str
    per_batch: dict[int, float] = field(default_factory=dict)

    @property
    def gpu(self) -> bool:
        return self.core is None

    def line(self) -> str:
        """The plan's ``time:`` line (two lines when the CPU would take more than a day)."""
        if self.gpu:
            return (
                f"time: ≈ {fmt_duration(self.wall)} of wall time at {self.rate:.2e} cell-site updates/s ({self.source})"
            )
        procs = f"{self.processes} processes at once" if self.processes > 1 else "one process"
        load = (
            f"; {fmt_duration(self.wall_idle)} with its cores to itself, × {self.load:.2f} for the load expected "
            f"({self.others:.1f} other runnable process(es) now on {self.cores} core(s), plus its own)"
            if self.wall > 1.05 * self.wall_idle
            else ""
        )
        line = (
            f"time: ≈ {fmt_duration(self.wall)} of wall time with {procs}{load}; "
            f"≈ {fmt_duration(self.core)} of CPU-core time ({self.source})"
        )
        if self.wall > 86400:
            line += (
                f"\nthis is {fmt_duration(self.wall)} of wall time ({fmt_duration(self.core)} of CPU-core time): run "
                "it on a GPU (--device cuda; --dry-run --for-device H100 estimates it from here), or cut it into "
                "shards for a cluster (--dry-run --shards K / --shard-seconds S, then --shard i/K per job and "
                "python -m warp_pf.merge)"
            )
        return line


def estimate(
    cfg: Sweep,
    batches: list[BatchSpec],
    device: str,
    calibrate: bool,
    for_device: str | None = None,
    time_small: bool = True,
) -> Estimate | str | None:
    """The :class:`Estimate` of these batches on ``device`` (or at ``for_device``'s measured rate); a line
    saying why there is none (a GPU without a measured rate), or, with ``time_small=False``, that a CPU run
    of fewer than :data:`TIMED_ABOVE` updates is not worth timing (a run's own estimate: a second of
    calibration before a run of seconds); None where the CPU is not to be timed or there is nothing to run."""
    total = sum(b.B * b.N * b.L**2 for b in batches) * cfg.protocol.total_steps
    small = calibrate and not time_small and not for_device and device == "cpu" and batches and total < TIMED_ABOVE
    if small:
        return (
            f"time: under a minute ({total:.1e} cell-site updates: too few to be worth timing the CPU for; "
            f"at {SLOW_CPU_RATE:.0e} a core-second they take {fmt_duration(total / SLOW_CPU_RATE)} of CPU-core time)"
        )
    model = rate_model(cfg, batches, device, calibrate, for_device)
    if model is None:
        return None
    if not model.known:
        return f"time: no measured GPU rate for {model.name}, so no estimate (warp_pf.cost_model.MEASURED_RATES)"
    if model.gpu:
        seconds = model.seconds(cfg, batches)
        compute = seconds - len(batches) * STARTUP_SECONDS["cuda"]
        per = {b.id: model.batch_seconds(cfg, b) for b in batches}
        return Estimate(seconds, seconds, None, 1, 1.0, 0.0, 0, total / compute, model.source(), model.name, per)
    cores = resources.cpu_cores()
    procs = min(model.processes, max(len(batches), 1))
    try:
        loadavg = os.getloadavg()[0]
    except OSError:
        loadavg = None
    load, others = expected_load(model.cpu.load, procs, cores, loadavg)
    return Estimate(
        wall=model.seconds(cfg, batches, load=load),
        wall_idle=model.seconds(cfg, batches),
        core=model.core_seconds(cfg, batches),
        processes=procs,
        load=load,
        others=others,
        cores=cores,
        rate=model.cpu.idle,
        source=model.source(),
        device="CPU",
        per_batch={b.id: model.batch_seconds(cfg, b, load) for b in batches},
    )


def time_estimate(
    cfg: Sweep, batches: list[BatchSpec], device: str, calibrate: bool, for_device: str | None = None
) -> str:
    """The plan's ``time:`` line from a measured rate (:meth:`Estimate.line`), or why there is none; empty
    where the CPU is not timed."""
    est = estimate(cfg, batches, device, calibrate, for_device)
    return est.line() if isinstance(est, Estimate) else (est or "")


def check_time_bound(est: Estimate | str | None, cfg: Sweep, confirmed: bool, stop_after: float | None = None) -> None:
    """Refuse (``ConfigError``, exit 2) a run whose estimated wall time passes ``run.confirm_above_hours``,
    with the estimate and how to shorten it, unless ``confirmed`` (``--yes``) or ``stop_after`` bounds it
    (``--stop-after``: the run checkpoints and stops on time, so it cannot run past what was asked)."""
    bound = cfg.run.confirm_above_hours * 3600.0
    if confirmed or stop_after is not None or not isinstance(est, Estimate) or est.wall <= bound:
        return
    core = f" ({fmt_duration(est.core)} of CPU-core time)" if est.core is not None else ""
    shorter = (
        "protocol.preset = 'explore' (a first look: D_r t = 1.5 of production)"
        if cfg.protocol.preset != "explore"
        else "a shorter protocol.production_steps"
    )
    raise ConfigError(
        f"this run is estimated at ≈ {fmt_duration(est.wall)} of wall time on {est.device}{core}, more than "
        f"run.confirm_above_hours = {cfg.run.confirm_above_hours:g}: start it with --yes (or raise that key), or "
        f"shorten it: {shorter}, fewer points or replicas (grid), a GPU (--dry-run --for-device H100 estimates "
        "it), or --stop-after SECONDS to run it in parts (rerun to resume)"
    )


def shard_table(cfg: Sweep, device: str, k: int, model) -> tuple[list[str], float]:
    """Lines describing the k shards of the sweep (points, batches, updates, time), and the longest time."""
    lines, worst = [], 0.0
    for i in range(k):
        ci = cfg.with_shard(f"{i}/{k}")
        bs = plan(ci, device)
        upd = sum(b.B * b.N * b.L**2 for b in bs) * cfg.protocol.total_steps
        secs = model.seconds(cfg, bs) if model is not None and model.known else float("nan")
        worst = max(worst, secs) if secs == secs else worst
        pts = sum(b.B for b in bs) // cfg.grid.replicas
        lines.append(
            f"  shard {i}/{k}: {pts} points, {len(bs)} batch(es) (L = {sorted({b.L for b in bs})}), "
            f"{upd:.3e} cell-site updates" + (f", ≈ {fmt_duration(secs)}" if secs == secs else "")
        )
    return lines, worst


def shards_for(cfg: Sweep, device: str, seconds: float, model) -> int | None:
    """The smallest shard count whose every shard fits ``seconds`` at the model's rate (None: none does)."""
    for k in range(1, len(point_order(cfg)) + 1):
        if (np.bincount(shard_assignment(cfg, k), minlength=k) == 0).any():
            continue
        if shard_table(cfg, device, k, model)[1] <= seconds:
            return k
    return None
