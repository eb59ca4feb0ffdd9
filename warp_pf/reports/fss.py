"""The fine FSS grid from a pilot: ``python -m warp_pf.reports.fss PILOT_RESULTS_DIR [--d D] [--points K]``
prints the ``[grid.Pe_for_n]`` table of the FSS ensemble, centred on each N's drop of ⟨|Ψ6|⟩(Pe)
(:func:`warp_pf.analysis.fss.pilot_drops`, :func:`warp_pf.analysis.fss.fine_grid`).
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.fss")

import argparse
import sys

import pandas as pd

from .._version import add_version
from ..analysis.fss import fine_grid, pilot_drops
from ..results import ResultsDir


def main(argv=None) -> int:
    """Print the fine [grid.Pe_for_n] table of the FSS ensemble from a pilot sweep's points.csv."""
    p = argparse.ArgumentParser(prog="python -m warp_pf.reports.fss", description=main.__doc__)
    add_version(p)
    p.add_argument("results", help="the pilot's RESULTS_DIR (e.g. results/fss_d0.1_pilot)")
    p.add_argument("--d", type=float, default=0.1, help="deformability of the FSS (default 0.1)")
    p.add_argument("--points", type=int, default=20, help="fine Pe values per N (default 20)")
    a = p.parse_args(argv)
    pts_file = ResultsDir(a.results).points_csv
    if not pts_file.exists():
        print(f"error: {pts_file} not found (run the pilot first)", file=sys.stderr)
        return 2
    points = pd.read_csv(pts_file)
    try:
        drops = pilot_drops(points, a.d)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not drops:
        print(f"error: no points at d = {a.d:g} in {pts_file}", file=sys.stderr)
        return 2
    for n, dr in sorted(drops.items()):
        print(
            f"# N = {n * n}: Pe_half = {dr.pe_half:.4g}, 20–80 % width {dr.width:.3g} (pilot step {dr.step:g})",
            file=sys.stderr,
        )
        if not dr.inside:
            print(
                f"warning: N = {n * n}: no pilot point inside the drop; its width is an upper bound, "
                f"so the fine grid may be coarser than needed (refine the pilot near Pe = {dr.pe_half:.3g})",
                file=sys.stderr,
            )
    print("[grid.Pe_for_n]")
    for n, dr in sorted(drops.items()):
        g = fine_grid(dr, points=a.points)
        print(f'"{n}" = {{ start = {g["start"]:.10g}, stop = {g["stop"]:.10g}, step = {g["step"]:.10g} }}')
    return 0


if __name__ == "__main__":
    sys.exit(main())
