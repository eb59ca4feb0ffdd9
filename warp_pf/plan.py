"""Planning a sweep: tasks packed into batches, what each batch is, what it will cost.

A *task* is one (N, d, Pe, replica).  Tasks of one N and one subdomain side L are
packed, in grid order, into as few batches as fit the device and the host; batches
never mix N or L.  Every batch has a *manifest* — the config hash, its points,
replicas and seeds, and the code version — that every file the batch writes carries,
so a rerun can tell which files belong to which batch of which sweep.

The resource checks (device and host memory, disk for trajectories and field
snapshots, Dask workers) run before anything is written and refuse with a
:class:`~warp_pf.params.ConfigError`; :func:`describe_plan` prints the same numbers.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import config as C
from . import layout
from ._version import __version__
from .config import Sweep
from .geometry import Box, triangular_lattice
from .params import ConfigError
from .simulator import Simulator, init_warp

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

BASELINE_HOST_BYTES = 512 << 20  # Python, Warp, NumPy, h5py, pandas of one process
PLAN_FORMAT = 2


@dataclass
class BatchSpec:
    """One launch group: replicas of one N, box and subdomain side L."""

    id: int
    n: int
    box: tuple[int, int]
    L: int = 41
    d: list[float] = field(default_factory=list)
    Pe: list[float] = field(default_factory=list)
    replica: list[int] = field(default_factory=list)
    seed: list[int] = field(default_factory=list)

    @property
    def B(self) -> int:
        return len(self.d)

    @property
    def N(self) -> int:
        return self.n * self.n

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BatchSpec:
        return cls(
            id=int(d["id"]),
            n=int(d["n"]),
            box=(int(d["box"][0]), int(d["box"][1])),
            L=int(d["L"]),
            d=[float(x) for x in d["d"]],
            Pe=[float(x) for x in d["Pe"]],
            replica=[int(x) for x in d["replica"]],
            seed=[int(x) for x in d["seed"]],
        )


# ---------------------------------------------------------------------- identity
def code_version() -> str:
    return __version__


def provenance() -> dict:
    """Where results came from (recorded, not compared): git commit of the code, Warp version."""
    out: dict = {"warp_pf": code_version(), "git": None}
    try:
        import warp

        out["warp"] = warp.__version__
    except ImportError:  # pragma: no cover
        out["warp"] = None
    try:
        r = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if r.returncode == 0:
            out["git"] = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def manifest(cfg: Sweep, spec: BatchSpec) -> dict:
    """What a batch is: every file of the batch carries this, and a rerun reuses a file only if it matches."""
    return {
        "format": PLAN_FORMAT,
        "config_hash": cfg.config_hash,
        "code_version": code_version(),
        "shard": cfg.run.shard,
        "batch": spec.id,
        "n": spec.n,
        "box": list(spec.box),
        "L": spec.L,
        "d": list(spec.d),
        "Pe": list(spec.Pe),
        "replica": list(spec.replica),
        "seed": list(spec.seed),
    }


def manifest_id(man: dict) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(man, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def manifest_difference(found: dict, expected: dict) -> str:
    """A short human description of how two manifests differ ('' if equal)."""
    if not isinstance(found, dict):
        return "no readable manifest"
    keys = sorted(set(found) | set(expected))
    diff = [k for k in keys if found.get(k) != expected.get(k)]
    if not diff:
        return ""
    parts = []
    for k in diff[:3]:
        a, b = found.get(k), expected.get(k)
        if isinstance(a, list) and len(json.dumps(a)) > 40:
            parts.append(f"{k} differs")
        else:
            parts.append(f"{k} {a!r} ≠ {b!r}")
    return ", ".join(parts) + (" …" if len(diff) > 3 else "")


# ---------------------------------------------------------------------- sizes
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


def concurrency(cfg: Sweep) -> int | None:
    """Batches that run at once on this host (None: on other hosts, a Dask scheduler's workers)."""
    run = cfg.run
    if run.executor == "dask":
        return None if run.scheduler else run.workers
    return run.concurrent


def device_share(cfg: Sweep) -> int:
    """Batches that share one device at a time (``run.concurrent`` locally; a Dask worker has its own)."""
    return cfg.run.concurrent if cfg.run.executor == "local" else 1


# ---------------------------------------------------------------------- packing
def batch_capacity(cfg: Sweep, n: int, L: int, device: str) -> int:
    """Most replicas of (n, L) in one batch: run.max_batch, half the free device memory, the host's share."""
    box = cfg.box(n)
    cap = cfg.run.max_batch
    per = bytes_per_replica(cfg, n, box, L)
    free = device_free(device)
    if free is not None:
        cap = min(cap, max(1, int(0.5 * free[0] / device_share(cfg) // per)))
    avail, k = host_available(), concurrency(cfg)
    if avail is not None and k:
        one = batch_cost(cfg, n, box, L, 1, device).host - BASELINE_HOST_BYTES
        if cfg.run.executor == "local":  # k batches in turns share one process (one baseline)
            budget = (0.8 * avail - BASELINE_HOST_BYTES) / k
        else:  # k worker processes, each with its own
            budget = 0.8 * avail / k - BASELINE_HOST_BYTES
        cap = min(cap, max(1, int(budget // max(one, 1))))
    return cap


def point_order(cfg: Sweep) -> list[tuple[int, int, float, float]]:
    """Every (n, L, d, Pe) point of the whole sweep, in the order batches are packed: by n, then L, then grid order."""
    out = []
    for n in cfg.sizes:
        by_L: dict[int, list] = {}
        for d, pe in cfg.points(n):
            by_L.setdefault(cfg.L_at(d, pe), []).append((d, pe))
        out += [(n, L, d, pe) for L in sorted(by_L) for d, pe in by_L[L]]
    return out


def shard_assignment(cfg: Sweep, k: int) -> list[int]:
    """The shard (0 … k-1) of each point of :func:`point_order`, balanced by cost.

    The points are cut, in packing order, into k contiguous runs of nearly equal cost
    (replicas · N · L² · steps): a point goes to the shard in which the middle of its cost
    falls.  Contiguous runs keep points of one (N, L) together, so a shard packs into as
    few batches as the whole sweep would; every shard's cost is within one point's cost
    of total/k.  Depends on the config only (never on the device or on other runs).
    """
    pts = point_order(cfg)
    cost = np.array([n * n * L * L for n, L, _, _ in pts], dtype=float)
    mid = np.cumsum(cost) - cost / 2
    return [min(k - 1, int(k * m / cost.sum())) for m in mid]


def check_shard(cfg: Sweep) -> None:
    """Refuse a shard count that leaves a shard without points (before anything is planned)."""
    sh = cfg.shard
    if sh is None:
        return
    i, k = sh
    counts = np.bincount(shard_assignment(cfg, k), minlength=k)
    if (counts == 0).any():
        most = next(
            j
            for j in range(min(k - 1, len(point_order(cfg))), 0, -1)
            if (np.bincount(shard_assignment(cfg, j), minlength=j) > 0).all()
        )
        raise ConfigError(
            f"run.shard = '{i}/{k}': this sweep's {len(point_order(cfg))} points cannot be cut into {k} shards "
            f"that each hold a point; allowed k ≤ {most}"
        )


def shard_tasks(cfg: Sweep) -> list[tuple[int, int, float, float, int]]:
    """The (n, L, d, Pe, replica) tasks this RESULTS_DIR runs: all of them, or those of ``run.shard``."""
    pts = point_order(cfg)
    sh = cfg.shard
    if sh is not None:
        owner = shard_assignment(cfg, sh[1])
        pts = [p for p, o in zip(pts, owner, strict=True) if o == sh[0]]
    return [(n, L, d, pe, r) for n, L, d, pe in pts for r in range(cfg.grid.replicas)]


def plan(cfg: Sweep, device: str) -> list[BatchSpec]:
    """Deterministic packing of every (n, d, Pe, replica) task (of the shard) into batches of one (n, L)."""
    g = cfg.grid
    groups: dict[tuple[int, int], list] = {}
    for n, L, d, pe, r in shard_tasks(cfg):
        groups.setdefault((n, L), []).append((d, pe, r))
    batches: list[BatchSpec] = []
    for (n, L), tasks in groups.items():
        cap = batch_capacity(cfg, n, L, device)
        nb = math.ceil(len(tasks) / cap)
        size = math.ceil(len(tasks) / nb)
        for k in range(nb):
            spec = BatchSpec(len(batches), n, cfg.box(n), L)
            for d, pe, r in tasks[k * size : (k + 1) * size]:
                spec.d.append(d)
                spec.Pe.append(pe)
                spec.replica.append(r)
                spec.seed.append(C.task_seed(g.seed, n, d, pe, r))
            batches.append(spec)
    return batches


def plan_document(cfg: Sweep, batches: list[BatchSpec]) -> dict:
    return {"format": PLAN_FORMAT, "config_hash": cfg.config_hash, "batches": [b.to_dict() for b in batches]}


def stored_plan(path: Path, cfg: Sweep) -> list[BatchSpec] | None:
    """The plan a previous run of this config stored (so a resume packs exactly as it did), else None."""
    try:
        doc = json.loads(path.read_text())
        if not (isinstance(doc, dict) and doc.get("format") == PLAN_FORMAT):
            return None
        if doc.get("config_hash") != cfg.config_hash:
            return None
        batches = [BatchSpec.from_dict(b) for b in doc["batches"]]
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return None
    # the stored plan must cover exactly the tasks this config asks for
    want = sorted((n, d, pe, r, L) for n, L, d, pe, r in shard_tasks(cfg))
    have = sorted((b.n, d, pe, r, b.L) for b in batches for d, pe, r in zip(b.d, b.Pe, b.replica, strict=True))
    if want != have or [b.id for b in batches] != list(range(len(batches))):
        return None
    return batches


# ---------------------------------------------------------------------- checks
@dataclass
class Resources:
    costs: list[Cost]
    device_free: tuple[int, str] | None
    host_available: int | None
    concurrency: int | None
    disk_free: int | None
    disk_path: str
    disk_need: int


def _existing_ancestor(p: Path) -> Path:
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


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
    avail, k = host_available(), concurrency(cfg)
    if k and run.executor == "local":
        k = min(k, max(len(batches), 1))  # never more at once than there are batches
    if avail is not None and k:
        worst = max(costs, key=lambda c: c.host)
        times = f" × {k} {'workers' if run.executor == 'dask' else 'batches at once'}" if k > 1 else ""
        if run.executor == "local":  # the k largest in one process: one baseline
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
    anc = _existing_ancestor(out)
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
    return Resources(costs, free, avail, k, disk_free, str(anc), need)


# ---------------------------------------------------------------------- time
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


def fmt_bytes(x: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(x) < 1024 or unit == "TiB":
            return f"{x:.0f} {unit}" if unit == "B" else f"{x:.1f} {unit}"
        x /= 1024
    raise AssertionError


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


def describe_plan(cfg: Sweep, batches: list[BatchSpec], res: Resources | None = None, rate_line: str = "") -> str:
    g, pr = cfg.grid, cfg.protocol
    sizes = cfg.sizes
    if g.points is not None:
        lines = [f"grid: points (d, Pe) = {[tuple(p) for p in g.points]}"]
    else:
        lines = [f"grid: d = {list(g.d)}"]
        if g.Pe is not None:
            lines.append(f"      Pe = {list(g.Pe)}")
        for k, v in g.Pe_for_n.items():
            lines.append(f"      Pe for n = {k}: {list(v)}")
    npts = sum(len(cfg.points(n)) for n in sizes)
    sh = cfg.shard
    mine = len({(b.n, d, pe) for b in batches for d, pe in zip(b.d, b.Pe, strict=True)})
    lines += [
        f"      {npts} (N, d, Pe) point{'s' if npts != 1 else ''} × {g.replicas} replicas, N in "
        f"{[n * n for n in sizes]}" + (f"; this is shard {sh[0]}/{sh[1]}: {mine} of the points" if sh else ""),
        f"protocol: relax {pr.relax_steps}, equilibrate {pr.equilibrate_steps}, produce "
        f"{pr.production_steps} steps, sample every {pr.sample_every} "
        f"({pr.production_steps // pr.sample_every} samples), checkpoint every {pr.checkpoint_every}"
        + (f", {cfg.protocol.field_count} field snapshots" if pr.fields_every else ""),
        f"{len(batches)} batch(es):",
    ]
    device = cfg.run.device
    costs = res.costs if res else [batch_cost(cfg, b.n, b.box, b.L, b.B, device) for b in batches]
    for b, c in zip(batches, costs, strict=True):
        lines.append(
            f"  batch {b.id:3d}: N = {b.N:4d}, L = {b.L}, box {b.box[0]}×{b.box[1]}, {b.B} replicas; "
            f"{fmt_bytes(c.device)} on the device, host ≤ {fmt_bytes(c.host)}, trajectory ≤ {fmt_bytes(c.trajectory)}"
            + (
                f" ({'structure rows' if cfg.run.keep == 'series' else 'fields'} {fmt_bytes(c.fields)})"
                if c.fields
                else ""
            )
            + f", checkpoint ≤ {fmt_bytes(b.B * state_bytes(b.n, b.box, b.L, itemsize(cfg)))}"
            + f"; {c.site_updates:.3e} cell-site updates"
        )
    total = sum(c.site_updates for c in costs)
    big = sum(c.site_updates for b, c in zip(batches, costs, strict=True) if b.L > 41)
    Ls = sorted({b.L for b in batches})
    lines.append(
        f"cost: {total:.3e} cell-site updates in all (∝ L² per cell and step: "
        + ", ".join(f"L = {L}: {L * L}" for L in Ls)
        + f"); {100 * big / total if total else 0:.0f}% of them spent on L > 41"
    )
    if res is not None:
        dev = max((c.device for c in costs), default=0)
        lines.append(
            f"memory: device ≤ {fmt_bytes(dev)} per batch"
            + (f" ({fmt_bytes(res.device_free[0])} free on {res.device_free[1]})" if res.device_free else "")
            + f"; host ≤ {fmt_bytes(max((c.host for c in costs), default=0))} per batch"
            + (f" × {res.concurrency} at once" if res.concurrency and res.concurrency > 1 else "")
            + (
                f" ({fmt_bytes(res.host_available)} available)"
                if res.host_available is not None and res.concurrency
                else " (not checked: remote workers)"
                if not res.concurrency
                else ""
            )
        )
        lines.append(
            f"disk: ≤ {fmt_bytes(res.disk_need)} still to write (trajectories before compression, plus segments "
            f"and checkpoints of running batches)"
            + (f"; {fmt_bytes(res.disk_free)} free at {res.disk_path}" if res.disk_free is not None else "")
        )
    if rate_line:
        lines.append(rate_line)
    return "\n".join(lines)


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
        k = device_share(cfg) if self.gpu else 1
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
        free = device_free(device)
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
        return f"time: no measured GPU rate for {model.name}, so no estimate (warp_pf.plan.MEASURED_RATES)"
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
