"""A finished batch's files checked before its rows are trusted: its table (``tables/batch_XXX.json``)
against its manifest and checksums, its trajectory against the table, and a table written before
tables carried checksums (the legacy path) against the trajectory it was computed from; and the
series the batch kept, read back for a relabel.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .config import ANALYSIS_RULES, Sweep
from .h5md import h5md_manifest, kept_series
from .identity import TableInvalid, check_table, manifest_difference, series_problem
from .labels import relabel_rows
from .results import BatchFiles, Trajectory, decode_status
from .rows import ANALYSIS_COLUMNS, REPLICA_COLUMNS


# ---------------------------------------------------------------------- finished batches
def read_table(path: Path, man: dict) -> pd.DataFrame:
    """The replica rows of a finished batch, checked (:func:`warp_pf.identity.check_table`): ``TableInvalid``
    (a ``ValueError``) if unreadable, another batch's, not its plan's replicas or not what was written;
    ``FileNotFoundError`` if there is none.  ``attrs``: the [analysis] settings of its analysis columns
    (``analysis``) and its ``checksums`` (None: written before tables carried them)."""
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as e:
        raise TableInvalid(f"{path.name} is unreadable ({type(e).__name__})") from None
    try:
        check_table(doc, man)
    except TableInvalid as e:
        raise TableInvalid(f"{path.name} {e}") from None
    df = pd.DataFrame(doc["rows"], columns=REPLICA_COLUMNS)
    df.attrs["analysis"] = doc.get("analysis")  # the [analysis] settings its analysis columns were computed with
    df.attrs["checksums"] = doc.get("checksums")
    return df


def trajectory_problem(p: BatchFiles, man: dict, samples: int | None, series: str | None = None) -> str | None:
    """Why the finished batch's trajectory cannot be used, or None if it is this batch's, of the right shape
    and (given ``series``, the digest its table recorded) holds the series the batch wrote."""
    name = p.trajectory.name
    if not p.trajectory.exists():
        return f"trajectory {name} is missing"
    try:
        info = h5md_manifest(p.trajectory)
    except ValueError as e:
        return f"trajectory is damaged: {e}"
    diff = manifest_difference(info["manifest"], man)
    if diff:
        return f"trajectory {name} belongs to another batch ({diff})"
    if info["series_shape"][1:] != [len(man["d"])] or samples is not None and info["series_shape"][0] != samples:
        return f"trajectory {name} has series of shape {info['series_shape']}"
    if series is not None:
        try:
            problem = series_problem(kept_series(p.trajectory), series)
        except ValueError as e:
            return f"trajectory is damaged: {e}"
        if problem:
            return f"trajectory {name}: {problem}"
    return None


def finished_rows(cfg: Sweep, p: BatchFiles, man: dict) -> tuple[pd.DataFrame, str | None]:
    """A finished batch's rows, checked, and what is wrong with its trajectory (None: nothing).

    ``TableInvalid`` when the rows cannot be trusted (:func:`read_table`), ``FileNotFoundError`` without
    a table.  A table that records checksums is checked against them, and its trajectory's kept series
    against theirs.  One written before tables carried checksums is checked against its trajectory
    instead (:func:`legacy_row_problem`) when that can be read; when it cannot, the trajectory's problem
    says so."""
    rows = read_table(p.table, man)
    sums = rows.attrs["checksums"]
    problem = trajectory_problem(p, man, cfg.protocol.samples, sums["series"] if sums else None)
    if sums is None:
        if problem:
            return (
                rows,
                f"{problem}; {p.table.name} was written before tables carried checksums, so its rows are unchecked",
            )
        mismatch = legacy_row_problem(cfg, p, rows)
        if mismatch:
            raise TableInvalid(f"{p.table.name} (written before tables carried checksums) {mismatch}")
    return rows, problem


def legacy_row_problem(cfg: Sweep, p: BatchFiles, rows: pd.DataFrame) -> str | None:
    """How the rows of a table without checksums differ from the trajectory they were computed from
    (None: they agree): the parameters it stores (d, Pe, α, K, v0, seed, replica, L, status) exactly, the
    analysis columns recomputed from its kept series under the table's own [analysis] settings (numbers to
    1e-9 relative — another NumPy may round a fit differently — labels, counts and flags exactly).
    ``fail_step``, ``border_max`` and the timing columns are in no other file and stay unchecked."""
    analysis = rows.attrs.get("analysis")
    if not isinstance(analysis, dict):
        return "has no record of the [analysis] settings its labels were computed with"
    try:
        par = Trajectory(p.trajectory).parameters(("d", "Pe", "alpha", "K", "v0", "seed", "replica", "L", "status"))
        psi6, defects, msd = read_series(p)
        # "rules": the version of the analysis rules (config.ANALYSIS_RULES; 1 before it was recorded)
        own = cfg.with_overrides([(f"analysis.{k}", v) for k, v in analysis.items() if k != "rules"])
    except Exception as e:  # an unreadable file or settings this code cannot take: the rows cannot be checked
        return f"cannot be checked against its trajectory ({type(e).__name__}: {e})"
    par["status"] = decode_status(par["status"])
    for k, want in par.items():
        got = rows[k].to_numpy()
        try:
            same = len(got) == len(want) and bool((got.astype(want.dtype) == want).all())
        except (TypeError, ValueError):  # a value of another type than the trajectory's
            same = False
        if not same:
            return f"has {k} values that differ from its trajectory's"
    if analysis.get("rules", 1) != ANALYSIS_RULES:
        # computed under older rules (other columns, other labels): what this code recomputes cannot be
        # compared; the rows are relabelled from the series they were just checked to belong to
        return None
    again = relabel_rows(own, rows, psi6, defects, msd)
    for col in ANALYSIS_COLUMNS:
        if not _same_column(rows[col].to_numpy(), again[col].to_numpy()):
            return f"has {col} values that differ from those its kept series give"
    return None


def _same_column(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        try:
            return np.allclose(a.astype(float), b.astype(float), rtol=1e-9, atol=0.0, equal_nan=True)
        except (TypeError, ValueError):
            return False
    return [str(x) for x in a] == [str(x) for x in b]


def read_series(p: BatchFiles, man: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(psi6 (S, B), defects (S, B), msd (S, B)) a finished batch kept; ``ValueError`` if they are missing,
    damaged or (given ``man``) another batch's."""
    if man is not None:
        problem = trajectory_problem(p, man, None)
        if problem:
            raise ValueError(problem)
    names = ("observables/psi6/value", "observables/defects/value", "observables/msd/value")
    psi6, defects, msd = _read_kept(p, names, "series")
    return psi6, defects, msd


def read_msd_prefix(p: BatchFiles) -> np.ndarray:
    """The MSD curves (S', B) of the first ``protocol.msd_prefix`` production steps a finished batch kept;
    ``ValueError`` if they are missing (a run with msd_prefix = 0) or unreadable."""
    return _read_kept(p, ("observables/msd_prefix/value",), "prefix MSD curves")[0]


def _read_kept(p: BatchFiles, names, what: str) -> list[np.ndarray]:
    try:
        return Trajectory(p.trajectory).datasets(names)
    except Exception as e:  # h5py raises OSError/KeyError/RuntimeError for damaged files
        raise ValueError(f"the {what} of batch {p.id} are unreadable ({type(e).__name__}: {e})") from None
