"""A finished batch's files checked before its rows are trusted: its table (``tables/batch_XXX.json``)
against its manifest and checksums, its trajectory against the table, and a table written before
tables carried checksums (the legacy path) against the trajectory it was computed from; and the
series the batch kept, read back for a relabel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .config import ANALYSIS_RULES, Sweep
from .h5md import h5md_manifest, kept_series
from .identity import RowsNotDerived, TableInvalid, check_table, manifest_difference, series_problem
from .labels import relabel_rows
from .paths import FileRefused, load_json
from .results import BatchFiles, Trajectory, decode_status
from .rows import ANALYSIS_COLUMNS, REPLICA_COLUMNS, SIMULATION_COLUMNS, TIMING_COLUMNS


# ---------------------------------------------------------------------- finished batches
def read_table(path: Path, man: dict) -> pd.DataFrame:
    """The replica rows of a finished batch, checked (:func:`warp_pf.identity.check_table`): ``TableInvalid``
    (a ``ValueError``) if unreadable, another batch's, not its plan's replicas or not what was written;
    ``FileNotFoundError`` if there is none.  ``attrs``: the [analysis] settings of its analysis columns
    (``analysis``) and its ``checksums`` (None: written before tables carried them)."""
    try:
        doc = load_json(path)
    except FileNotFoundError:
        raise
    except FileRefused as e:  # a FIFO, a device, a symbolic link loop, too large or too deep, not JSON
        raise TableInvalid(f"{path.name} {e}") from None
    except OSError as e:
        raise TableInvalid(f"{path.name} is unreadable ({e.strerror or type(e).__name__})") from None
    try:
        check_table(doc, man)
    except TableInvalid as e:
        raise TableInvalid(f"{path.name} {e}") from None
    for b, r in enumerate(doc["rows"]):  # a column left out would read as NaN; every table has these
        gone = next((c for c in (*SIMULATION_COLUMNS, *TIMING_COLUMNS) if c not in r), None)
        if gone is not None:
            raise TableInvalid(f"{path.name} row {b} has no {gone} column")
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


#: what :func:`finished_rows` could check of a finished batch's rows (``rows.attrs["checked"]``)
DERIVED = "checksums, re-derived"  # they match their checksums and what the kept series give
LEGACY_DERIVED = "no checksums, re-derived"  # older: they match the trajectory's parameters and series
CHECKSUMS_ONLY = "checksums, not re-derived"  # they match their checksums; the trajectory cannot be read
UNCHECKED = "no checksums, unchecked"  # older, and the trajectory cannot be read


def finished_rows(cfg: Sweep, p: BatchFiles, man: dict) -> tuple[pd.DataFrame, str | None]:
    """A finished batch's rows, checked, and what is wrong with its trajectory (None: nothing).

    ``TableInvalid`` when the rows cannot be trusted (:func:`read_table`), ``FileNotFoundError`` without
    a table.  A table that records checksums is checked against them, and its trajectory's kept series
    against theirs; then every row is re-derived from those series (:func:`derivation_problem`: the parameters
    against the trajectory's, the analysis columns recomputed under the table's own [analysis] settings) — a
    row that differs raises :class:`~warp_pf.identity.RowsNotDerived`, since its checksums were made again
    (or the code that computed it is another).  One written before tables carried checksums is re-derived the
    same way (a row that differs: ``TableInvalid``, as a damaged table) when its trajectory can be read; when
    it cannot, the trajectory's problem says so.  ``rows.attrs["checked"]`` says which of these held
    (:data:`DERIVED`, :data:`LEGACY_DERIVED`, :data:`CHECKSUMS_ONLY`, :data:`UNCHECKED`)."""
    rows = read_table(p.table, man)
    sums = rows.attrs["checksums"]
    problem = trajectory_problem(p, man, cfg.protocol.samples, sums["series"] if sums else None)
    if problem:
        rows.attrs["checked"] = CHECKSUMS_ONLY if sums else UNCHECKED
        name = p.table.name
        if sums is None:
            return rows, f"{problem}; {name} was written before tables carried checksums, so its rows are unchecked"
        return rows, f"{problem}; {name}'s rows match their checksums but are not re-derived from its series"
    mismatch = derivation_problem(cfg, p, rows)
    if mismatch and sums is None:
        raise TableInvalid(f"{p.table.name} (written before tables carried checksums) {mismatch}")
    if mismatch:
        raise RowsNotDerived(f"{p.table.name} {mismatch}")
    rows.attrs["checked"] = DERIVED if sums else LEGACY_DERIVED
    return rows, None


#: how a merge's (and verify's) report says what each batch's rows were checked against
CHECKED = {
    DERIVED: "rows match their checksums and what their kept series give",
    LEGACY_DERIVED: "written before tables carried checksums: rows match their trajectory's parameters and what "
    "its kept series give (labels of older rules are recomputed instead)",
    CHECKSUMS_ONLY: "rows match their checksums, not re-derived: the trajectory cannot be read (listed below)",
    UNCHECKED: "written before tables carried checksums, and the trajectory cannot be read: rows unchecked "
    "(listed below)",
}


def checked_lines(checked: dict[str, list[int]]) -> list[str]:
    """One line per kind of check (:data:`CHECKED`), naming its batches."""
    return [f"batches {ids}: {CHECKED.get(kind, kind)}" for kind, ids in sorted(checked.items())]


def analysis_changes(stored: dict | None, now: dict) -> dict:
    """The [analysis] entries (the rules' version included) a table's record differs in from the merge's."""
    stored = stored if isinstance(stored, dict) else {}
    keys = sorted(set(stored) | set(now))
    return {k: [stored.get(k, 1 if k == "rules" else None), now.get(k)] for k in keys if stored.get(k) != now.get(k)}


def changes_text(changes: dict) -> str:
    if not changes:
        return "as recorded"
    return ", ".join(
        f"analysis rules {a} → {b}" if k == "rules" else f"analysis.{k} {a!r} → {b!r}" for k, (a, b) in changes.items()
    )


#: what each analysis column is re-derived from (for the message that names a row that differs)
_FROM = {
    **dict.fromkeys(("D_eff", "msd_early", "msd_late", "msd_alpha", "label_dynamical"), "kept MSD gives"),
    **dict.fromkeys(
        ("psi6_mean", "psi6_var", "psi6_n", "psi6_sem", "psi6_first", "psi6_second", "psi6_tau", "psi6_spans"),
        "kept |Ψ6| gives",
    ),
    **dict.fromkeys(
        ("defects_mean", "n_jumps", "fraction_liquid", "intermittent", "defects_first", "defects_second"),
        "kept defect signal gives",
    ),
}
PARAMETERS = ("d", "Pe", "alpha", "K", "v0", "seed", "replica", "L", "status")


def derivation_problem(cfg: Sweep, p: BatchFiles, rows: pd.DataFrame) -> str | None:
    """How the rows of a finished table differ from the trajectory they were computed from (None: they agree):
    the parameters it stores (d, Pe, α, K, v0, seed, replica, L, status) exactly, the analysis columns recomputed
    from its kept series (D̄_eff from the MSD, |Ψ6| mean/SE and halves, the defect signal's jumps and fraction,
    the labels from those) by the labelling code (:func:`warp_pf.labels.relabel_rows`) under the table's own
    [analysis] settings and rules — numbers to 1e-9 relative (another NumPy may round a fit in its last bit),
    labels, counts and flags exactly.  A table of other analysis rules has its parameters checked only (its
    analysis columns are recomputed under this code's rules wherever they are used).  ``fail_step``,
    ``border_max`` and the timing columns are in no other file: its checksum is all that guards them.  The
    message names the first row and column that differ."""
    analysis = rows.attrs.get("analysis")
    if not isinstance(analysis, dict):
        return "has no record of the [analysis] settings its labels were computed with"
    try:
        par = Trajectory(p.trajectory).parameters(PARAMETERS)
        psi6, defects, msd = read_series(p)
        # "rules": the version of the analysis rules (config.ANALYSIS_RULES; 1 before it was recorded)
        own = cfg.with_overrides([(f"analysis.{k}", v) for k, v in analysis.items() if k != "rules"])
    except Exception as e:  # an unreadable file or settings this code cannot take: the rows cannot be checked
        return f"cannot be checked against its trajectory ({type(e).__name__}: {e})"
    par["status"] = decode_status(par["status"])
    for k, want in par.items():
        got = rows[k].to_numpy()
        if len(got) != len(want):
            return f"has {len(got)} rows where its trajectory has {len(want)} replicas"
        for b in range(len(want)):
            if not _same(got[b], want[b], exact=True):
                where = f"row {b} ({_who(rows, b)})"
                return f"{where} has {k} = {_shown(got[b])} where its trajectory has {_shown(want[b])}"
    if analysis.get("rules", 1) != ANALYSIS_RULES:
        # computed under older rules (other columns, other labels): what this code recomputes cannot be
        # compared; the rows are relabelled from the series they were just checked to belong to
        return None
    again = relabel_rows(own, rows, psi6, defects, msd)
    for b in range(len(rows)):
        for col in ANALYSIS_COLUMNS:
            got, want = rows[col].iloc[b], again[col].iloc[b]
            if not _same(got, want):
                source = _FROM.get(col, "kept series and its [analysis] rules give")
                return f"row {b} ({_who(rows, b)}) has {col} = {_shown(got)} where its {source} {_shown(want)}"
    return None


def _who(rows: pd.DataFrame, b: int) -> str:
    r = rows.iloc[b]
    try:
        return f"d = {float(r['d']):g}, Pe = {float(r['Pe']):g}, replica {int(r['replica'])}"
    except (TypeError, ValueError):
        return "its identity unreadable"


def _shown(v) -> str:
    if isinstance(v, float | np.floating):
        return "NaN (missing)" if np.isnan(v) else repr(float(v))
    return repr(v.item() if isinstance(v, np.generic) else v)


def _same(a, b, exact: bool = False) -> bool:
    """One cell as stored against as re-derived: floats to 1e-9 relative (NaN equals NaN) unless ``exact``,
    anything else by value and kind (True is not 1, '1' is not 1)."""
    fa, fb = isinstance(a, float | np.floating), isinstance(b, float | np.floating)
    if fa or fb:
        if not (fa or isinstance(a, int | np.integer)) or not (fb or isinstance(b, int | np.integer)):
            return False
        if isinstance(a, bool | np.bool_) or isinstance(b, bool | np.bool_):
            return False
        a, b = float(a), float(b)
        if np.isnan(a) or np.isnan(b):
            return bool(np.isnan(a) and np.isnan(b))
        return a == b if exact else bool(np.isclose(a, b, rtol=1e-9, atol=0.0))
    if isinstance(a, bool | np.bool_) or isinstance(b, bool | np.bool_):
        return isinstance(a, bool | np.bool_) and isinstance(b, bool | np.bool_) and bool(a) == bool(b)
    if isinstance(a, int | np.integer) and isinstance(b, int | np.integer):
        return int(a) == int(b)
    if isinstance(a, str) or isinstance(b, str):
        return isinstance(a, str) and isinstance(b, str) and a == b
    return str(a) == str(b)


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
