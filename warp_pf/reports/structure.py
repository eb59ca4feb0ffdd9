"""The structure table of a sweep: ``python -m warp_pf.reports.structure RESULTS_DIR`` writes
``structure.csv``, one row per (N, d, Pe) point from the field snapshots of its trajectories (or the
per-cell rows a ``run.keep = "series"`` run kept of them): shape index, eccentricity; overlap χ,
contour area and neighbour distance by defect class, with the KS tests of SM Table S2
(:mod:`warp_pf.analysis.structure` computes them).
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from .._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.reports.structure")

import argparse
import sys

import numpy as np
import pandas as pd

from .._version import add_version
from ..analysis.structure import (
    KS_NULLS,
    KS_PAIRS,
    STRUCTURE_COLUMNS,
    by_defect,
    defect_frames,
    defect_ks,
    replica_structure,
)
from ..results import ResultsDir, Trajectory, decode_status

#: what a RESULTS_DIR without field snapshots lacks, for the error messages of structure and movie
NO_FIELDS = (
    "no field snapshots in {results}/trajectories: the sweep ran with protocol.fields_every = 0, "
    "or with run.keep = 'series', which keeps the observables only; rerun with fields_every > 0 "
    "and run.keep = 'full'"
)


#: what a RESULTS_DIR without snapshots of either kind lacks, for the structure table
NO_SNAPSHOTS = (
    "no field snapshots and no structure rows in {results}/trajectories: the sweep ran with "
    "protocol.fields_every = 0; rerun with fields_every > 0 (run.keep = 'series' keeps the structure rows)"
)


def structure_table(
    results,
    runs: int | None = None,
    permutations: int = 999,
    boot: int = 500,
    seed: int = 0,
    null: str = "lattice",
    smoothed: bool = False,
):
    """One row per (N, d, Pe) point: shape, and χ, A, d_nn by defect class with the KS tests of SM Table S2.

    Replicas with status 'ok' are pooled by stacking their frames (frames are selected
    per run, so a defect in one replica never admits a defect-free frame of another);
    ``runs`` keeps only the first ``runs`` healthy replicas by replica index (the SM's KS
    table pools two runs).  Class means and the KS tests use the frames in which defects
    exist; shape index, asphericity (q²/(4π) = P²/(4πA) of the same contour, the authors' statistic) and
    eccentricity average all frames and cells; ``smoothed`` adds ``asphericity_smoothed``, on the authors'
    smoothed contour (:func:`warp_pf.analysis.shape.smoothed_shape`; from kept fields only, NaN where a run
    kept only the per-cell rows).  The KS tests are run at every
    point, whatever its label; the labels (method A and, if present, B, from points.csv) stand
    beside them ('unknown' without points.csv), so a point the paper calls liquid but we label
    solid still gets its D and p.  Per comparison of :data:`KS_PAIRS`: ``ks_chi_<pair>_D``, its
    bootstrap interval ``_D_lo`` … ``_D_hi``, the randomisation p-value ``_p`` (resolution
    1/(permutations + 1); its null ``ks_null``, one of :data:`warp_pf.analysis.structure.KS_NULLS`:
    :func:`defect_ks`), the null's median D ``_D_null``, the sample sizes ``_n`` and, for comparison
    only, the p-value of a test that takes every sample as independent ``_p_iid``.
    """
    rd = ResultsDir(results)
    labels: dict = {}
    pts = rd.points_csv
    if pts.exists():
        for _, r in pd.read_csv(pts).iterrows():
            key = (int(r["N"]), round(float(r["d"]), 9), round(float(r["Pe"]), 9))
            labels[key] = {c: r[c] for c in ("label_A", "label_B") if c in r}

    # first the parameters only (cheap), to choose the replicas of every point …
    groups: dict = {}
    for f in rd.trajectory_files():
        traj = Trajectory(f)
        # the fields (run.keep = "full"), or the per-cell rows made from them as the run went ("series")
        if traj.snapshot_source() is None:
            continue
        par = traj.parameters(("d", "Pe", "replica", "status"))
        N = traj.snapshot_cells()
        for b, st in enumerate(decode_status(par["status"])):
            if st != "ok":
                continue
            key = (N, round(float(par["d"][b]), 9), round(float(par["Pe"][b]), 9))
            groups.setdefault(key, []).append((int(par["replica"][b]), f, b))
    chosen = {key: sorted(v, key=lambda e: e[0])[: runs if runs else None] for key, v in groups.items()}
    # … then each file once, for the replicas chosen from it
    per_file: dict = {}
    for key, v in chosen.items():
        for rep, f, b in v:
            per_file.setdefault(f, []).append((key, rep, b))
    measured: dict = {}
    for f, todo in sorted(per_file.items()):
        t = Trajectory(f).read()
        for key, rep, b in todo:
            if "fields" in t:
                measured[(key, rep)] = replica_structure(t, b, smoothed)
            else:
                measured[(key, rep)] = {k: np.asarray(t["structure"][k][:, b]) for k in STRUCTURE_COLUMNS}
        del t
    rows = []
    for key in sorted(chosen):
        reps = [measured[(key, rep)] for rep, _, _ in chosen[key]]
        cat = {k: np.concatenate([r[k] for r in reps]) for k in reps[0] if all(k in r for r in reps)}
        group = np.concatenate([np.full(len(r["n_nn"]), k) for k, r in enumerate(reps)])
        lab = labels.get(key, {})
        keep = defect_frames(cat["n_nn"])
        row = {
            "N": key[0],
            "d": key[1],
            "Pe": key[2],
            "label_A": lab.get("label_A", "unknown"),
            **({"label_B": lab["label_B"]} if "label_B" in lab else {}),
            "replicas": len(reps),
            "frames": int(keep.size),
            "defect_frames": int(keep.sum()),
            "shape_index": float(np.nanmean(cat["q"])) if np.isfinite(cat["q"]).any() else np.nan,
            "asphericity": float(np.nanmean(cat["q"] ** 2 / (4 * np.pi))) if np.isfinite(cat["q"]).any() else np.nan,
            **(
                {
                    "asphericity_smoothed": float(np.nanmean(cat["asph_smoothed"]))
                    if "asph_smoothed" in cat and np.isfinite(cat["asph_smoothed"]).any()
                    else np.nan
                }
                if smoothed
                else {}
            ),
            "eccentricity": float(np.nanmean(cat["ecc"])) if np.isfinite(cat["ecc"]).any() else np.nan,
        }
        for name in ("chi", "area", "d_nn"):
            g = by_defect(cat[name][keep], cat["n_nn"][keep])
            m = {c: float(np.nanmean(g[c])) if np.isfinite(g[c]).any() else np.nan for c in g}
            for c in ("negative", "positive", "all"):
                row[f"{name}_{c}"] = m[c]
            # the SM's relative differences between defect types (≈ 1 % for A, ≈ 12 % for d_nn)
            row[f"{name}_neg_pos_rel"] = (m["negative"] - m["positive"]) / m["all"] if m["all"] else np.nan
        ks = defect_ks(cat["chi"], cat["n_nn"], group, permutations=permutations, boot=boot, seed=seed, null=null)
        row["ks_permutations"] = permutations
        row["ks_null"] = null
        for pair, _, _ in KS_PAIRS:
            r = ks[pair]
            row[f"ks_chi_{pair}_D"] = r.statistic
            row[f"ks_chi_{pair}_D_lo"], row[f"ks_chi_{pair}_D_hi"] = r.ci
            row[f"ks_chi_{pair}_D_null"] = r.null_median
            row[f"ks_chi_{pair}_p"] = r.pvalue
            row[f"ks_chi_{pair}_p_iid"] = r.pvalue_iid
            row[f"ks_chi_{pair}_n"] = f"{r.n1}/{r.n2}"
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    """Shape index, eccentricity; overlap χ, contour area, neighbour distance by defect class (field snapshots)."""
    p = argparse.ArgumentParser(prog="python -m warp_pf.reports.structure", description=main.__doc__)
    add_version(p)
    p.add_argument("results")
    p.add_argument(
        "--runs", type=int, default=None, help="pool only the first RUNS healthy replicas per point (the SM: 2)"
    )
    p.add_argument(
        "--permutations",
        type=int,
        default=999,
        help="permutations of the KS tests' null (p-values down to 1/(PERMUTATIONS + 1); default 999)",
    )
    p.add_argument("--boot", type=int, default=500, help="bootstrap resamples of the KS distances' intervals")
    p.add_argument(
        "--null",
        choices=KS_NULLS,
        default="lattice",
        help="the KS tests' null: the class tracks moved by the lattice's translations and reflections (default; "
        "holds under spatial correlation) or by any permutation (exact only for exchangeable cells)",
    )
    p.add_argument(
        "--smoothed-shape",
        action="store_true",
        help="also the asphericity of the authors' smoothed contour (kept fields only; ≈ 7 ms a cell and snapshot)",
    )
    a = p.parse_args(argv)
    if a.runs is not None and a.runs < 1:
        print("error: --runs must be at least 1", file=sys.stderr)
        return 2
    if a.permutations < 0 or a.boot < 0:
        print("error: --permutations and --boot must be at least 0", file=sys.stderr)
        return 2
    df = structure_table(a.results, a.runs, a.permutations, a.boot, null=a.null, smoothed=a.smoothed_shape)
    if df.empty:
        print("error: " + NO_SNAPSHOTS.format(results=a.results), file=sys.stderr)
        return 2
    out = ResultsDir(a.results).structure_csv
    df.to_csv(out, index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(df.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
