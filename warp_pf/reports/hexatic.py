"""Hexatic observables of a sweep: ``python -m warp_pf.reports.hexatic RESULTS_DIR [RESULTS_DIR ...]``.

Per (N, d, Pe) point, from the kept trajectories (docs/hexatic.md §5):

* always (every RESULTS_DIR keeps the |Ψ6|(t) series, whatever ``run.keep``): ⟨|Ψ6|⟩, χ6 pooled over
  the point's healthy replicas and per replica, the Binder cumulant U6, ⟨|ΔN_nn|⟩;
* where positions are kept (``run.keep = "full"``): on ``--snapshots`` frames per replica, evenly
  spaced over the production and ending at its last sample, g6(r) and C_G(r) pooled over the frames
  and replicas, their decay fits with bootstrap error bars and the structural phase
  (:mod:`warp_pf.analysis.hexatic_phase`: local order, free dislocations, KTHNY); the defect clusters of every frame —
  defect fraction, largest cluster, mean cluster size, the fraction of frames with a wrapping cluster
  and the pooled cluster-size distribution.

Writes ``hexatic.csv`` (one row per point), ``hexatic_correlations.npz`` (the curves), with
``--cluster-series`` ``defect_clusters.csv`` (the clusters of every kept sample) and, with
``--figures``, into the first RESULTS_DIR's ``figures/``: ``hexatic_correlations`` (g6 and C_G on
log–log axes with their fits), ``chi6`` (χ6 and U6 against Pe, one curve per N, and the growth of
the largest χ6 with N), ``cluster_sizes`` and one ``defect_clusters_N…_d…_Pe…`` snapshot per point
(Voronoi cells filled by their number of neighbours, bonds between defects drawn, wrapping clusters
in red).  ``--out DIR`` writes elsewhere (e.g. for a RESULTS_DIR committed read-only).
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.hexatic")

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .._version import add_version
from ..analysis.hexatic import DefectClusters, order_statistics, size_dependence
from ..analysis.hexatic_phase import StructuralPhase
from ..analysis.neighbors import bond_order as _bond_order
from ..analysis.neighbors import periodic_delaunay_bonds_many
from ..config import TIME_COLUMN, motile_drt
from ..results import ResultsDir, Trajectory, decode_status
from .hexatic_figures import draw_figures

NO_POSITIONS = (
    "{where}: no positions kept (run.keep = 'series'): g6, C_G and defect clusters need them; "
    "χ6 and U6 come from the |Ψ6| series"
)


@dataclass
class PositionSeries:
    """Where one replica's kept positions are: read only the snapshots asked for (a batch of 63 replicas
    of N = 900 over 600 samples holds 0.5 GB of them)."""

    path: str
    replica_index: int
    samples: int

    def __len__(self) -> int:
        return self.samples

    def read(self, idx: np.ndarray) -> np.ndarray:
        """Positions (len(idx), N, 2) [δx] at sample indices ``idx`` (increasing)."""
        return Trajectory(self.path).positions(self.replica_index, idx)


def read_replicas(results: list[str | Path]) -> list[dict]:
    """Every healthy replica of the RESULTS_DIRs: N, d, Pe, replica, box, |Ψ6|(t), ⟨|ΔN_nn|⟩(t), its
    positions when kept (a :class:`PositionSeries`, else None), the sample steps and the sweep's config hash."""
    out = []
    for res in results:
        files = ResultsDir(res).trajectory_files(recursive=True)
        if not files:
            raise FileNotFoundError(f"no trajectories under {res} (run the sweep first)")
        for f in files:
            v = Trajectory(f).hexatic_view()
            man, par, step = v["manifest"], v["parameters"], v["step"]
            N = int(man["n"]) ** 2
            status = decode_status(par["status"])
            for b in range(len(par["d"])):
                if status[b] != "ok":
                    continue
                pos = PositionSeries(str(f), b, len(step)) if v["has_positions"] else None
                out.append(
                    {
                        "N": N,
                        "d": float(par["d"][b]),
                        "Pe": float(par["Pe"][b]),
                        "replica": int(par["replica"][b]),
                        "box": v["box"],
                        "psi6": v["psi6"][:, b],
                        "defects": v["defects"][:, b],
                        "step": step,
                        "position": pos,
                        "config": v["config"],
                        "sweep": str(man.get("config_hash", "")),
                        "source": str(f),
                    }
                )
    return out


def snapshot_indices(n_samples: int, k: int) -> np.ndarray:
    """``k`` sample indices evenly spaced over a series of ``n_samples``, ending at its last sample."""
    if n_samples <= 0:
        return np.zeros(0, int)
    k = max(1, min(int(k), n_samples))
    return np.unique(n_samples - 1 - np.floor(np.arange(k) * n_samples / k).astype(int))


def _last(y: np.ndarray) -> float:
    """The value at the largest distance with pairs (NaN if none)."""
    y = y[np.isfinite(y)]
    return float(y[-1]) if y.size else float("nan")


def point_analysis(reps: list[dict], snapshots: int = 20) -> tuple[dict, dict]:
    """One point's row and curves from its replicas (same N, d, Pe)."""
    N, box = reps[0]["N"], reps[0]["box"]
    psi = np.concatenate([r["psi6"] for r in reps])
    st = order_statistics(psi, N)
    per = [order_statistics(r["psi6"], N) for r in reps]
    chis = np.array([p.chi6 for p in per])
    row = {
        "N": N,
        "d": reps[0]["d"],
        "Pe": reps[0]["Pe"],
        "sweep": reps[0]["sweep"],
        "replicas": len(reps),
        "samples": st.samples,
        "psi6_mean": st.mean,
        "chi6": st.chi6,
        "chi6_replica_mean": float(chis.mean()),
        "chi6_replica_spread": float(chis.std(ddof=1) / np.sqrt(len(chis))) if len(chis) > 1 else np.nan,
        "binder": st.binder,
        "defects_mean": float(np.mean(np.concatenate([r["defects"] for r in reps]))),
    }
    curves: dict = {}
    if any(r["position"] is None for r in reps):
        row["snapshots"] = 0
        return row, curves
    frames = []
    for r in reps:
        idx = snapshot_indices(len(r["position"]), snapshots)
        frames.append(r["position"].read(idx))
    P = np.concatenate(frames)
    bonds = periodic_delaunay_bonds_many(P, box)
    bos = [_bond_order(p, box, b) for p, b in zip(P, bonds, strict=True)]
    psi_loc = np.stack([b.psi6_local for b in bos])
    # frames of one replica are a time series: the bootstrap resamples blocks of them (docs/hexatic.md §3)
    groups = np.concatenate([np.full(len(f), i) for i, f in enumerate(frames)])
    sp = StructuralPhase(box).compute(P, psi_loc, np.stack([b.n_nn for b in bos]), bonds, groups)
    cor = sp.correlations_
    co = cor.coarse()
    cls = sp.clusters
    smax = max(len(c.size_counts) for c in cls)
    ns = np.zeros(smax)
    for c in cls:
        ns[: len(c.size_counts)] += c.size_counts
    row["snapshots"] = len(P)
    row.update(sp.row())
    row.update(
        {
            "g6_far": _last(co["g6"]),
            "CG_far": _last(co["C_G"]),
            "defect_fraction": float(np.mean([c.defect.mean() for c in cls])),
            "largest_cluster_fraction": float(np.mean([c.largest / N for c in cls])),
            "mean_cluster_size": float(np.mean([c.mean_cluster_size() for c in cls])),
            "percolation_probability": float(np.mean([c.percolating for c in cls])),
            "r_max": cor.r_max,
        }
    )
    curves = {
        "r": cor.r,
        "g6": cor.g6,
        "C_G": cor.C_G,
        "g": cor.g,
        "r_coarse": co["r"],
        "g6_coarse": co["g6"],
        "C_G_coarse": co["C_G"],
        "cluster_size_counts": ns,
        "fits": (sp.g6, sp.C_G),
        "last": (P[-1], bos[-1].n_nn, bonds[-1], cls[-1], bos[-1].psi6_local),
        "box": box,
        "spacing": cor.spacing,
    }
    return row, curves


def analyse(results: list[str | Path], snapshots: int = 20, say=print) -> tuple[pd.DataFrame, dict]:
    """The table of all points and their curves, keyed by (N, d, Pe, sweep): the shards of one sweep (one
    config hash) pool, two sweeps that share a point give two rows."""
    reps = read_replicas(results)
    groups: dict[tuple, list[dict]] = {}
    for r in reps:
        # shards of one sweep share its config hash and pool; two sweeps at one point stay two rows
        groups.setdefault((r["N"], round(r["d"], 9), round(r["Pe"], 9), r["sweep"]), []).append(r)
    rows, curves = [], {}
    if any(r["position"] is None for r in reps):
        say(NO_POSITIONS.format(where=", ".join(str(x) for x in results)))
    for key in sorted(groups):
        t = time.perf_counter()
        row, cv = point_analysis(groups[key], snapshots)
        row["analysis_s"] = time.perf_counter() - t
        rows.append(row)
        curves[key] = cv
    return pd.DataFrame(rows), curves


def cluster_series(results: list[str | Path]) -> pd.DataFrame:
    """Defect clusters of every kept sample of every healthy replica: one row per (replica, sample) with
    its step, defect fraction, number of clusters, largest cluster, mean non-wrapping cluster size, the
    largest cluster's charge and whether any cluster wraps along x / y (how percolation comes and goes)."""
    rows = []
    for r in read_replicas(results):
        if r["position"] is None:
            continue
        P = r["position"].read(np.arange(len(r["position"])))
        bonds = periodic_delaunay_bonds_many(P, r["box"])
        for k, (p, b) in enumerate(zip(P, bonds, strict=True)):
            cl = DefectClusters(r["box"]).compute(p, None, b)
            rows.append(
                {
                    "N": r["N"],
                    "d": r["d"],
                    "Pe": r["Pe"],
                    "sweep": r["sweep"],
                    "replica": r["replica"],
                    "step": int(r["step"][k]),
                    TIME_COLUMN: float(motile_drt(int(r["step"][k]), r["config"])),  # config.TIME_AXIS
                    "defect_fraction": float(cl.defect.mean()),
                    "clusters": len(cl.sizes),
                    "largest": cl.largest,
                    "largest_charge": int(cl.charge[0]) if len(cl.sizes) else 0,
                    "mean_cluster_size": cl.mean_cluster_size(),
                    "wraps_x": bool(cl.wraps[:, 0].any()) if len(cl.sizes) else False,
                    "wraps_y": bool(cl.wraps[:, 1].any()) if len(cl.sizes) else False,
                }
            )
    return pd.DataFrame(rows)


def save_curves(curves: dict, path: Path) -> None:
    arrays = {}
    for (N, d, pe, sweep), cv in curves.items():
        if not cv:
            continue
        tag = f"N{N}_d{d:g}_Pe{pe:g}_{sweep}"
        for k in ("r", "g6", "C_G", "g", "r_coarse", "g6_coarse", "C_G_coarse", "cluster_size_counts"):
            arrays[f"{tag}/{k}"] = np.asarray(cv[k], dtype=np.float64)
    np.savez_compressed(path, **arrays)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.reports.hexatic",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
    p.add_argument("results", nargs="+", help="RESULTS_DIR(s); shards of one sweep may be given together")
    p.add_argument("--snapshots", type=int, default=20, help="frames per replica for g6, C_G and clusters")
    p.add_argument("--figures", action="store_true", help="also draw the figures")
    p.add_argument("--out", help="where to write (default: the first RESULTS_DIR)")
    p.add_argument("--note", default="", help="a line printed on every figure (e.g. 'first look, D_r t = 4')")
    p.add_argument(
        "--cluster-series",
        action="store_true",
        help="also write defect_clusters.csv: the clusters of every kept sample (how percolation comes and goes)",
    )
    a = p.parse_args(argv)
    try:
        table, curves = analyse(a.results, a.snapshots)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out or a.results[0])
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "hexatic.csv", index=False)
    save_curves(curves, out / "hexatic_correlations.npz")
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(table.to_string(index=False))
        if table["N"].nunique() > 1:
            print(size_dependence(table).to_string(index=False))
    if a.cluster_series:
        cluster_series(a.results).to_csv(out / "defect_clusters.csv", index=False)
        print(f"wrote {out / 'defect_clusters.csv'}")
    if a.figures:
        for f in draw_figures(table, curves, out / "figures", a.note):
            print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
