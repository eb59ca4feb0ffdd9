"""The cost model: how long batches take on a device, and how many shards fit a time slot.

A GPU's rate (cell-site updates per second, B·N·L²·steps / s) comes only from
:data:`MEASURED_RATES`; the CPU's is measured now on a small stand-in of the largest batch
(:func:`calibrate_cpu`).  The API the rest of the package uses:

* :func:`rate_model` → a :class:`RateModel` (``known``, ``rate(cells)``, ``seconds(cfg, batches)``,
  ``source()``) of this sweep's device or of a named GPU;
* :func:`time_estimate`: the dry run's one-line estimate;
* :func:`shard_table` and :func:`shards_for`: each shard's size and time, the shard count that fits.

A new way to time the CPU (or several processes sharing it) changes :func:`calibrate_cpu` and the
:class:`RateModel` it feeds; nothing outside this module depends on how a rate is obtained.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import resources
from .config import Sweep
from .geometry import Box, triangular_lattice
from .identity import BatchSpec
from .plan import plan, point_order, shard_assignment
from .simulator import Simulator

__all__ = [
    "MEASURED_RATES",
    "CpuRate",
    "RateModel",
    "calibrate_cpu",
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
    # B = 1, 8 at block 256, B = 64, 256 at block 128); the final kernels do less per step (docs/performance.md)
    "H100": {1: 9.1e9, 8: 4.4e10, 64: 9.8e10, 256: 1.16e11},
}
# which kernels each entry measured (the dry run says so beside its estimate)
MEASURED_KERNELS = {"H100": "the first rewrite of the step, fbeb9c8; the final kernels are unmeasured"}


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


def calibrate_cpu(cfg: Sweep, spec: BatchSpec, seconds: float = 0.6, repeats: int = 5) -> CpuRate:
    """This CPU's rate, measured now on a small stand-in for ``spec`` (:class:`CpuRate`).

    Two replicas of the batch's first points, L and numerics, but only as many cells as a box that
    holds the subdomain needs (the step costs ∝ N·L² per replica, so the rate carries over to any
    N): a second or so and a few MB, whatever the sweep's size.  The steps are timed in CPU time of
    this thread (Warp runs a CPU launch on the calling thread), in ``repeats`` rounds whose median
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
    )
    sim.advance(10, chunk=10)  # compile and capture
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

    def seconds(self, cfg: Sweep, batches: list[BatchSpec], load: float = 1.0) -> float:
        """Compute and start-up time of the batches; with ``run.concurrent = k`` on a GPU, k batches
        at a time share the card at the rate of their cells together (a model: the card's rate at
        that many cells, never measured for concurrent batches), the start-ups one after another.
        On the CPU the batches run ``processes`` at a time, each on a core slowed by ``load``."""
        steps = cfg.protocol.total_steps
        if not self.gpu:
            each = [b.B * b.N * b.L**2 * steps / self.rate(b.B * b.N) * load + STARTUP_SECONDS["cpu"] for b in batches]
            return makespan(each, self.processes)
        start = STARTUP_SECONDS["cuda"]
        k = resources.device_share(cfg)
        waves = [batches[i : i + k] for i in range(0, len(batches), k)]
        compute = sum(sum(b.B * b.N * b.L**2 for b in w) * steps / self.rate(sum(b.B * b.N for b in w)) for w in waves)
        return compute + start * len(batches)

    def source(self) -> str:
        if self.gpu:
            what = next((v for k, v in MEASURED_KERNELS.items() if k.lower() in self.name.lower()), "")
            return (
                f"{self.name}'s rates measured at these batch sizes{f' ({what})' if what else ''}, "
                f"+ {STARTUP_SECONDS['cuda']:g} s start per batch"
            )
        procs = f", {self.processes} processes at once" if self.processes > 1 else ""
        return (
            f"this CPU's {self.cpu.idle:.2e} cell-site updates per CPU-second of one core, measured just now on a "
            f"small stand-in of the largest batch{procs}"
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


def time_estimate(
    cfg: Sweep, batches: list[BatchSpec], device: str, calibrate: bool, for_device: str | None = None
) -> str:
    """The estimated time from a measured rate, or why there is none (one line; two when a CPU would
    take more than a day).  On the CPU a range: from the run alone on its cores to the run at the load
    the machine has now."""
    model = rate_model(cfg, batches, device, calibrate, for_device)
    if model is None:
        return ""
    if not model.known:
        return f"time: no measured GPU rate for {model.name}, so no estimate (warp_pf.cost_model.MEASURED_RATES)"
    total = sum(b.B * b.N * b.L**2 for b in batches) * cfg.protocol.total_steps
    seconds = model.seconds(cfg, batches)
    if model.gpu:
        compute = seconds - len(batches) * STARTUP_SECONDS["cuda"]
        return f"time: ≈ {fmt_duration(seconds)} at {total / compute:.2e} cell-site updates/s ({model.source()})"
    busy = model.seconds(cfg, batches, load=model.cpu.load)
    span = (
        f"≈ {fmt_duration(seconds)}"
        if busy < 1.15 * seconds
        else f"≈ {fmt_duration(seconds)} with its cores to itself … {fmt_duration(busy)} at the load measured now "
        f"(× {model.cpu.load:.1f})"
    )
    line = f"time: {span} ({model.source()})"
    if seconds > 86400:
        line += (
            f"\nthis is {fmt_duration(seconds)} of CPU time: run it on a GPU (--device cuda; "
            "--dry-run --for-device H100 estimates it from here), or cut it into shards for a cluster "
            "(--dry-run --shards K / --shard-seconds S, then --shard i/K per job and python -m warp_pf.merge)"
        )
    return line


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
