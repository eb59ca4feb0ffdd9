"""Figures of a sweep: ``python -m warp_pf.reports.phase_diagram RESULTS_DIR [--points d,Pe ...]``.

Draws into RESULTS_DIR/figures (PNG and vector PDF):

* ``phase_diagram``: per N, the (d, Pe) points coloured by label (solid / liquid /
  SL, method A) over a heat map of ⟨|Ψ6|⟩, and a second row with the heat map of
  the standard error of |Ψ6| with the two thresholds of method A drawn on it (SM Figs. S3,
  S7); Pe = 0 points, where D̄_eff is undefined, are drawn by their structural label
  (⟨|Ψ6|⟩ > 0.5: solid) with a black edge, and ``phase_diagram_labels.csv`` records the
  label each point was drawn with;
* ``phase_diagram_sl``: the intermittent (SL) region by method A and by method B side by
  side, one column per N (SM Fig. S8);
* ``psi6_series``: |Ψ6|(t) and its PDF for chosen points (main text Fig. 3);
* ``msd``: replica-averaged MSD curves (SM Fig. S1);
* ``fss_collapse``: the finite-size-scaling collapse when several N share a d (SM Fig. S12),
  with the bootstrap over replicas (from replicas.csv) as its error and the SM's 1 %-rise errors
  beside it.

Heat-map tiles span midpoint to midpoint between grid values and stop at the first and
last sampled value (no tile reaches outside the sampled range), ticks sit at the grid's
values, and the colours are colour-blind safe (cividis/viridis maps, Okabe–Ito markers).
When RESULTS_DIR/config.json sets the label thresholds away from the paper's (a short run
scales them, see ensembles/demo.toml), the figures say so.  Everything is read from the
tables and the observables of the trajectories (MSD curves included), so a RESULTS_DIR
kept with ``run.keep = "series"`` (no positions, no fields) draws the same figures.
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.phase_diagram")

import argparse
import sys
from pathlib import Path

import pandas as pd

from .._version import add_version
from ..results import ResultsDir
from .curves import default_series_points, draw_fss, draw_msd, draw_series
from .figures import draw_phase_diagram, draw_sl_methods


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.reports.phase_diagram",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
    p.add_argument("results", help="a sweep's output directory (holds points.csv)")
    p.add_argument("--points", nargs="*", default=None, metavar="d,Pe", help="points for the |Ψ6| series figure")
    p.add_argument("--labels", default="label_A", choices=["label_A", "label_B", "label_dynamical"])
    a = p.parse_args(argv)
    res = Path(a.results)
    pts_file = res / "points.csv"
    if not pts_file.exists():
        print(f"error: {pts_file} not found (run the sweep first)", file=sys.stderr)
        return 2
    points = pd.read_csv(pts_file)
    sweep = ResultsDir(res).sweep()
    made = draw_phase_diagram(points, res / "figures", a.labels, sweep=sweep)
    made += draw_sl_methods(points, res / "figures", sweep=sweep)
    if a.points is None:
        chosen = default_series_points(points)
    else:
        chosen = [tuple(float(v) for v in s.split(",")) for s in a.points]
    made += draw_series(res, chosen)
    made += draw_msd(res)
    rep_file = res / "replicas.csv"
    made += draw_fss(points, res, pd.read_csv(rep_file) if rep_file.exists() else None)
    for m in made:
        print(m)
    return 0


if __name__ == "__main__":
    sys.exit(main())
