"""Labelling, in one place: a replica's analysis columns from its kept series, a batch's rows relabelled
under other [analysis] settings, and a point's row pooled from its replicas (docs/model.md §5).

The rules on numbers (thresholds, methods A and B, undecided, stationarity) are
:mod:`warp_pf.analysis.phases`, the two rule sets (the authors' scripts, ours) :mod:`warp_pf.analysis.rules`,
whether a run can decide a label :mod:`warp_pf.analysis.decide`; this module applies them to a sweep's rows
under its :class:`warp_pf.config.Sweep`'s [analysis] settings.

A point (N, d, Pe) pools its healthy replicas:

* ``D_eff``: mean of the replicas' D_eff (under the authors' rules each is 0 where its slope is ≤ 0 or
  v0 = 0; under ours the least-squares slope is linear in the MSD, so the mean is the fit of the
  replica-averaged MSD); ``D_eff_se`` the std of the replicas' / √n_ok;
* ``psi6_mean``; ``psi6_sem``: √(Σ SE_r²)/R under the authors' rules, the pooled series' standard error
  under ours (:func:`warp_pf.analysis.rules.point_se`), ``psi6_sem_se`` its replica jackknife;
  ``psi6_replica_spread``: std of the replica means / √replicas;
* method B per replica: ``n_intermittent`` counts the healthy replicas whose own smoothed defect signal is
  intermittent; the point is SL when most of them are and D̄_eff is above threshold
  (:func:`warp_pf.analysis.phases.label_point_b`); ``n_jumps`` (summed) and ``fraction_liquid`` are
  informative;
* ``msd_alpha``: the exponent of the replicas' mean MSD over the fit window, from their ``msd_early`` and
  ``msd_late``; ``psi6_tau``, ``psi6_spans``: the mean of the replicas' |Ψ6| correlation times and the
  correlation times a series spans (:mod:`warp_pf.analysis.decide`);
* a label the run cannot decide reads 'undecided' (the MSD not asymptotic over the window, |Ψ6| spanning
  too few correlation times for SE(|Ψ6|), method B unable to hold its jumps); ``undecided`` is set and
  ``why_undecided`` says why, also where D̄_eff or SE(|Ψ6|) lies within two of its errors of its threshold
  (:func:`warp_pf.analysis.phases.undecided`; those labels are kept);
* ``n_nonstationary``: healthy replicas whose production changed phase between its halves
  (:func:`warp_pf.analysis.phases.stationarity`).

A replica's own method-A label compares its SE(|Ψ6|) with the point's threshold × √n_ok
(:func:`in_point_context`, once the point's healthy replicas are known).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from .analysis.decide import (
    DECIDED,
    Decision,
    Samples,
    close_to_threshold_reasons,
    decide_d_eff,
    decide_method_b,
    decide_psi6_sem,
    effective_samples,
    join_reasons,
    label_or_undecided,
    msd_blocks,
    pooled_exponent,
    pooled_samples,
)
from .analysis.msd import d_eff
from .analysis.phases import (
    UNDECIDED_SE,
    dynamical_label,
    is_intermittent,
    label_method_a,
    label_method_b,
    label_point_b,
    pool_intermittency,
    pool_psi6,
    replica_psi6_threshold,
    stationarity,
    structural_label,
    undecided,
)
from .analysis.rules import point_se, replica_d_eff, replica_intermittency, replica_se
from .config import Sweep
from .rows import ANALYSIS_COLUMNS, POINT_COLUMNS


def _scoped(scope: str, d: Decision) -> Decision:
    """``d`` with its reason prefixed by the labels it makes undecided."""
    return d if d.decided else Decision(False, f"{scope}: {d.reason}")


def _window_blocks(cfg: Sweep):
    """The lags [D_r t] of the fit window's first and last third (the same for every replica)."""
    b = msd_blocks(np.ones(len(cfg.lag_times)), cfg.lag_times * cfg.model.Dr, cfg.deff_window_drt)
    return b.t_early, b.t_late


def decided_labels(
    cfg: Sweep, D: float, se: float, n_jumps: int, fraction: float, alpha: float, samples: Samples, v0: float, n: int
) -> dict:
    """A replica's labels (raw comparisons made 'undecided' where the run cannot decide them) and its
    ``why_undecided``, from its numbers; ``n`` the replicas its point's threshold is shared among."""
    th = cfg.thresholds
    dyn = dynamical_label(D, th)
    A = label_method_a(D, se, replace(th, psi6_sem=replica_psi6_threshold(th, n)))
    B = label_method_b(D, n_jumps, th, fraction)
    dd, ds, db = _decisions(cfg, dyn, alpha, samples, v0)
    return {
        "label_dynamical": label_or_undecided(dyn, dd),
        "label_A": label_or_undecided(A, dd, ds),
        "label_B": label_or_undecided(B, dd, db),
        "why_undecided": join_reasons([_scoped("all labels", dd), _scoped("method A", ds), _scoped("method B", db)]),
    }


def _decisions(cfg: Sweep, dyn: str, alpha: float, samples: Samples, v0: float) -> tuple[Decision, ...]:
    """Whether D̄_eff's verdict ``dyn``, SE(|Ψ6|)'s comparison and method B's reach can be decided.

    At v0 = 0 nothing is measured (the authors' rules set D_eff = 0 there, ours label by structure)."""
    if not v0 > 0:
        return DECIDED, DECIDED, DECIDED
    dd = decide_d_eff(dyn, alpha, cfg.deff_window_drt)
    sample_drt = cfg.drt(cfg.protocol.sample_every)
    ds = decide_psi6_sem(samples, sample_drt=sample_drt) if dyn == "liquid" else DECIDED
    db = decide_method_b(dyn, cfg.method_b_jumps[0], cfg.analysis.min_jumps)
    return dd, ds, db


def replica_analysis(cfg: Sweep, status: str, v0: float, psi6, defects, msd, lags) -> dict:
    """The analysis columns of one replica from its |Ψ6|(t), ⟨|ΔN_nn|⟩(t) and MSD curve (docs/model.md §5),
    under the sweep's rule set.

    Its own method-A label compares its SE(|Ψ6|) with the point's threshold scaled for one replica's
    share of the samples, here of ``grid.replicas`` (:func:`in_point_context` scales it by the replicas
    that finished); ``stationary`` and the half means say whether its production changed phase between
    the halves (:func:`warp_pf.analysis.phases.stationarity`); ``msd_alpha`` and ``psi6_spans`` whether the
    run can decide its labels (:mod:`warp_pf.analysis.decide`).  A replica that is not healthy
    (``status`` ≠ 'ok') gets NaN numbers and its status as labels.
    """

    an, th, rs = cfg.analysis, cfg.thresholds, cfg.rules
    Dr, dt = cfg.model.Dr, cfg.numerics.dt
    sample_dt = cfg.protocol.sample_every * dt
    psi6, defects = np.asarray(psi6, np.float64), np.asarray(defects, np.float64)
    nan = float("nan")
    if status != "ok":
        out = dict.fromkeys(ANALYSIS_COLUMNS, nan)
        out.update(psi6_n=0, n_jumps=-1, intermittent=False, stationary=False, why_undecided="")
        out["label_dynamical"] = out["label_A"] = out["label_B"] = status
        return out
    S = psi6.size
    lags = np.asarray(lags, np.float64)
    msd = np.asarray(msd, np.float64)
    fit = d_eff(msd, lags, float(v0), Dr, an.deff_window)
    jumps, frac = replica_intermittency(rs, defects, th.defects, th.min_duration, Dr, sample_dt)
    halves = stationarity(psi6, defects, th)
    blocks = msd_blocks(msd, lags * Dr, cfg.deff_window_drt)
    samples = effective_samples([psi6])
    out = {
        "D_eff": replica_d_eff(rs, float(fit.value), float(fit.slope), float(v0)),
        "psi6_mean": float(psi6.mean()),
        "psi6_var": float(psi6.var()),
        "psi6_n": S,
        "psi6_sem": replica_se(rs, psi6),
        "defects_mean": float(defects.mean()),
        "n_jumps": int(jumps),
        "fraction_liquid": float(frac),
        "intermittent": is_intermittent(jumps, frac, th),
        "psi6_first": halves.psi6.first,
        "psi6_second": halves.psi6.second,
        "defects_first": halves.defects.first,
        "defects_second": halves.defects.second,
        "stationary": halves.stationary,
        "msd_early": blocks.early,
        "msd_late": blocks.late,
        "msd_alpha": pooled_exponent([blocks.early], [blocks.late], blocks.t_early, blocks.t_late),
        "psi6_tau": samples.tau,
        "psi6_spans": samples.spans,
    }
    out.update(
        decided_labels(
            cfg, out["D_eff"], out["psi6_sem"], jumps, frac, out["msd_alpha"], samples, float(v0), cfg.grid.replicas
        )
    )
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


def _has(g: pd.DataFrame, *cols: str) -> bool:
    """Whether the rows carry these columns with values (a stored table from before them does not)."""
    return all(c in g and g[c].notna().any() for c in cols)


def in_point_context(rows: pd.DataFrame, cfg: Sweep) -> pd.DataFrame:
    """The replica rows with each healthy replica's own method-A label (and its ``why_undecided``) under
    its point's threshold × √n_ok, n_ok the point's replicas that finished healthy: a point whose third
    replica failed pools two replicas' samples.  Rows from before the decision columns are left as
    they are."""
    if rows.empty or not _has(rows, "msd_alpha", "psi6_tau"):
        return rows
    out = rows.copy()
    for _, g in rows.groupby(["N", "d", "Pe"], sort=False):
        ok = g[g["status"] == "ok"]
        for i, r in ok.iterrows():
            n = int(r["psi6_n"])
            tau = float(r["psi6_tau"])
            if not np.isfinite(tau):  # a batch that kept another version's columns (it could not be relabelled)
                continue
            samples = Samples(n, n, tau, n / tau, n / tau)
            lab = decided_labels(
                cfg,
                float(r["D_eff"]),
                float(r["psi6_sem"]),
                int(r["n_jumps"]),
                float(r["fraction_liquid"]),
                float(r["msd_alpha"]),
                samples,
                float(r["v0"]),
                len(ok),
            )
            for k, v in lab.items():
                out.at[i, k] = v
    return out


def aggregate(rows: pd.DataFrame, cfg: Sweep) -> pd.DataFrame:
    """One row per (N, d, Pe) from the replica rows (healthy replicas only, pooled as the module doc says)."""

    th, rs = cfg.thresholds, cfg.rules
    t_early, t_late = _window_blocks(cfg)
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
            sem, sem_se = point_se(rs, ok["psi6_n"], ok["psi6_var"], ok["psi6_mean"])
            jumps, frac = pool_intermittency(ok["n_jumps"], ok["fraction_liquid"], ok["psi6_n"])
            de = ok["D_eff"].to_numpy(float)
            judged = _has(ok, "msd_early", "msd_late", "psi6_tau")
            alpha = pooled_exponent(ok["msd_early"], ok["msd_late"], t_early, t_late) if judged else np.nan
            samples = pooled_samples(ok["psi6_n"], ok["psi6_tau"]) if judged else pooled_samples([], [])
            r.update(
                D_eff=float(de.mean()),
                D_eff_se=float(de.std(ddof=1) / np.sqrt(n_ok)) if n_ok > 1 else np.nan,
                psi6_mean=st.mean,
                psi6_sem=sem,
                psi6_sem_se=sem_se,
                psi6_replica_spread=st.replica_spread,
                msd_alpha=alpha,
                psi6_tau=samples.tau,
                psi6_spans=samples.spans if judged else np.nan,
                defects_mean=float(ok["defects_mean"].to_numpy(float).mean()),
                n_jumps=jumps,
                fraction_liquid=frac,
                n_intermittent=int(ok["intermittent"].astype(bool).sum()),
                # NaN (a stored table from before the column that could not be relabelled) flags nothing
                n_nonstationary=sum(isinstance(v, bool | np.bool_) and not v for v in ok["stationary"]),
            )
            dyn = dynamical_label(r["D_eff"], th)
            A = label_method_a(r["D_eff"], r["psi6_sem"], th)
            B = label_point_b(r["D_eff"], r["n_intermittent"], n_ok, th)
            # a table from before the decision columns is not judged on them (its closeness to the
            # thresholds still is)
            dd, ds, db = _decisions(cfg, dyn, alpha, samples, float(r["v0"])) if judged else (DECIDED,) * 3
            u = undecided(r["D_eff"], r["D_eff_se"], r["psi6_sem"], r["psi6_sem_se"], th)
            close_d, close_s = _close(u.d_eff, u.psi6_sem, n_ok)
            r["label_dynamical"] = label_or_undecided(dyn, dd)
            r["label_A"] = label_or_undecided(A, dd, ds)
            r["label_B"] = label_or_undecided(B, dd, db)
            r["label_structural"] = structural_label(st.mean)
            why = join_reasons(
                [
                    _scoped("all labels", dd),
                    _scoped("method A", ds),
                    _scoped("method B", db),
                    _scoped("all labels (kept)", close_d),
                    _scoped("method A (kept)", close_s),
                ]
            )
            r["undecided"] = bool(why)
            r["why_undecided"] = why
        else:
            r.update(
                D_eff=np.nan,
                D_eff_se=np.nan,
                psi6_mean=np.nan,
                psi6_sem=np.nan,
                psi6_sem_se=np.nan,
                psi6_replica_spread=np.nan,
                msd_alpha=np.nan,
                psi6_tau=np.nan,
                psi6_spans=np.nan,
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
                why_undecided="",
            )
        out.append(r)
    return pd.DataFrame(out, columns=POINT_COLUMNS)


def _close(d_eff: bool, psi6_sem: bool, n_ok: int) -> tuple[Decision, Decision]:
    """:func:`warp_pf.analysis.phases.undecided`'s two flags as (D̄_eff's, SE(|Ψ6|)'s) decisions with reasons."""
    d = close_to_threshold_reasons(d_eff, False, n_ok, UNDECIDED_SE)
    s = close_to_threshold_reasons(False, psi6_sem, n_ok, UNDECIDED_SE)
    return (d[0] if d else DECIDED), (s[0] if s else DECIDED)
