"""Throughput benchmark: ``python -m warp_pf.bench --B 1 8 64 256 --n 10``.

Prints cell-site updates per second (B·N·L²·steps / s) of the confluent
monolayer at the paper's defaults, and the memory bandwidth that implies against
a device-to-device copy measured in the same run.  The minimal traffic of one
forward-Euler cell-site update is one read and one write of φ (the stencil re-reads
hit cache); the area-implicit integrator's two passes need five accesses; the h
field (B·Ly·Lx, read + zero + scatter) is small next to B·N·L².  ``--h-sum float fixed``
also times the int64 fixed-point h (``numerics.h_sum = "fixed"``, bitwise reproducible runs).
``--concurrent 1 2 4`` times k batches of B replicas advanced in turns, each on its own CUDA
stream (``run.concurrent``, :mod:`warp_pf.turns`); the rate counts the cells of all k.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import warp as wp

from ._version import add_version
from .files import atomic_write_json
from .geometry import paper_sides
from .params import H_SUMS, Numerics
from .simulator import Simulator
from .turns import interleave
from .warp_runtime import resolve_device


def copy_bandwidth(device: str, nbytes: int = 1 << 30, reps: int = 10) -> float:
    """Device-to-device copy rate [bytes/s], counting bytes read plus bytes written."""
    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.empty(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    t = time.perf_counter()
    for _ in range(reps):
        wp.copy(b, a)
    wp.synchronize_device(device)
    return 2.0 * n * 4 * reps / (time.perf_counter() - t)


def profile_kernels(sim: Simulator, steps: int = 20) -> dict[str, float]:
    """Per-kernel device time [ms per step] of uncaptured steps (CUDA activity timing)."""
    wp.synchronize_device(sim.device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMSET)
    sim.advance(steps, capture=False)  # the launches a graph replays, one at a time so each is timed
    res = wp.timing_end()
    out: dict[str, float] = {}
    for r in res:
        name = r.name.split("_cuda_kernel")[0]
        out[name] = out.get(name, 0.0) + r.elapsed / steps
    return out


def bench_one(
    B: int,
    n: int,
    device: str,
    precision: str,
    steps: int,
    block_dim: int,
    relax: int,
    integrator: str = "euler",
    profile: bool = False,
    h_sum: str = "float",
    concurrent: int = 1,
) -> dict:
    nm = Numerics(precision=precision, integrator=integrator, h_sum=h_sum)
    pts = [(0.1 + 1.9 * (b % 4) / 3.0, 1.0) for b in range(B)]
    sims = [
        Simulator.lattice(
            pts,
            n=n,
            seeds=[k * B + b for b in range(B)],
            numerics=nm,
            device=device,
            block_dim=block_dim,
            stream=concurrent > 1,
        )
        for k in range(concurrent)
    ]
    chunk = min(steps, 100)
    for sim in sims:
        sim.relax(relax)
        sim.advance(chunk, chunk=chunk)  # capture + warm-up
        sim.synchronize()
    sim = sims[0]
    wp.synchronize_device(sim.device)
    t = time.perf_counter()
    # each queues all its steps on its own stream, then each waits: k batches in flight at once
    interleave([lambda s=s: s.advancing(steps, chunk) for s in sims], concurrent)
    wp.synchronize_device(sim.device)
    dt = time.perf_counter() - t
    kernels = profile_kernels(sim) if profile and concurrent == 1 and sim.device.startswith("cuda") else {}
    sites = concurrent * B * sim.N * sim.L**2
    rate = sites * steps / dt
    itemsize = np.dtype(nm.np_dtype).itemsize
    h_item = 8 if h_sum == "fixed" else itemsize  # fixed point: int64 counts
    h_bytes = 4 * concurrent * B * sim.box.Lx * sim.box.Ly * h_item  # read h, zero h_next, scatter (≈2 per site)
    # euler: read φ, write φ; area_implicit: read φ, write the explicit part, read both, write φ
    accesses = 2 if integrator == "euler" else 5
    bytes_per_step = accesses * sites * itemsize + h_bytes
    return {
        "B": B,
        "N": sim.N,
        "L": sim.L,
        "device": sim.device,
        "precision": precision,
        "integrator": integrator,
        "h_sum": h_sum,
        "concurrent": concurrent,
        "block_dim": sim.block_dim,
        "steps": steps,
        "seconds": dt,
        "steps_per_s": steps / dt,
        "site_updates_per_s": rate,
        "implied_bytes_per_s": bytes_per_step * steps / dt,
        "status_ok": all(bool(np.all(s.status == "ok")) for s in sims),
        "kernel_ms_per_step": kernels,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_version(p)
    p.add_argument("--B", type=int, nargs="+", default=[1, 8, 64, 256], help="replicas per batch")
    p.add_argument("--n", type=int, default=10, help="cells per row (N = n²)")
    p.add_argument("--device", default="auto")
    p.add_argument("--precision", nargs="+", default=["float32"], choices=["float32", "float64"])
    p.add_argument("--steps", type=int, default=None, help="timed steps (default: 2000 on CUDA, 10 on CPU)")
    p.add_argument(
        "--relax", type=int, default=None, help="untimed relaxation steps first (default: 200 on CUDA, 10 on CPU)"
    )
    p.add_argument("--block-dim", type=int, nargs="+", default=[128])
    p.add_argument("--integrator", nargs="+", default=["euler"], choices=["euler", "area_implicit"])
    p.add_argument(
        "--h-sum", nargs="+", default=["float"], choices=list(H_SUMS), help="numerics.h_sum: float atomics or int64"
    )
    p.add_argument(
        "--concurrent", type=int, nargs="+", default=[1], help="batches of B advanced at once in turns (run.concurrent)"
    )
    p.add_argument("--profile", action="store_true", help="CUDA: also print device time per kernel (--concurrent 1)")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = p.parse_args(argv)
    if min(paper_sides(a.n)) < Numerics().L:  # one line, not the simulator's traceback
        least = next(n for n in range(a.n, 1001) if min(paper_sides(n)) >= Numerics().L)
        print(f"error: --n {a.n}: the box {'×'.join(map(str, paper_sides(a.n)))} is smaller than the subdomain "
              f"L = {Numerics().L}; allowed --n ≥ {least}", file=sys.stderr)  # fmt: skip
        return 2
    device = resolve_device(a.device)
    cuda = device.startswith("cuda")
    # on the CPU a step of B = 256, N = 100 takes about a second: short defaults keep docs/performance.md's command to
    # minutes (the rate of a step does not depend on how relaxed the monolayer is; subnormals are flushed)
    steps = a.steps or (2000 if cuda else 10)
    relax = a.relax if a.relax is not None else (200 if cuda else 10)
    bw = copy_bandwidth(device, 1 << 30 if device.startswith("cuda") else 1 << 26, 10 if device != "cpu" else 3)
    print(f"device {device} ({wp.get_device(device).name}); copy bandwidth {bw / 1e9:.0f} GB/s (read + write)")
    rows = []
    hdr = f"{'B':>5} {'k':>2} {'N':>5} {'prec':>8} {'integrator':>13} {'h_sum':>5} {'blk':>4} {'steps/s':>9}"
    hdr += f" {'site-upd/s':>11}"
    hdr += f" {'GB/s':>7} {'%copy':>6}"
    print(hdr)
    configs = [(i, p, h, bd) for i in a.integrator for p in a.precision for h in a.h_sum for bd in a.block_dim]
    runs = [(c, B, k) for c in configs for B in a.B for k in a.concurrent]
    L = Numerics().L
    rate = None  # site updates per second of the last row: the next row's estimate
    for i, ((integ, prec, hs, bd), B, k) in enumerate(runs):
        # every step the row runs: relaxation, capture and warm-up chunk, timed steps
        work = k * B * a.n**2 * L**2 * (relax + min(steps, 100) + steps)
        eta = f"≈ {work / rate:.0f} s at the last row's rate" if rate else "the first row (with compilation)"
        print(f"[row {i + 1}/{len(runs)}] B = {B}, k = {k}, {prec}, {integ}, h {hs}, block {bd}: {eta}",
              file=sys.stderr, flush=True)  # fmt: skip
        r = bench_one(B, a.n, device, prec, steps, bd, relax, integ, a.profile, hs, k)
        rate = r["site_updates_per_s"]
        r["copy_bytes_per_s"] = bw
        r["bandwidth_fraction"] = r["implied_bytes_per_s"] / bw
        rows.append(r)
        print(
            f"{B:>5} {k:>2} {r['N']:>5} {prec:>8} {integ:>13} {hs:>5} {r['block_dim']:>4} {r['steps_per_s']:>9.1f} "
            f"{r['site_updates_per_s']:>11.3e} {r['implied_bytes_per_s'] / 1e9:>7.0f} "
            f"{100 * r['bandwidth_fraction']:>5.1f}%",
            flush=True,
        )
        for name, ms in r["kernel_ms_per_step"].items():
            print(f"      {name:<40} {ms:9.4f} ms/step")
    if a.json:
        atomic_write_json(a.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
