"""How much room a cell leaves in its subdomain near the thresholds of ``params.subdomain_for``.

``python scripts/subdomain_margin.py [--steps 1000000] [--replicas 8] [--n 6] [--device cuda:0] [--json FILE]``

For points just below each threshold of the rule (d·Pe < 2.5 → L = 41, < 6 → 51, beyond → 61,
at R = 12) and for the largest d·Pe of the paper's ranges (d ≤ 4, Pe ≤ 3), it runs ``--replicas`` replicas with
the rule's L and with the next smaller L (10 sites less), relaxes them 10⁴ steps, runs
``--steps`` steps with motility, and every ``--every`` steps measures each cell's *reach*: the
largest Chebyshev distance from the subdomain centre of a site with |φ| > numerics.border_tol
(0.25).  The outermost evolving ring sits at (L − 1)/2 − 2, so the margin in sites is
(L − 1)/2 − 2 − reach; a replica is stopped (left_subdomain) once |φ| on that ring passes
border_tol, i.e. at margin < 0.

Printed per (point, L): the largest reach over all cells, replicas and samples, the margin,
the 99th percentile of the per-sample reach, the largest border_max and how many replicas were
stopped.  The numbers quoted in docs/model.md ("Subdomains") come from this script.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

#: (d, Pe) just below each threshold of subdomain_for, at both ends of the paper's ranges
#: (d ≤ 4, Pe ≤ 3), and the grid's largest d·Pe
POINTS = [(0.85, 2.94), (2.0, 1.24), (4.0, 0.62), (2.0, 2.99), (3.0, 1.99), (4.0, 1.49), (4.0, 3.0)]


def reach(phi: np.ndarray, level: float) -> np.ndarray:
    """(B, N) largest Chebyshev distance from the subdomain centre of a site with |φ| > level."""
    L = phi.shape[-1]
    c = (L - 1) / 2
    yy, xx = np.mgrid[0:L, 0:L]
    cheb = np.maximum(np.abs(xx - c), np.abs(yy - c))
    return np.where(np.abs(phi) > level, cheb, 0.0).max(axis=(-2, -1))


def main(argv=None) -> int:
    from warp_pf import ModelParams, Numerics, Simulator
    from warp_pf.params import subdomain_for

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--every", type=int, default=10_000)
    p.add_argument("--relax", type=int, default=10_000)
    p.add_argument("--replicas", type=int, default=8)
    p.add_argument("--n", type=int, default=6, help="cells per row (N = n²)")
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    model, tol = ModelParams(), Numerics().border_tol
    # one simulator per subdomain side, holding every (point, L) that uses it
    runs: dict[int, list[tuple[float, float, int]]] = {}
    for d, pe in POINTS:
        rule = subdomain_for(model, d, pe)
        for L in (rule, rule - 10):
            runs.setdefault(L, []).append((d, pe, rule))
    rows = []
    for L, pts in sorted(runs.items()):
        t0 = time.perf_counter()
        reps = [(d, pe) for d, pe, _ in pts for _ in range(a.replicas)]
        seeds = list(range(1, len(reps) + 1))
        # force: rule − 10 may be below min_subdomain, which is the point of the measurement
        sim = Simulator.lattice(reps, n=a.n, seeds=seeds, numerics=Numerics(L=L), device=a.device, force=True)
        sim.relax(a.relax)
        samples = []
        for _ in range(a.steps // a.every):
            sim.advance(a.every, chunk=min(a.every, 1000))
            phi, _ = sim.fields()
            samples.append(reach(phi, tol))  # (B, N)
        r = np.stack(samples)  # (S, B, N)
        status, border = sim.status, sim.border_max
        for k, (d, pe, rule) in enumerate(pts):
            sl = slice(k * a.replicas, (k + 1) * a.replicas)
            rk = r[:, sl]
            ring = (L - 1) / 2 - 2
            row = {
                "d": d,
                "Pe": pe,
                "dPe": round(d * pe, 4),
                "L": L,
                "rule_L": rule,
                "ring": ring,
                "reach_max": float(rk.max()),
                "reach_p99": float(np.percentile(rk.max(axis=2), 99)),
                "margin": float(ring - rk.max()),
                "border_max": float(border[sl].max()),
                "stopped": int((status[sl] != "ok").sum()),
                "replicas": a.replicas,
            }
            rows.append(row)
            print(
                f"d = {d:4g}  Pe = {pe:4g}  d·Pe = {d * pe:5.2f}  L = {L} (rule {rule})  ring {ring:4.1f}  "
                f"reach max {row['reach_max']:4.1f} (p99 {row['reach_p99']:4.1f})  margin {row['margin']:4.1f}  "
                f"border_max {row['border_max']:.3g}  stopped {row['stopped']}/{a.replicas}",
                flush=True,
            )
        print(f"  L = {L}: {len(reps)} replicas, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"args": vars(a), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
