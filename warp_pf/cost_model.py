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

import numpy as np

from . import resources as R
from .config import Sweep
from .geometry import Box, triangular_lattice
from .identity import BatchSpec
from .plan import plan, point_order, shard_assignment
from .simulator import Simulator

__all__ = [
    "MEASURED_RATES",
    "RateModel",
    "calibrate_cpu",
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
# README "Performance" gives the card, Warp version and command of each number.
MEASURED_RATES: dict[str, float | dict[int, float]] = {
    # NVIDIA H100 80GB HBM3, Warp 1.19.0, 2026-12-14, the first rewrite of the step (commit fbeb9c8:
    # B = 1, 8 at block 256, B = 64, 256 at block 128); the final kernels do less per step (README)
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


def calibrate_cpu(cfg: Sweep, spec: BatchSpec, seconds: float = 0.3) -> float:
    """Cell-site updates per second of this CPU, measured now on a small stand-in for ``spec``.

    Two replicas of the batch's first points, L and numerics, but only as many cells as a box that
    holds the subdomain needs (the step costs ∝ N·L² per replica, so the rate carries over to any
    N): a fraction of a second and a few MB, whatever the sweep's size."""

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
    sim.advance(2, chunk=2)  # compile and capture
    steps, t = 0, time.perf_counter()
    while steps < 2 or (time.perf_counter() - t < seconds and steps < 200):
        sim.advance(2, chunk=2)
        steps += 2
    return sim.B * sim.N * sim.L**2 * steps / (time.perf_counter() - t)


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
    stand-in (:func:`calibrate_cpu`)."""

    def __init__(self, name: str, gpu: bool, cpu_rate: float | None = None):
        self.name, self.gpu, self.cpu_rate = name, gpu, cpu_rate

    @property
    def known(self) -> bool:
        return self.cpu_rate is not None if not self.gpu else measured_rate(self.name) is not None

    def rate(self, cells: int) -> float:
        """Cell-site updates/s with ``cells`` cells on the device at once (all replicas of the batches)."""
        return measured_rate(self.name, cells / 100) if self.gpu else float(self.cpu_rate)

    def seconds(self, cfg: Sweep, batches: list[BatchSpec]) -> float:
        """Compute and start-up time of the batches; with ``run.concurrent = k`` on a GPU, k batches
        at a time share the card at the rate of their cells together (a model: the card's rate at
        that many cells, never measured for concurrent batches), the start-ups one after another."""
        steps = cfg.protocol.total_steps
        start = STARTUP_SECONDS["cuda" if self.gpu else "cpu"]
        k = R.device_share(cfg) if self.gpu else 1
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
        return "this CPU, measured just now on a small stand-in of the largest batch"


def rate_model(cfg: Sweep, batches: list[BatchSpec], device: str, calibrate: bool, for_device: str | None = None):
    """The :class:`RateModel` of this sweep's device (or of ``for_device``, a GPU name such as 'H100',
    for planning from a machine without it); None where the CPU is not to be timed."""
    if for_device:
        return RateModel(for_device, gpu=True)
    if device.startswith("cuda"):
        free = R.device_free(device)
        return RateModel(free[1] if free else device, gpu=True)
    if not calibrate or not batches:
        return None
    return RateModel("CPU", gpu=False, cpu_rate=calibrate_cpu(cfg, max(batches, key=lambda b: b.B * b.N * b.L**2)))


def time_estimate(
    cfg: Sweep, batches: list[BatchSpec], device: str, calibrate: bool, for_device: str | None = None
) -> str:
    """The estimated time from a measured rate, or why there is none (one line; two when a CPU would
    take more than a day)."""
    model = rate_model(cfg, batches, device, calibrate, for_device)
    if model is None:
        return ""
    if not model.known:
        return f"time: no measured GPU rate for {model.name}, so no estimate (warp_pf.cost_model.MEASURED_RATES)"
    total = sum(b.B * b.N * b.L**2 for b in batches) * cfg.protocol.total_steps
    seconds = model.seconds(cfg, batches)
    compute = seconds - len(batches) * STARTUP_SECONDS["cuda" if model.gpu else "cpu"]
    line = f"time: ≈ {fmt_duration(seconds)} at {total / compute:.2e} cell-site updates/s ({model.source()})"
    if not model.gpu and seconds > 86400:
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
