"""Per-step cost and memory of one replica against N, and the per-sample analysis at each N (CPU).

``python scripts/scaling_cpu.py [--n 10 20 30 50 70 100] [--steps 4] [--repeats 3] [--part steps analysis]
[--json docs/data/scaling_cpu.json] [--figure docs/figures/scaling_cpu.png]``

``steps``: one replica of N = n² cells on the paper's lattice (box 16 n × ⌊16 n √3/2⌋, L = 41,
float32, forward Euler) at (d, Pe) = (0.1, 2.0): the build time, the planned device bytes of
:mod:`warp_pf.layout` beside the bytes of the Warp arrays the simulator owns, the process's resident
memory after the build, and the wall time of ``--steps`` steps (one captured graph; after two
untimed steps that compile and capture), the fastest of ``--repeats``.  The step is O(N L²) plus
the O(Lx Ly) h buffers, so steps/s · N should be flat.

``analysis``: the per-sample analysis of :mod:`warp_pf.analysis.hexatic` on a lattice of the same N
with independent Gaussian displacements (σ = 0.1 spacing: a dense, solid-like configuration; Qhull's
cost depends on N, hardly on the configuration): the periodic Delaunay bonds and local Ψ6
(``BondOrder``), g6(r) and C_G(r) out to half the box (``Correlations``, with the S(q) peak), and the
defect clusters (``DefectClusters``), each the fastest of ``--repeats``.

Measured on the 2-core CPU machine, shared with other work (the fastest repeat is the one least
disturbed).  Numbers in docs/performance.md ("Large systems").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def step_row(n: int, steps: int, repeats: int) -> dict:
    from warp_pf import Simulator, layout
    from warp_pf.params import Numerics

    nm = Numerics(L=41)
    rss0 = _rss()
    t = time.perf_counter()
    sim = Simulator.lattice([(0.1, 2.0)], n=n, seeds=[1], numerics=nm, device="cpu")
    build = time.perf_counter() - t
    rss1 = _rss()
    sim.advance(2, chunk=2)  # compile (cached after the first size) and capture the 2-step graph
    sim.prepare(steps, chunk=steps)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        sim.advance(steps, chunk=steps)
        best = min(best, time.perf_counter() - t)
    t = time.perf_counter()
    sim.sample()
    read = time.perf_counter() - t
    N = sim.N
    row = {
        "n": n,
        "N": N,
        "box": [sim.box.Lx, sim.box.Ly],
        "L": sim.L,
        "build_s": build,
        "seconds_per_step": best / steps,
        "site_updates_per_s": N * sim.L**2 * steps / best,
        "sample_read_s": read,
        "device_bytes_planned": layout.replica_device_bytes(N, sim.L, (sim.box.Lx, sim.box.Ly), "float32"),
        "device_bytes_owned": sim.allocated_bytes(),
        "h_bytes": 3 * sim.box.Lx * sim.box.Ly * 4,
        "build_host_bytes_planned": layout.replica_build_bytes(N, sim.L, "float32"),
        "rss_after_build_bytes": rss1,
        "rss_build_increase_bytes": rss1 - rss0,
        "status": str(sim.status[0]),
    }
    del sim
    return row


def analysis_row(n: int, repeats: int) -> dict:
    from warp_pf.analysis.hexatic import Correlations, DefectClusters
    from warp_pf.analysis.neighbors import BondOrder, periodic_delaunay_bonds
    from warp_pf.geometry import paper_box, triangular_lattice

    box = paper_box(n)
    pts = triangular_lattice(n, box)
    rng = np.random.default_rng(n)
    pts = pts + rng.normal(0.0, 1.6, pts.shape)  # σ = 0.1 of the spacing 16
    L = (float(box.Lx), float(box.Ly))

    def best(f):
        out, b = None, np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            out = f()
            b = min(b, time.perf_counter() - t)
        return out, b

    bonds, t_del = best(lambda: periodic_delaunay_bonds(pts, L))
    bo, t_bo = best(lambda: BondOrder(L, workers=1).compute(pts[None]))
    cor, t_cor = best(lambda: Correlations(L, dr=4.0).compute(pts, bo.psi6_local[0]))
    cl, t_cl = best(lambda: DefectClusters(L).compute(pts, bo.n_nn[0], bonds))
    return {
        "n": n,
        "N": n * n,
        "delaunay_s": t_del,
        "bond_order_s": t_bo,
        "correlations_s": t_cor,
        "clusters_s": t_cl,
        "per_sample_s": t_bo + t_cor + t_cl,
        "r_max": float(cor.r_max),
    }


def chart(rows: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st, an = rows.get("steps", []), rows.get("analysis", [])
    fig, ax = plt.subplots(1, 2, figsize=(9.5, 3.8), constrained_layout=True)
    if st:
        N = np.array([r["N"] for r in st], float)
        sps = np.array([r["seconds_per_step"] for r in st])
        mem = np.array([r["device_bytes_planned"] for r in st], float)
        own = np.array([r["device_bytes_owned"] for r in st], float)
        rss = np.array([r["rss_after_build_bytes"] for r in st], float)
        a = ax[0]
        a.loglog(N, sps, "o-", color="#0072B2", label="CPU step (one core)")
        a.loglog(N, sps[0] * N / N[0], ":", color="0.5", label="∝ N")
        if an:
            Na = np.array([r["N"] for r in an], float)
            a.loglog(Na, [r["bond_order_s"] for r in an], "^-", color="#009E73", label="Delaunay + Ψ6 (every sample)")
            a.loglog(
                Na,
                [r["correlations_s"] + r["clusters_s"] for r in an],
                "s-",
                color="#D55E00",
                label="g6, C_G to L/2, clusters (per snapshot)",
            )
        a.set_xlabel("N (cells, one replica)")
        a.set_ylabel("wall time [s]")
        a.set_title("time per step / per sample")
        a.legend(fontsize=8)
        b = ax[1]
        b.loglog(N, mem / 2**20, "o-", color="#0072B2", label="device, planned (layout)")
        b.loglog(N, own / 2**20, "x", color="#009E73", ms=9, label="Warp arrays owned")
        b.loglog(N, rss / 2**20, "^-", color="#CC79A7", label="process RSS after build")
        b.loglog(N, mem[0] / 2**20 * N / N[0], ":", color="0.5", label="∝ N")
        b.set_xlabel("N (cells, one replica)")
        b.set_ylabel("memory [MiB]")
        b.set_title("memory of one replica")
        b.legend(fontsize=8)
    fig.suptitle("warp_pf on the CPU: L = 41, float32, forward Euler, paper box", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, nargs="+", default=[10, 20, 30, 50, 70, 100])
    p.add_argument("--steps", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--part", nargs="+", default=["steps", "analysis"], choices=["steps", "analysis"])
    p.add_argument("--json", default="docs/data/scaling_cpu.json")
    p.add_argument("--figure", default="docs/figures/scaling_cpu.png")
    a = p.parse_args(argv)
    path = Path(a.json)
    rows = json.loads(path.read_text()) if path.exists() else {}
    for part in a.part:
        rows[part] = []
        for n in a.n:
            r = step_row(n, a.steps, a.repeats) if part == "steps" else analysis_row(n, a.repeats)
            rows[part].append(r)
            print(json.dumps(r), flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rows, indent=1) + "\n")
    chart(rows, Path(a.figure))
    return 0


if __name__ == "__main__":
    sys.exit(main())
