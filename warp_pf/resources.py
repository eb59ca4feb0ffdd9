"""What a sweep needs and what this machine has: memory, disk and the checks that refuse a plan.

:func:`batch_cost` sizes one batch (device and host memory, trajectory, scratch, cell-site
updates); :func:`host_available` and :func:`device_free` say what this process can still get
(MemAvailable, a SLURM job's cgroup limit, ``ulimit -v``; a CUDA device's free memory);
:func:`check_resources` refuses, with a :class:`~warp_pf.params.ConfigError` and before anything
is written, a plan that cannot run here (device and host memory, disk for trajectories and
field snapshots, Dask workers).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from . import layout
from .config import Sweep
from .identity import BatchSpec
from .params import ConfigError
from .paths import existing_ancestor
from .warp_runtime import init_warp, resolve_device

BASELINE_HOST_BYTES = 512 << 20  # Python, Warp, NumPy, h5py, pandas of one process


def itemsize(cfg: Sweep) -> int:
    return layout.itemsize(cfg.numerics.precision)


def bytes_per_replica(cfg: Sweep, n: int, box: tuple[int, int], L: int) -> int:
    """Device memory of one replica, as the simulator allocates it (:mod:`warp_pf.layout`)."""
    nm = cfg.numerics
    return layout.replica_device_bytes(n * n, L, box, nm.precision, nm.h_sum)


def state_bytes(n: int, box: tuple[int, int], L: int, itemsize: int) -> int:
    """One replica in a checkpoint (before compression): φ, h and the per-cell arrays."""
    N = n * n
    return N * L * L * itemsize + box[0] * box[1] * 8 + N * 64


@dataclass
class Cost:
    """What one batch needs (upper bounds where exact numbers depend on compression)."""

    device: int  # device memory [bytes]
    host: int  # peak host memory of the process running it [bytes]
    trajectory: int  # its H5MD file before compression [bytes]
    fields: int  # of which field snapshots [bytes]
    scratch: int  # segments and two checkpoints while it runs [bytes]
    site_updates: int  # cell-site updates, B·N·L²·steps


def batch_cost(cfg: Sweep, n: int, box: tuple[int, int], L: int, B: int, device: str) -> Cost:
    pr = cfg.protocol
    isz = itemsize(cfg)
    N = n * n
    S = pr.samples
    F = pr.field_count
    F_seg = min(F, pr.checkpoint_every // pr.fields_every + 1) if F else 0
    snap = N * (L * L * isz + 2 * 4)  # one replica's snapshot: fields + offsets
    steps = pr.total_steps
    dev = B * bytes_per_replica(cfg, n, box, L)
    observables = 3 * S * B * 8 + 3 * S * 8  # |Ψ6|, ⟨|ΔN_nn|⟩, MSD (S, B) float64; steps, times, lags
    series_h5 = S * B * N * (16 + 4 + 4) + observables
    series_host = S * B * N * (16 + 8 + 8) + observables
    fields = F * B * snap
    if cfg.run.keep == "series":  # observables, and per-cell structure rows instead of the fields
        series_h5 = observables
        fields = F * B * N * 6 * 4
    ckpt = 2 * B * state_bytes(n, box, L, isz)
    host = BASELINE_HOST_BYTES + series_host + 3 * F_seg * B * snap + B * state_bytes(n, box, L, isz)
    if not device.startswith("cuda"):
        # the simulator's arrays live in host memory, and its build holds the initial and padded fields
        host += dev + B * layout.replica_build_bytes(n * n, L, cfg.numerics.precision)
    return Cost(
        device=dev,
        host=host,
        trajectory=series_h5 + fields,
        fields=fields,
        scratch=series_host + fields + ckpt,
        site_updates=B * N * L * L * steps,
    )


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().split()[0]
    except (OSError, IndexError):
        return None
    return int(text) if text.isdigit() else None  # "max" (cgroup v2 without a limit) is no number


def _cgroup_room() -> int | None:
    """Memory this process's cgroup (v2, else v1) may still take: limit − usage, or None without a limit.

    A SLURM job's memory limit is a cgroup limit: MemAvailable says what the node has, not the job."""
    rel = None
    try:
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            hid, ctrl, path = line.split(":", 2)
            if hid == "0" or "memory" in ctrl.split(","):
                rel = path
                if "memory" in ctrl.split(","):
                    break
    except (OSError, ValueError):
        return None
    if rel is None:
        return None
    rooms = []
    for base, limit, usage in (
        ("/sys/fs/cgroup", "memory.max", "memory.current"),
        ("/sys/fs/cgroup/memory", "memory.limit_in_bytes", "memory.usage_in_bytes"),
    ):
        here = Path(base + rel)
        while True:  # the tightest limit on the way up to the root counts
            lim, use = _read_int(str(here / limit)), _read_int(str(here / usage))
            if lim is not None and lim < 1 << 60 and use is not None:
                rooms.append(lim - use)
            if here == Path(base) or here.parent == here:
                break
            here = here.parent
    return min(rooms) if rooms else None


def _address_space_room() -> int | None:
    """What ``RLIMIT_AS`` still allows this process to map (soft limit − current virtual size), or None."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, ValueError, OSError):
        return None
    if soft == resource.RLIM_INFINITY:
        return None
    vm = 0
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                vm = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return max(0, soft - vm)


def host_available() -> int | None:
    """Memory this process can still get: the least of MemAvailable, the cgroup's room (a SLURM job's
    limit) and what ``ulimit -v`` (RLIMIT_AS) leaves; None where none of them is known."""
    known = [x for x in (_meminfo_available(), _cgroup_room(), _address_space_room()) if x is not None]
    return min(known) if known else None


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def device_free(device: str) -> tuple[int, str] | None:
    """(free bytes, name) of a CUDA device; None for the CPU or where CUDA is absent (a login node)."""
    if not device.startswith("cuda"):
        return None
    import warp as wp

    init_warp()
    if not wp.is_cuda_available():
        return None
    d = wp.get_device(device)
    return int(d.free_memory), d.name


def cpu_cores() -> int:
    """The cores this process may run on (its affinity mask: a SLURM job's or taskset's share)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def cpu_processes(cfg: Sweep, device: str) -> int:
    """Processes that run the batches of a local sweep on the CPU at once: ``run.processes``, where
    ``"auto"`` is the cores available (:func:`cpu_cores`); always 1 on a GPU or with Dask, and with
    ``run.concurrent > 1`` (batches in turns in one process instead).  Warp runs a CPU launch on one
    thread, so one process uses one core.  Refuses more processes than cores."""
    run = cfg.run
    if device != "cpu" or run.executor != "local" or run.concurrent > 1:
        if run.processes not in ("auto", 1) and device != "cpu":
            raise ConfigError(
                f"run.processes = {run.processes}: allowed 'auto' or 1 on {device} (processes share the CPU's "
                "cores; batches share a GPU through run.concurrent)"
            )
        return 1
    cores = cpu_cores()
    if run.processes == "auto":
        return cores
    if run.processes > cores:
        raise ConfigError(
            f"run.processes = {run.processes}: this machine lets the sweep use {cores} core(s); allowed 'auto' or "
            f"[1, {cores}]"
        )
    return int(run.processes)


#: with ``run.processes = "auto"`` batches go to processes of their own (and a (N, L) group is cut for
#: them) only where each keeps at least this many cell-site updates (≈ 20 s of one core at the 5e7/s
#: measured here): a process's start (Python, Warp, the kernels from the cache) costs a few seconds
SPLIT_MIN_UPDATES = 1e9


def batch_updates(cfg: Sweep, b: BatchSpec) -> float:
    return b.B * b.N * b.L**2 * cfg.protocol.total_steps


def run_processes(cfg: Sweep, device: str, batches: list[BatchSpec]) -> int:
    """Processes the batches actually run in at once: :func:`cpu_processes`, at most the batches, and for
    ``"auto"`` only the batches worth a process of their own (:data:`SPLIT_MIN_UPDATES`); 1 = this one."""
    p = min(cpu_processes(cfg, device), len(batches))
    avail = host_available()
    if avail is not None and batches and p > 1:  # no more at once than the host memory holds
        worst = max(batch_cost(cfg, b.n, b.box, b.L, b.B, device).host for b in batches)
        p = min(p, max(1, int(0.8 * avail // max(worst, 1))))
    if cfg.run.processes == "auto":
        p = min(p, sum(batch_updates(cfg, b) >= SPLIT_MIN_UPDATES for b in batches))
    return max(p, 1)


def in_turns(cfg: Sweep) -> int | None:
    """Batches at once without CPU worker processes: ``run.concurrent`` in turns in this process, or a
    Dask LocalCluster's workers (None: on other hosts, a Dask scheduler's)."""
    run = cfg.run
    if run.executor == "dask":
        return None if run.scheduler else run.workers
    return run.concurrent


def concurrency(cfg: Sweep, device: str = "cuda") -> int | None:
    """Batches that can run at once on this host: CPU worker processes where there are several
    (:func:`cpu_processes`), else :func:`in_turns`."""
    if cfg.run.executor == "local":
        p = cpu_processes(cfg, device)
        if p > 1:
            return p
    return in_turns(cfg)


def device_share(cfg: Sweep) -> int:
    """Batches that share one device at a time (``run.concurrent`` locally; a Dask worker has its own)."""
    return cfg.run.concurrent if cfg.run.executor == "local" else 1


@dataclass
class Resources:
    costs: list[Cost]
    device_free: tuple[int, str] | None
    host_available: int | None
    concurrency: int | None
    disk_free: int | None
    disk_path: str
    disk_need: int
    processes: int = 1  # CPU worker processes running the batches at once (cpu_processes)


def run_device(cfg: Sweep) -> str:
    """The device the sweep runs on, checked to exist here."""

    want = cfg.run.device
    try:
        device = resolve_device("cuda:0" if want == "cuda" else want)
    except ConfigError as e:
        raise ConfigError(f"run.{e}" if str(e).startswith("device") else str(e)) from None
    if device.startswith("cuda"):
        import warp as wp

        count = wp.get_cuda_device_count()
        if int(device.split(":")[1]) >= count:
            raise ConfigError(
                f"run.device = {want!r}: this machine has {count} CUDA device(s), cuda:0 … cuda:{count - 1}"
            )
    return device


def check_resources(
    cfg: Sweep, batches: list[BatchSpec], device: str, out: Path, finished=frozenset(), stored: bool = False
) -> Resources:
    """Refuse a plan that cannot run here: device memory, host memory, disk, Dask workers.

    ``finished``: ids of batches already complete in ``out`` (their disk is already used);
    ``stored``: the plan is the one a previous run stored in ``out`` (it cannot be re-packed).
    """
    hint = (
        "this RESULTS_DIR was planned on a larger device; resume there, or --new-run to re-plan"
        if stored
        else "lower run.max_batch"
    )
    costs = [batch_cost(cfg, b.n, b.box, b.L, b.B, device) for b in batches]
    free = device_free(device)
    if free is not None:
        for b, c in zip(batches, costs, strict=True):
            one = bytes_per_replica(cfg, b.n, b.box, b.L)
            if one > 0.9 * free[0]:
                raise ConfigError(
                    f"one replica of N = {b.N} with L = {b.L} needs {fmt_bytes(one)} of device memory; "
                    f"{free[1]} has {fmt_bytes(free[0])} free"
                )
            if c.device > 0.9 * free[0]:
                raise ConfigError(
                    f"batch {b.id} ({b.B} replicas of N = {b.N}) needs {fmt_bytes(c.device)} of device memory; "
                    f"{free[1]} has {fmt_bytes(free[0])} free ({hint})"
                )
        share = device_share(cfg)
        together = sum(sorted((c.device for c in costs), reverse=True)[:share])
        if share > 1 and len(batches) > 1 and together > 0.9 * free[0]:
            raise ConfigError(
                f"run.concurrent = {share}: the largest batches at once need {fmt_bytes(together)} of device "
                f"memory; {free[1]} has {fmt_bytes(free[0])} free (lower run.concurrent or run.max_batch)"
            )
    run = cfg.run
    if run.executor == "dask" and run.workers:
        cores = os.cpu_count() or 1
        if run.workers > cores:
            raise ConfigError(
                f"run.workers = {run.workers}: a LocalCluster of single-threaded workers on this host can use "
                f"at most its {cores} cores; allowed [1, {cores}] (or run.scheduler for a real cluster)"
            )
    avail, k = host_available(), concurrency(cfg, device)
    n_procs = run_processes(cfg, device, batches)
    procs = n_procs > 1  # each batch in a process of its own: a baseline each
    if cpu_processes(cfg, device) > 1:
        k = n_procs
    if k and run.executor == "local":
        k = min(k, max(len(batches), 1))  # never more at once than there are batches
    if avail is not None and k:
        worst = max(costs, key=lambda c: c.host)
        at_once = "workers" if run.executor == "dask" else "processes" if procs else "batches at once"
        times = f" × {k} {at_once}" if k > 1 else ""
        if run.executor == "local" and not procs:  # the k largest in one process: one baseline
            extra = sorted((c.host - BASELINE_HOST_BYTES for c in costs), reverse=True)[:k]
            need_host = BASELINE_HOST_BYTES + sum(extra)
        else:
            need_host = k * worst.host
        if k > 1:
            times += f" ({fmt_bytes(need_host)} in all)"
        if need_host > avail:
            b = batches[costs.index(worst)]
            raise ConfigError(
                f"batch {b.id} ({b.B} replicas of N = {b.N}, L = {b.L}) needs about {fmt_bytes(worst.host)} of host "
                f"memory{times}; {fmt_bytes(avail)} is available"
                + ("" if worst.fields > worst.host / 4 else f" ({hint})" if b.B > 1 or stored else "")
                + (
                    f" (field snapshots alone: {fmt_bytes(worst.fields)}; raise protocol.fields_every)"
                    if worst.fields > worst.host / 4
                    else ""
                )
            )
    todo = [c for b, c in zip(batches, costs, strict=True) if b.id not in finished]
    need = sum(c.trajectory for c in todo) + (k or 1) * max((c.scratch for c in todo), default=0)
    anc = existing_ancestor(out)
    try:
        disk_free = shutil.disk_usage(anc).free
    except OSError:
        disk_free = None
    if disk_free is not None and need > disk_free:
        fields = sum(c.fields for c in todo)
        raise ConfigError(
            f"the sweep needs up to {fmt_bytes(need)} of disk at {anc} (trajectories ≤ "
            f"{fmt_bytes(sum(c.trajectory for c in todo))}, of which field snapshots {fmt_bytes(fields)}; "
            f"running batches ≤ {fmt_bytes((k or 1) * max((c.scratch for c in todo), default=0))}); "
            f"{fmt_bytes(disk_free)} is free"
            + ("; raise protocol.fields_every or set it to 0" if fields > need / 4 else "")
        )
    return Resources(costs, free, avail, k, disk_free, str(anc), need, n_procs)


def fmt_bytes(x: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(x) < 1024 or unit == "TiB":
            return f"{x:.0f} {unit}" if unit == "B" else f"{x:.1f} {unit}"
        x /= 1024
    raise AssertionError
