"""The row schema of a sweep's tables, and what running a batch reports.

A replica row (``tables/batch_XXX.json``, ``replicas.csv``) holds what the simulation reported
(:data:`SIMULATION_COLUMNS`), what the analysis computes from the kept series (:data:`ANALYSIS_COLUMNS`,
recomputed by a relabel, :mod:`warp_pf.labels`) and how long its batch took (:data:`TIMING_COLUMNS`); a
point row (``points.csv``) is :data:`POINT_COLUMNS`, a batch row (``batches.csv``) :data:`BATCH_COLUMNS`.
What every column means is :mod:`warp_pf.describe`'s.  A production segment and a trajectory keep the
series :data:`SAMPLE_SERIES` and :data:`MSD_SERIES` always, :data:`FULL_SERIES` with run.keep = "full".
"""

from __future__ import annotations

from dataclasses import dataclass, field

TIMING_COLUMNS = ("wall_time", "site_updates_per_s")
# a replica row: what the simulation reported, what the analysis computes from the kept series
# (ANALYSIS_COLUMNS, recomputed by a relabel), and how long it took
SIMULATION_COLUMNS = (
    "N",
    "n",
    "L",
    "d",
    "Pe",
    "alpha",
    "K",
    "v0",
    "replica",
    "seed",
    "batch",
    "status",
    "fail_step",
    "border_max",
)
ANALYSIS_COLUMNS = (
    "D_eff",
    "psi6_mean",
    "psi6_var",
    "psi6_n",
    "psi6_sem",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "intermittent",
    "psi6_first",
    "psi6_second",
    "defects_first",
    "defects_second",
    "stationary",
    "msd_early",
    "msd_late",
    "msd_alpha",
    "psi6_tau",
    "psi6_spans",
    "label_dynamical",
    "label_A",
    "label_B",
    "why_undecided",
)
REPLICA_COLUMNS = [*SIMULATION_COLUMNS, *ANALYSIS_COLUMNS, *TIMING_COLUMNS]
FULL_SERIES = ("position", "theta", "area")  # per cell and sample: kept with run.keep = "full" only
# what a production segment holds for every sample (the observables are computed segment by segment,
# so a segment of a series-mode run never holds positions but those the MSD needs)
SAMPLE_SERIES = ("step", "time", "psi6", "defects")
MSD_SERIES = ("msd_step", "msd_position")
POINT_COLUMNS = [
    "N",
    "d",
    "Pe",
    "L",
    "alpha",
    "K",
    "v0",
    "replicas",
    "n_ok",
    "D_eff",
    "D_eff_se",
    "psi6_mean",
    "psi6_sem",
    "psi6_sem_se",
    "psi6_replica_spread",
    "msd_alpha",
    "psi6_tau",
    "psi6_spans",
    "defects_mean",
    "n_jumps",
    "fraction_liquid",
    "n_intermittent",
    "n_nonstationary",
    "label_dynamical",
    "label_A",
    "label_B",
    "label_structural",
    "undecided",
    "why_undecided",
]
#: replicas.csv names the timing of the batch a replica ran in, repeated on each of its rows, as such
CSV_TIMING = {"wall_time": "batch_wall_time", "site_updates_per_s": "batch_site_updates_per_s"}
#: batches.csv: one row per batch, its timing once (a sum over its rows counts each batch once)
BATCH_COLUMNS = ["batch", "N", "L", "replicas", "n_ok", "wall_time", "site_updates_per_s"]


@dataclass
class BatchResult:
    """What a batch run reports back: its id, what it did, and a problem left for the user (or None)."""

    id: int
    action: str  # "reused", "computed", "rebuilt", "reused-incomplete"
    messages: list[str] = field(default_factory=list)
    problem: str | None = None
