"""D̄_eff of every replica of a sweep: ``python -m warp_pf.reports.msd RESULTS_DIR [--window A B]``,
from the MSD curves its trajectories keep (or their positions), fitted by :func:`warp_pf.analysis.msd.d_eff`.
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.msd")

import argparse
import sys
from pathlib import Path

import numpy as np

from .._version import add_version
from ..analysis.msd import MSD, d_eff
from ..results import ResultsDir, Trajectory


def replica_msds(path) -> tuple[dict, np.ndarray, list[np.ndarray]]:
    """(read_h5md dict, lag times [δt], per-replica MSD curves [δx²]) of one batch trajectory.

    The curves the sweep stored in the file (``observables/msd``: the same :func:`msd_fft` of the
    same positions, present whatever ``run.keep``).  Raises ``FileNotFoundError`` for a file
    without them (written by an older warp_pf) whose positions are not kept either.
    """
    path = Path(path)
    t = Trajectory(path).read()
    if "msd" in t["observables"]:
        m = np.asarray(t["observables"]["msd"], dtype=np.float64)
        return t, np.asarray(t["lag_time"], dtype=np.float64), [m[:, b] for b in range(m.shape[1])]
    if "position" in t:
        dt = t["time"][1] - t["time"][0]
        curves = [MSD().compute(t["position"][:, b], dt) for b in range(t["position"].shape[1])]
        return t, curves[0].lag_time, [c.msd for c in curves]
    raise FileNotFoundError(f"{path.name} keeps neither MSD curves (observables/msd) nor positions")


def main(argv=None) -> int:
    """Print D̄_eff of every replica of a sweep's RESULTS_DIR (positions, or the stored MSD curves)."""
    p = argparse.ArgumentParser(prog="python -m warp_pf.reports.msd", description=main.__doc__)
    add_version(p)
    p.add_argument("results")
    p.add_argument("--window", type=float, nargs=2, default=None, help="fit window as fractions of the longest lag")
    a = p.parse_args(argv)
    files = ResultsDir(a.results).trajectory_files()
    if not files:
        print(f"error: no trajectories in {a.results}/trajectories", file=sys.stderr)
        return 2
    print(f"{'file':<16} {'d':>6} {'Pe':>6} {'replica':>7} {'D_eff':>11}")
    for f in files:
        try:
            t, lag, curves = replica_msds(f)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        cfg = t["config"]
        window = tuple(a.window or cfg["analysis"]["deff_window"])
        par = t["parameters"]
        for b, m in enumerate(curves):
            r = d_eff(m, lag, float(par["v0"][b]), cfg["model"]["Dr"], window)
            print(f"{f.name:<16} {par['d'][b]:>6g} {par['Pe'][b]:>6g} {int(par['replica'][b]):>7d} {r.value:>11.4e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
