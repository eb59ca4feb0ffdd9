"""How fast a relaxed N = 36 lattice loses its order at a high Péclet number: the measurement behind the
liquid start's defaults (``protocol.start = "liquid"``: ``melt_Pe``, ``melt_steps``; docs/choices.md).

Each replica is the sweep's lattice start (disks on the triangular lattice, relaxed at Pe = 0), then runs
at one melt Pe; |Ψ6| and ⟨|ΔN_nn|⟩ are sampled every ``--every`` steps.  Printed per melt Pe: the first
D_r t at which each replica's |Ψ6| falls below ``--level`` and the last D_r t at which it is above it
(order lost for good only after the latter), and the mean |Ψ6| and ⟨|ΔN_nn|⟩ of the last 1/D_r.

    python scripts/melt_protocol.py --pe 3 4.5 6 --replicas 2 --steps 80000 --out melt.json

CPU cost: replicas × len(pe) × (relax + steps) replica-steps, ≈ 1.1e-3 s each at N = 36, L = 41.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--d", type=float, default=0.1, help="deformability (default 0.1, the stiffest crystal)")
    ap.add_argument("--pe", type=float, nargs="+", default=[3.0, 4.5, 6.0], help="melt Péclet numbers")
    ap.add_argument("--replicas", type=int, default=2)
    ap.add_argument("--n", type=int, default=6, help="cells per row (N = n²)")
    ap.add_argument("--relax", type=int, default=10_000, help="Pe = 0 relaxation [steps]")
    ap.add_argument("--steps", type=int, default=80_000, help="steps at the melt Pe")
    ap.add_argument("--every", type=int, default=1000, help="sample interval [steps]")
    ap.add_argument("--level", type=float, default=0.5, help="|Ψ6| below this is disordered (the structural threshold)")
    ap.add_argument("--seed", type=int, default=35)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default="", help="write the series as JSON here")
    a = ap.parse_args(argv)

    from warp_pf import Simulator
    from warp_pf.analysis.neighbors import BondOrder
    from warp_pf.geometry import paper_box
    from warp_pf.params import ModelParams, Numerics, subdomain_for

    model = ModelParams()
    L = max(subdomain_for(model, a.d, pe) for pe in a.pe)
    points = [(a.d, pe) for pe in a.pe for _ in range(a.replicas)]
    seeds = [a.seed + k for k in range(len(points))]
    sim = Simulator.lattice(points, n=a.n, seeds=seeds, model=model, numerics=Numerics(L=L), device=a.device)
    t0 = time.perf_counter()
    sim.relax(a.relax)
    traj = sim.run(a.steps, a.every)
    wall = time.perf_counter() - t0
    box = paper_box(a.n)
    pos = traj["position"]  # (S, B, N, 2)
    S, B = pos.shape[:2]
    bo = BondOrder((box.Lx, box.Ly)).compute(pos.transpose(1, 0, 2, 3).reshape(B * S, -1, 2))
    psi6, defects = bo.psi6.reshape(B, S), bo.defects.reshape(B, S)
    drt = (traj["step"] - a.relax) * Numerics().dt * model.Dr  # D_r t since the melt began
    last = drt > drt[-1] - 1.0
    print(f"N = {a.n**2}, d = {a.d}, L = {L}, {B} replicas × {a.relax + a.steps} steps in {wall:.0f} s")
    print(f"status: {list(sim.status)}")
    rows = []
    for b, (_, pe) in enumerate(points):
        below = np.flatnonzero(psi6[b] < a.level)
        above = np.flatnonzero(psi6[b] >= a.level)
        first = float(drt[below[0]]) if len(below) else float("nan")
        final = float(drt[above[-1]]) if len(above) else 0.0
        r = dict(
            Pe=pe,
            seed=seeds[b],
            first_below=first,
            last_above=final,
            psi6_last=float(psi6[b][last].mean()),
            defects_last=float(defects[b][last].mean()),
        )
        rows.append(r)
        print(
            f"Pe {pe:4g} seed {seeds[b]}: |Ψ6| first < {a.level} at D_r t = {first:.2f}, last ≥ at {final:.2f}; "
            f"last 1/D_r: |Ψ6| = {r['psi6_last']:.3f}, ⟨|ΔN_nn|⟩ = {r['defects_last']:.3f}"
        )
    if a.out:
        with open(a.out, "w") as f:
            json.dump(
                dict(
                    args=vars(a),
                    L=L,
                    wall_s=wall,
                    drt=drt.tolist(),
                    rows=rows,
                    psi6=psi6.tolist(),
                    defects=defects.tolist(),
                ),
                f,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
