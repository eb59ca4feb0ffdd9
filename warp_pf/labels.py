"""Labelling, in one place: a replica's analysis columns from its kept series, a batch's rows relabelled
under other [analysis] settings, and a point's row pooled from its replicas (docs/model.md §5).

The rules on numbers (thresholds, methods A and B, undecided, stationarity) are
:mod:`warp_pf.analysis.phases`; this module applies them to a sweep's rows under its
:class:`warp_pf.config.Sweep`'s [analysis] settings.

A point (N, d, Pe) pools its healthy replicas:

* ``D_eff``: mean of the replicas' D̄_eff (the least-squares slope is linear in the MSD,
  so this equals the fit of the replica-averaged MSD);
* ``psi6_mean``, ``psi6_sem``: mean and docs/model.md §5 standard error of the pooled |Ψ6| series
  (:func:`warp_pf.analysis.phases.pool_psi6`); ``psi6_replica_spread``: std of the replica means / √replicas;
* method B per replica: ``n_intermittent`` counts the healthy replicas whose own defect signal is
  intermittent (:func:`warp_pf.analysis.phases.is_intermittent`); the point is SL when most of them are and
  D̄_eff is above threshold (:func:`warp_pf.analysis.phases.label_point_b`); ``n_jumps`` (summed) and
  ``fraction_liquid`` (of the pooled time) are informative;
* ``D_eff_se`` (std of the replicas' D_eff / √replicas) and ``psi6_sem_se`` (the replica jackknife of
  ``psi6_sem``, :func:`warp_pf.analysis.phases.psi6_sem_error`): the errors of the two numbers the labels
  compare with thresholds; ``undecided`` where either lies within two of its errors of its threshold
  (:func:`warp_pf.analysis.phases.undecided`), beside the labels, which are still given;
* ``n_nonstationary``: healthy replicas whose production changed phase between its halves
  (:func:`warp_pf.analysis.phases.stationarity`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from .analysis.msd import d_eff
from .analysis.phases import (
    dynamical_label,
    intermittency,
    is_intermittent,
    label_method_a,
    label_method_b,
    label_point_b,
    pool_intermittency,
    pool_psi6,
    psi6_sem_error,
    replica_psi6_threshold,
    stationarity,
    structural_label,
    undecided,
)
from .config import Sweep
from .rows import ANALYSIS_COLUMNS, POINT_COLUMNS


def replica_analysis(cfg: Sweep, status: str, v0: float, psi6, defects, msd, lags) -> dict:
    """The analysis columns of one replica from its |Ψ6|(t), ⟨|ΔN_nn|⟩(t) and MSD curve (docs/model.md §5).

    Its own method-A label compares its SE(|Ψ6|) with the point's threshold scaled for one replica's
    samples (:func:`warp_pf.analysis.phases.replica_psi6_threshold`); ``stationary`` and the half means
    say whether its production changed phase between the halves (:func:`warp_pf.analysis.phases.stationarity`).
    A replica that is not healthy (``status`` ≠ 'ok') gets NaN numbers and its status as labels.
    """

    an, th = cfg.analysis, cfg.thresholds
    Dr, dt = cfg.model.Dr, cfg.numerics.dt
    sample_dt = cfg.protocol.sample_every * dt
    psi6, defects = np.asarray(psi6, np.float64), np.asarray(defects, np.float64)
    nan = float("nan")
    if status != "ok":
        out = dict.fromkeys(ANALYSIS_COLUMNS, nan)
        out.update(psi6_n=0, n_jumps=-1, intermittent=False, stationary=False)
        out["label_dynamical"] = out["label_A"] = out["label_B"] = status
        return out
    S = psi6.size
    de = d_eff(np.asarray(msd, np.float64), np.asarray(lags, np.float64), float(v0), Dr, an.deff_window)
    inter = intermittency(defects, sample_dt, Dr, th.defects, th.min_duration)
    st = pool_psi6([S], [float(psi6.mean())], [float(psi6.var())])
    halves = stationarity(psi6, defects, th)
    out = {
        "D_eff": float(de.value),
        "psi6_mean": float(psi6.mean()),
        "psi6_var": float(psi6.var()),
        "psi6_n": S,
        "psi6_sem": st.sem,
        "defects_mean": float(defects.mean()),
        "n_jumps": int(inter.n_jumps),
        "fraction_liquid": float(inter.fraction_liquid),
        "intermittent": is_intermittent(inter.n_jumps, inter.fraction_liquid, th),
        "psi6_first": halves.psi6.first,
        "psi6_second": halves.psi6.second,
        "defects_first": halves.defects.first,
        "defects_second": halves.defects.second,
        "stationary": halves.stationary,
    }
    out["label_dynamical"] = dynamical_label(out["D_eff"], th)
    one = replace(th, psi6_sem=replica_psi6_threshold(th, cfg.grid.replicas))
    out["label_A"] = label_method_a(out["D_eff"], out["psi6_sem"], one)
    out["label_B"] = label_method_b(out["D_eff"], out["n_jumps"], th, out["fraction_liquid"])
    return out


def relabel_rows(cfg: Sweep, rows: pd.DataFrame, psi6, defects, msd) -> pd.DataFrame:
    """The replica rows of one batch with their analysis columns recomputed from the kept series under
    this config's [analysis] settings (the simulation columns unchanged)."""
    lags = cfg.lag_times
    out = rows.copy()
    new = [
        replica_analysis(cfg, str(r["status"]), float(r["v0"]), psi6[:, b], defects[:, b], msd[:, b], lags)
        for b, (_, r) in enumerate(rows.iterrows())
    ]
    for col in ANALYSIS_COLUMNS:
        out[col] = pd.Series([x[col] for x in new], index=out.index, dtype=object).infer_objects()
    return out


def aggregate(rows: pd.DataFrame, cfg: Sweep) -> pd.DataFrame:
    """One row per (N, d, Pe) from the replica rows (healthy replicas only, pooled as the module doc says)."""

    th = cfg.thresholds
    out = []
    for (N, d, Pe), g in rows.groupby(["N", "d", "Pe"], sort=True):
        ok = g[g["status"] == "ok"]
        n_ok = len(ok)
        r = {
            "N": N,
            "d": d,
            "Pe": Pe,
            "L": int(g["L"].iloc[0]),
            "alpha": g["alpha"].iloc[0],
            "K": g["K"].iloc[0],
            "v0": g["v0"].iloc[0],
            "replicas": len(g),
            "n_ok": n_ok,
        }
        if n_ok:
            st = pool_psi6(ok["psi6_n"], ok["psi6_mean"], ok["psi6_var"])
            jumps, frac = pool_intermittency(ok["n_jumps"], ok["fraction_liquid"], ok["psi6_n"])
            de = ok["D_eff"].to_numpy(float)
            r.update(
                D_eff=float(de.mean()),
                D_eff_se=float(de.std(ddof=1) / np.sqrt(n_ok)) if n_ok > 1 else np.nan,
                psi6_mean=st.mean,
                psi6_sem=st.sem,
                psi6_sem_se=psi6_sem_error(ok["psi6_n"], ok["psi6_mean"], ok["psi6_var"]),
                psi6_replica_spread=st.replica_spread,
                defects_mean=float(ok["defects_mean"].to_numpy(float).mean()),
                n_jumps=jumps,
                fraction_liquid=frac,
                n_intermittent=int(ok["intermittent"].astype(bool).sum()),
                # NaN (a stored table from before the column that could not be relabelled) flags nothing
                n_nonstationary=sum(isinstance(v, bool | np.bool_) and not v for v in ok["stationary"]),
            )
            r["label_dynamical"] = dynamical_label(r["D_eff"], th)
            r["label_A"] = label_method_a(r["D_eff"], r["psi6_sem"], th)
            r["label_B"] = label_point_b(r["D_eff"], r["n_intermittent"], n_ok, th)
            r["label_structural"] = structural_label(st.mean)
            r["undecided"] = undecided(r["D_eff"], r["D_eff_se"], r["psi6_sem"], r["psi6_sem_se"], th).any
        else:
            r.update(
                D_eff=np.nan,
                D_eff_se=np.nan,
                psi6_mean=np.nan,
                psi6_sem=np.nan,
                psi6_sem_se=np.nan,
                psi6_replica_spread=np.nan,
                defects_mean=np.nan,
                n_jumps=-1,
                fraction_liquid=np.nan,
                n_intermittent=0,
                n_nonstationary=0,
                label_dynamical="failed",
                label_A="failed",
                label_B="failed",
                label_structural="failed",
                undecided=False,
            )
        out.append(r)
    return pd.DataFrame(out, columns=POINT_COLUMNS)
