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

On the CPU every row also gives the rate per core (``--threads 1 2``: one batch's steps on that many
threads, ``Simulator(threads=…)``) and that rate over the copy bandwidth of the same run: cell-site
updates per copied byte, a machine-independent measure of the step's efficiency (the authors' C
program, single-threaded double precision, reaches ≈ 6.2e-3 per byte on the 2-core machine of
docs/performance.md).  ``--profile`` on the CPU gives each kernel's time per step (each launch
replayed alone) and the Python cost of issuing a step's launches one by one (against the drive's
steps).  ``--rounds R`` times a row's ``--threads`` counts in R interleaved rounds, each at its median,
with the median speed-up over the first count (a shared machine's speed drifts within minutes).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import defaultdict

import numpy as np
import warp as wp

from ._version import add_version
from .files import atomic_write_json
from .geometry import paper_sides
from .params import H_SUMS, Numerics
from .simulator import Simulator
from .turns import interleave
from .warp_runtime import resolve_device


def copy_bandwidth(device: str, nbytes: int = 1 << 30, reps: int = 10, trials: int = 1) -> float:
    """Device-to-device copy rate [bytes/s], counting bytes read plus bytes written: the fastest of
    ``trials`` timings of ``reps`` copies (other work on the machine only slows a copy down)."""
    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.empty(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    best = 0.0
    for _ in range(trials):
        t = time.perf_counter()
        for _ in range(reps):
            wp.copy(b, a)
        wp.synchronize_device(device)
        best = max(best, 2.0 * n * 4 * reps / (time.perf_counter() - t))
    return best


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


def profile_cpu(sim: Simulator, steps: int = 20) -> dict[str, float]:
    """Per-kernel time [ms per step] of CPU steps, and ``python overhead`` (issuing a step's launches one by
    one from Python, less the same steps in the simulator's drive) and ``threads overhead`` (a threaded
    step, less its kernels' time over the threads).  Leaves the simulator's state advanced
    (and its cells' finish replayed: the state is for timing only afterwards)."""
    sim.prepare(steps, steps)
    t = time.perf_counter()
    sim.advance(steps, chunk=steps)
    graph = (time.perf_counter() - t) / steps
    out: dict[str, float] = {}
    if sim.threads == 1:
        t = time.perf_counter()
        sim.advance(steps, capture=False)
        out["python overhead"] = 1e3 * ((time.perf_counter() - t) / steps - graph)
    # each kernel of one step (every thread's share), recorded once and replayed alone
    if sim._cpu:
        P = sim.threads
        shares = [x for t in range(P) for x in sim._cpu_launches(sim._cur, sim._hq, t, P)]
        calls = [wp.launch(k, dim=d, inputs=i, block_dim=1, device="cpu", record_cmd=True) for k, d, i in shares]
    else:  # the CUDA kernels on the CPU: record what a step launches
        calls = []
        tiled = wp.launch_tiled
        wp.launch_tiled = lambda *a, **k: calls.append(tiled(*a, **k, record_cmd=True))
        try:
            sim.advance(1, capture=False)
        finally:
            wp.launch_tiled = tiled
    per: dict[str, float] = defaultdict(float)
    for cmd in calls:
        t = time.perf_counter()
        for _ in range(steps):
            cmd.launch()
        per[cmd.kernel.key] += 1e3 * (time.perf_counter() - t) / steps
    out.update(per)
    if sim.threads > 1:
        out["threads overhead"] = 1e3 * graph - sum(per.values()) / sim.threads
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
    threads: int = 1,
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
            threads=threads if device == "cpu" else None,
        )
        for k in range(concurrent)
    ]
    chunk = min(steps, 100)
    for sim in sims:
        sim.relax(relax)
        sim.advance(chunk, chunk=chunk)  # compilation + warm-up
        # every graph the timed steps replay, captured before the clock starts: a capture records each launch
        # from Python (CPU, N = 100: ≈ 130 ms a graph of 100 steps, half of it the gc.collect before it), which
        # at --steps 200 would add more than a step's time to each step
        sim.prepare(steps, chunk)
        sim.synchronize()
    sim = sims[0]
    wp.synchronize_device(sim.device)
    t = time.perf_counter()
    # each queues all its steps on its own stream, then each waits: k batches in flight at once
    interleave([lambda s=s: s.advancing(steps, chunk) for s in sims], concurrent)
    wp.synchronize_device(sim.device)
    dt = time.perf_counter() - t
    ok = all(bool(np.all(s.status == "ok")) for s in sims)
    kernels = {}
    if profile and concurrent == 1:
        kernels = profile_kernels(sim) if sim.device.startswith("cuda") else profile_cpu(sim)
    return {**_row(sim, B, precision, integrator, h_sum, concurrent, steps, dt, kernels), "status_ok": ok}


def _row(
    sim: Simulator, B: int, precision: str, integrator: str, h_sum: str, concurrent: int, steps: int, dt: float,
    kernels: dict,
) -> dict:  # fmt: skip
    """A bench row: ``concurrent`` batches like ``sim`` advanced ``steps`` steps in ``dt`` seconds."""
    nm = sim.numerics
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
        "threads": sim.threads,
        "steps": steps,
        "seconds": dt,
        "steps_per_s": steps / dt,
        "site_updates_per_s": rate,
        "implied_bytes_per_s": bytes_per_step * steps / dt,
        "status_ok": bool(np.all(sim.status == "ok")),
        "kernel_ms_per_step": kernels,
    }


def bench_threads(
    B: int,
    n: int,
    precision: str,
    steps: int,
    relax: int,
    integrator: str,
    h_sum: str,
    threads: list[int],
    rounds: int,
) -> list[dict]:
    """One CPU batch on each thread count of ``threads``, from the same state, timed in ``rounds``
    interleaved rounds of ``steps`` steps (thread counts in turn, so that a shared machine's slow minutes
    fall on every count alike).  One row each, as :func:`bench_one`'s, at the median time of a round, with
    ``speedup``: the median over rounds of the first count's time over this count's (the first count's
    own is 1).

    With one thread first, each count P > 1 also gets ``capacity``: what P independent one-thread copies
    of the batch, run side by side, do in a round over what one does alone (the median over rounds, timed
    in the same rounds) — what the machine gives P threads at that moment (a VM's cores may share a
    physical core, a neighbour's load, a lower clock) — and ``efficiency``: speedup over capacity, the
    threads' own loss."""
    nm = Numerics(precision=precision, integrator=integrator, h_sum=h_sum)
    pts = [(0.1 + 1.9 * (b % 4) / 3.0, 1.0) for b in range(B)]
    seeds = list(range(B))

    def batch(th: int) -> Simulator:
        sim = Simulator.lattice(pts, n=n, seeds=seeds, numerics=nm, device="cpu", threads=th)
        sim.relax(relax)
        sim.prepare(steps)
        sim.advance(min(steps, 100))  # warm-up
        return sim

    sims = [batch(th) for th in threads]
    copies = [batch(1) for _ in range(max(threads) - 1)] if threads[0] == 1 else []
    times = np.zeros((rounds, len(sims)))
    side = np.full((rounds, len(sims)), np.nan)  # P one-thread copies side by side
    for r in range(rounds):
        for i, sim in enumerate(sims):
            t = time.perf_counter()
            sim.advance(steps)
            times[r, i] = time.perf_counter() - t
            if copies and threads[i] > 1:
                together = [sims[0], *copies[: threads[i] - 1]]
                workers = [threading.Thread(target=c.advance, args=(steps,)) for c in together[1:]]
                t = time.perf_counter()
                for w in workers:
                    w.start()
                together[0].advance(steps)
                for w in workers:
                    w.join()
                side[r, i] = time.perf_counter() - t
    rows = []
    for i, sim in enumerate(sims):
        dt = float(np.median(times[:, i]))
        speedup = times[:, 0] / times[:, i]
        row = {
            **_row(sim, B, precision, integrator, h_sum, 1, steps, dt, {}),
            "rounds": rounds,
            "speedup": float(np.median(speedup)),
            "speedup_quartiles": [float(q) for q in np.percentile(speedup, [25, 75])],
        }
        if not np.isnan(side[0, i]):
            capacity = threads[i] * times[:, 0] / side[:, i]
            row["capacity"] = float(np.median(capacity))
            row["efficiency"] = float(np.median(speedup / capacity))
        rows.append(row)
    return rows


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
    p.add_argument(
        "--threads", type=int, nargs="+", default=[1], help="CPU: threads one batch's steps run on (Simulator threads)"
    )
    p.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="CPU: time the --threads counts of a row in this many interleaved rounds, each at its median, with "
        "its speed-up over the first count",
    )
    p.add_argument("--profile", action="store_true", help="also print the time per kernel (--concurrent 1)")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = p.parse_args(argv)
    if min(paper_sides(a.n)) < Numerics().L:  # one line, not the simulator's traceback
        least = next(n for n in range(a.n, 1001) if min(paper_sides(n)) >= Numerics().L)
        print(f"error: --n {a.n}: the box {'×'.join(map(str, paper_sides(a.n)))} is smaller than the subdomain "
              f"L = {Numerics().L}; allowed --n ≥ {least}", file=sys.stderr)  # fmt: skip
        return 2
    device = resolve_device(a.device)
    cuda = device.startswith("cuda")
    if a.rounds > 1 and (cuda or a.profile or a.concurrent != [1] or len(a.block_dim) > 1):
        print("error: --rounds times CPU thread counts only: not with CUDA, --profile, --concurrent or several "
              "--block-dim", file=sys.stderr)  # fmt: skip
        return 2
    if a.rounds < 1:
        print(f"error: --rounds {a.rounds}: allowed ≥ 1", file=sys.stderr)
        return 2
    if min(a.threads) < 1:
        print(f"error: --threads {min(a.threads)}: allowed ≥ 1 (threads one CPU batch's steps run on)", file=sys.stderr)
        return 2
    # on the CPU a step of B = 256, N = 100 takes about a second: short defaults keep docs/performance.md's command to
    # minutes (the rate of a step does not depend on how relaxed the monolayer is; subnormals are flushed)
    steps = a.steps or (2000 if cuda else 10)
    relax = a.relax if a.relax is not None else (200 if cuda else 10)
    # on the CPU the fastest of five (a shared machine's copies ranged 9–16 GB/s in one session; the ratio
    # upd/B/core divides by it)
    bw = copy_bandwidth(device, 1 << 30, 10) if cuda else copy_bandwidth(device, 1 << 26, 3, trials=5)
    print(f"device {device} ({wp.get_device(device).name}); copy bandwidth {bw / 1e9:.0f} GB/s (read + write)")
    rows = []
    hdr = f"{'B':>5} {'k':>2} {'N':>5} {'prec':>8} {'integrator':>13} {'h_sum':>5} {'blk':>4} {'steps/s':>9}"
    hdr += f" {'site-upd/s':>11}"
    hdr += f" {'GB/s':>7} {'%copy':>6}"
    cpu = device == "cpu"
    if cpu:  # per core, and per byte of the copy bandwidth above
        hdr += f" {'thr':>3} {'upd/s/core':>10} {'upd/B/core':>10}"
    configs = [(i, p, h, bd) for i in a.integrator for p in a.precision for h in a.h_sum for bd in a.block_dim]
    threads = a.threads if cpu else [1]
    rounds = a.rounds
    if rounds > 1:  # a row's thread counts timed together
        hdr += f" {'speed-up':>8} {'(quartiles)':>13} {'capacity':>8} {'effic.':>6}"  # over the first count
        print(f"speed-up: over --threads {threads[0]} in the same rounds", file=sys.stderr)
        runs = [(c, B, k, tuple(threads)) for c in configs for B in a.B for k in a.concurrent]
    else:
        runs = [(c, B, k, (th,)) for c in configs for B in a.B for k in a.concurrent for th in threads]
    print(hdr)
    L = Numerics().L
    rate = None  # site updates per second of the last row: the next row's estimate
    for i, ((integ, prec, hs, bd), B, k, ths) in enumerate(runs):
        # every step the row runs: relaxation, capture and warm-up chunk, timed steps
        work = k * B * a.n**2 * L**2 * (relax + min(steps, 100) + steps * rounds) * len(ths)
        eta = f"≈ {work / rate:.0f} s at the last row's rate" if rate else "the first row (with compilation)"
        th = " ".join(map(str, ths))
        print(f"[row {i + 1}/{len(runs)}] B = {B}, k = {k}, {prec}, {integ}, h {hs}, block {bd}, threads {th}: {eta}",
              file=sys.stderr, flush=True)  # fmt: skip
        if rounds > 1:
            got = bench_threads(B, a.n, prec, steps, relax, integ, hs, list(ths), rounds)
        else:
            got = [bench_one(B, a.n, device, prec, steps, bd, relax, integ, a.profile, hs, k, ths[0])]
        for r in got:
            _print_row(r, bw, cpu)
            rows.append(r)
        rate = got[0]["site_updates_per_s"]
    if a.json:
        atomic_write_json(a.json, rows)
    return 0


def _print_row(r: dict, bw: float, cpu: bool) -> None:
    """One row of the table, with its rate per core and per copied byte (``bw``) on the CPU."""
    B, k, prec, integ, hs = r["B"], r["concurrent"], r["precision"], r["integrator"], r["h_sum"]
    rate = r["site_updates_per_s"]
    r["copy_bytes_per_s"] = bw
    r["bandwidth_fraction"] = r["implied_bytes_per_s"] / bw
    r["site_updates_per_s_per_core"] = rate / r["threads"]
    r["updates_per_copied_byte"] = r["site_updates_per_s_per_core"] / bw  # per core
    line = (
        f"{B:>5} {k:>2} {r['N']:>5} {prec:>8} {integ:>13} {hs:>5} {r['block_dim']:>4} {r['steps_per_s']:>9.1f} "
        f"{r['site_updates_per_s']:>11.3e} {r['implied_bytes_per_s'] / 1e9:>7.0f} "
        f"{100 * r['bandwidth_fraction']:>5.1f}%"
    )
    if cpu:
        line += f" {r['threads']:>3} {r['site_updates_per_s_per_core']:>10.3e} {r['updates_per_copied_byte']:>10.2e}"
    if "speedup" in r:
        lo, hi = r["speedup_quartiles"]
        line += f" {r['speedup']:>7.2f}x {lo:>6.2f}–{hi:<6.2f}"
        if "capacity" in r:
            line += f" {r['capacity']:>7.2f}x {r['efficiency']:>6.2f}"
    print(line, flush=True)
    for name, ms in r["kernel_ms_per_step"].items():
        print(f"      {name:<40} {ms:9.4f} ms/step")


if __name__ == "__main__":
    sys.exit(main())
