"""The sweep's tables: ``replicas.csv`` and ``points.csv`` from the batches' full-precision rows.

Every path to the tables — an uninterrupted sweep, a resumed one, a rerun of a
finished one, the Dask executor — reads the same ``tables/batch_XXX.json`` files
(written with shortest round-trip floats) and aggregates them the same way, so the
tables are bit for bit the same (timing columns aside).

A point pools its healthy replicas as :func:`warp_pf.labels.aggregate` says.

A batch whose analysis columns were computed with other [analysis] settings than this config's is
*relabelled*: its columns are recomputed from the series the batch kept (``trajectories/``), so a
change of thresholds or of method B needs no rerun.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .config import Sweep
from .files import atomic_write_csv
from .finished import finished_rows, read_msd_prefix, read_series
from .identity import BatchSpec, manifest
from .labels import aggregate, in_point_context, relabel_rows
from .results import ResultsDir
from .rows import BATCH_COLUMNS, CSV_TIMING, REPLICA_COLUMNS


@dataclass
class FinishedBatch:
    """A finished batch's rows under a config's [analysis] settings, and what is wrong with its files.

    ``problem``: what is wrong with its trajectory (None: nothing); ``stale``: the rows had to be
    relabelled and could not be (the trajectory's problem), so they keep the labels of the settings
    they were computed with, as the table recorded them."""

    rows: pd.DataFrame
    problem: str | None = None
    stale: bool = False


def finished_batch(cfg: Sweep, out: Path, b: BatchSpec, man: dict | None = None) -> FinishedBatch:
    """The replica rows of a finished batch, checked against its table's checksums and its plan
    (:func:`warp_pf.finished.finished_rows`), relabelled from the kept series when the batch was analysed
    with other [analysis] settings.  ``TableInvalid`` (a ``ValueError``) / ``FileNotFoundError`` if the
    batch has no table that can be trusted."""
    p = ResultsDir(out).batch(b.id)
    man = man if man is not None else manifest(cfg, b)
    rows, problem = finished_rows(cfg, p, man)
    if rows.attrs.get("analysis") == cfg.analysis_key:
        return FinishedBatch(rows, problem)
    if problem:
        return FinishedBatch(
            rows,
            f"batch {b.id} was analysed with other [analysis] settings and {problem}: its rows keep those labels",
            stale=True,
        )
    psi6, defects, msd = read_series(p)  # just checked against the digest its table recorded
    return FinishedBatch(relabel_rows(cfg, rows, psi6, defects, msd))


def collect(cfg: Sweep, out: Path, batches: list[BatchSpec], problems: list[str] | None = None) -> pd.DataFrame:
    """All replica rows of the finished batches, in a fixed order (N, d, Pe, replica).

    A batch without a table that can be trusted is left out (the sweep reports it); one that cannot be
    relabelled keeps its stored columns and is reported in ``problems`` (its trajectory's other problems
    are the batch's own to report)."""
    frames = []
    for b in batches:
        try:
            fb = finished_batch(cfg, out, b)
        except (ValueError, FileNotFoundError):
            continue
        if fb.stale and problems is not None:
            problems.append(fb.problem)
        frames.append(fb.rows)
    return sort_rows(frames)


def sort_rows(frames: list[pd.DataFrame]) -> pd.DataFrame:
    if not frames:
        return pd.DataFrame(columns=REPLICA_COLUMNS)
    rows = pd.concat(frames, ignore_index=True)
    return rows.sort_values(["N", "d", "Pe", "replica"], kind="mergesort").reset_index(drop=True)


def batch_table(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per batch (per shard and batch in a merge): its N, L, replicas, healthy ones and timing."""
    keys = ["shard", "batch"] if "shard" in rows else ["batch"]
    out = []
    for key, g in rows.groupby(keys, sort=True):
        r = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        r.update(
            N=int(g["N"].iloc[0]),
            L=int(g["L"].iloc[0]),
            replicas=len(g),
            n_ok=int((g["status"] == "ok").sum()),
            wall_time=float(g["wall_time"].iloc[0]),
            site_updates_per_s=float(g["site_updates_per_s"].iloc[0]),
        )
        out.append(r)
    return pd.DataFrame(out, columns=keys[:-1] + BATCH_COLUMNS)


def write_tables(out: Path, rows: pd.DataFrame, points: pd.DataFrame) -> None:
    """``replicas.csv`` (its batch's timing named as such), ``points.csv`` and ``batches.csv``, atomically."""
    rd = ResultsDir(out)
    atomic_write_csv(rd.replicas_csv, rows.rename(columns=CSV_TIMING))
    atomic_write_csv(rd.points_csv, points)
    atomic_write_csv(rd.batches_csv, batch_table(rows))


def finish(cfg: Sweep, out: Path, batches: list[BatchSpec], problems: list[str] | None = None) -> pd.DataFrame:
    """Write ``replicas.csv``, ``points.csv`` and ``batches.csv``; returns the points (the sweep draws the
    phase diagram from them, :func:`warp_pf.reports.figures.draw_phase_diagram`).

    Batches that could not be relabelled are reported in ``problems``."""
    out = Path(out)
    rows = in_point_context(collect(cfg, out, batches, problems), cfg)
    points = aggregate(rows, cfg)
    write_tables(out, rows, points)
    return points


def short_run(cfg: Sweep, out: Path, batches: list[BatchSpec]) -> tuple[pd.DataFrame, pd.DataFrame, Sweep]:
    """The sweep read as a short run: (replicas, points, the short sweep).

    Every finished batch's replicas are relabelled from the first ``protocol.msd_prefix`` production
    steps alone — |Ψ6|(t) and ⟨|ΔN_nn|⟩(t) cut there, D̄_eff from the MSD of those steps, which the batch
    kept — under this sweep's [analysis] settings with the |Ψ6| standard-error threshold scaled by
    √(production / prefix) for the fewer samples (the rule of the short ensembles).  The simulated
    columns stay the long run's (status, fail_step and border_max are over its whole length).  A run of
    the prefix's length with the same seeds gives the same analysis columns (tested on the CPU).
    """
    pr = cfg.protocol
    if not pr.msd_prefix:
        raise ValueError("protocol.msd_prefix = 0: this sweep kept no production prefix to read as a short run")
    scale = float(np.sqrt(pr.production_steps / pr.msd_prefix))
    short = cfg.with_overrides(
        [
            ("protocol.production_steps", pr.msd_prefix),
            ("protocol.msd_prefix", 0),
            ("analysis.psi6_sem_threshold", cfg.analysis.psi6_sem_threshold * scale),
        ]
    )
    S = pr.msd_prefix // pr.sample_every
    frames = []
    for b in batches:
        p = ResultsDir(out).batch(b.id)
        man = manifest(cfg, b)  # the long run's files
        try:
            rows, problem = finished_rows(cfg, p, man)  # a table that cannot be trusted raises
        except FileNotFoundError:
            continue  # not finished
        if problem:
            raise ValueError(f"batch {b.id} cannot be read as a short run: {problem}")
        psi6, defects, _ = read_series(p)
        frames.append(relabel_rows(short, rows, psi6[:S], defects[:S], read_msd_prefix(p)))
    replicas = in_point_context(sort_rows(frames), short)
    return replicas, aggregate(replicas, short), short
