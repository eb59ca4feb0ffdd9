"""What a batch is: its spec, its manifest and the code that computed it.

A *batch* is one launch group of (N, d, Pe, replica) tasks (:class:`BatchSpec`: the packing in
:mod:`warp_pf.plan` makes them, but what a spec holds is what its manifest is made of, so the two
change together and live here).  Its
*manifest* — the config hash, its points, replicas and seeds, the shard and the code
version — is carried by every file the batch writes (its batch directory, checkpoint
records, trajectory and table), so a rerun or a merge can tell which files belong to
which batch of which sweep; :func:`manifest_id` keys its checkpoints.  :func:`provenance`
records where results came from (not compared).

The checks that a batch's results are what it wrote live here too, beside the identity they
check.  A finished batch's table (``tables/batch_XXX.json``) records, next to its manifest,
``checksums``: the SHA-256 of its rows (:func:`rows_digest`) and of the series its trajectory
keeps (:func:`series_digest`: every dataset under ``observables/``, ``parameters/`` and
``structure/``, what the tables, labels and figures are computed from).  :func:`check_table`
refuses a table that is not this batch's, whose rows are not the plan's replicas (N, L, d, Pe,
replica, seed, in order) or whose rows differ from their checksum; :func:`series_problem` says
when a trajectory's kept series differ from theirs.  The manifest itself is unchanged by the
checksums (they sit beside it), so checkpoints and batch directories of earlier runs still
resume; tables written before checksums existed are checked against their trajectory instead
(:func:`warp_pf.finished.finished_rows`).

This module imports neither Warp nor the simulator: whatever checks results needs no GPU.
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ._version import __version__
from .config import Sweep
from .files import jsonable

PLAN_FORMAT = 2  # of manifests and plan.json: a change makes every older file another batch's


@dataclass
class BatchSpec:
    """One launch group: replicas of one N, box and subdomain side L."""

    id: int
    n: int
    box: tuple[int, int]
    L: int = 41
    d: list[float] = field(default_factory=list)
    Pe: list[float] = field(default_factory=list)
    replica: list[int] = field(default_factory=list)
    seed: list[int] = field(default_factory=list)

    @property
    def B(self) -> int:
        return len(self.d)

    @property
    def N(self) -> int:
        return self.n * self.n

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BatchSpec:
        return cls(
            id=int(d["id"]),
            n=int(d["n"]),
            box=(int(d["box"][0]), int(d["box"][1])),
            L=int(d["L"]),
            d=[float(x) for x in d["d"]],
            Pe=[float(x) for x in d["Pe"]],
            replica=[int(x) for x in d["replica"]],
            seed=[int(x) for x in d["seed"]],
        )


def code_version() -> str:
    return __version__


def provenance() -> dict:
    """Where results came from (recorded, not compared): git commit of the code, Warp version."""
    out: dict = {"warp_pf": code_version(), "git": None}
    try:
        import warp

        out["warp"] = warp.__version__
    except ImportError:  # pragma: no cover
        out["warp"] = None
    try:
        r = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if r.returncode == 0:
            out["git"] = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def run_versions(device: str) -> dict:
    """What a run records in versions.json: :func:`provenance`, NumPy, pandas, Python, the device and host."""
    import warp as wp

    try:
        name = wp.get_device(device).name
    except (RuntimeError, ValueError):  # a SLURM login node plans for GPUs it does not have
        name = None
    return {
        **provenance(),
        "numpy": np.__version__,
        "pandas": pd.__version__,
        "python": platform.python_version(),
        "device": device,
        "device_name": name,
        "host": platform.node(),
    }


def manifest(cfg: Sweep, spec: BatchSpec) -> dict:
    """What a batch is: every file of the batch carries this, and a rerun reuses a file only if it matches."""
    return {
        "format": PLAN_FORMAT,
        "config_hash": cfg.config_hash,
        "code_version": code_version(),
        "shard": cfg.run.shard,
        "batch": spec.id,
        "n": spec.n,
        "box": list(spec.box),
        "L": spec.L,
        "d": list(spec.d),
        "Pe": list(spec.Pe),
        "replica": list(spec.replica),
        "seed": list(spec.seed),
    }


def manifest_id(man: dict) -> str:
    return hashlib.sha256(json.dumps(man, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def manifest_difference(found: dict, expected: dict) -> str:
    """A short human description of how two manifests differ ('' if equal)."""
    if not isinstance(found, dict):
        return "no readable manifest"
    keys = sorted(set(found) | set(expected))
    diff = [k for k in keys if found.get(k) != expected.get(k)]
    if not diff:
        return ""
    parts = []
    for k in diff[:3]:
        a, b = found.get(k), expected.get(k)
        if isinstance(a, list) and len(json.dumps(a)) > 40:
            parts.append(f"{k} differs")
        else:
            parts.append(f"{k} {a!r} ≠ {b!r}")
    return ", ".join(parts) + (" …" if len(diff) > 3 else "")


# ---------------------------------------------------------------------- integrity of a finished batch
class TableInvalid(ValueError):
    """A finished batch's table cannot be trusted: unreadable, another batch's, rows that are not its
    plan's replicas, or rows that differ from what was written.  The message is a predicate for the
    file's name (``"batch_000.json " + str(e)``)."""


def rows_digest(rows) -> str:
    """SHA-256 of a table's rows as canonical JSON (sorted keys, no spaces, shortest round-trip floats,
    NaN as ``NaN``): the same for the rows as the batch wrote them and as ``json.loads`` reads them back."""
    text = json.dumps(rows, sort_keys=True, separators=(",", ":"), default=jsonable)
    return hashlib.sha256(text.encode()).hexdigest()


def series_digest(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 of named arrays: each one's name, dtype, shape and bytes, in name order (so a changed
    value, a reshaped or retyped array, a dataset added or removed all change it)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(json.dumps([name, a.dtype.str, list(a.shape)]).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def table_checksums(rows, series: Mapping[str, np.ndarray]) -> dict:
    """What a finished table records beside its manifest: the digests of its rows and of the kept series."""
    return {"rows": rows_digest(rows), "series": series_digest(series)}


def expected_row(man: dict, b: int) -> dict:
    """The identity columns of replica ``b`` of a batch, as its manifest (the plan) gives them."""
    return {
        "N": man["n"] * man["n"],
        "n": man["n"],
        "L": man["L"],
        "batch": man["batch"],
        "d": man["d"][b],
        "Pe": man["Pe"][b],
        "replica": man["replica"][b],
        "seed": man["seed"][b],
    }


def check_rows(rows, man: dict) -> None:
    """Raise :class:`TableInvalid` unless ``rows`` are the manifest's replicas, one each, in its order."""
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise TableInvalid("is unreadable (its rows are not a list of records)")
    if len(rows) != len(man["d"]):
        raise TableInvalid(f"has {len(rows)} rows for {len(man['d'])} replicas")
    for b, r in enumerate(rows):
        for k, want in expected_row(man, b).items():
            got = r.get(k)
            # type too: True == 1 and 1.0 == 1, but a table holds what the plan gave, as written
            if got != want or type(got) is not type(want):
                raise TableInvalid(f"row {b} has {k} = {got!r} where its plan has {want!r}")


def check_table(doc, man: dict) -> None:
    """Raise :class:`TableInvalid` unless ``doc`` (a parsed ``tables/batch_XXX.json``) is this batch's
    finished table: its manifest is ``man``, its rows are the plan's replicas, and — for a table that
    records checksums — its rows are what was written.  A table without checksums (written before they
    existed) passes here; its rows are checked against its trajectory by the caller."""
    if not isinstance(doc, dict) or "rows" not in doc or "manifest" not in doc:
        raise TableInvalid("is unreadable (no manifest or rows)")
    diff = manifest_difference(doc["manifest"], man)
    if diff:
        raise TableInvalid(f"belongs to another batch ({diff})")
    check_rows(doc["rows"], man)
    if "checksums" in doc:
        sums = doc["checksums"]
        if not (isinstance(sums, dict) and isinstance(sums.get("series"), str) and isinstance(sums.get("rows"), str)):
            raise TableInvalid("has an unreadable checksums record")
        if sums["rows"] != rows_digest(doc["rows"]):
            raise TableInvalid("has rows that differ from what was written (checksum mismatch: edited or damaged)")


def series_problem(arrays: Mapping[str, np.ndarray], recorded: str) -> str | None:
    """Why a trajectory's kept series are not those its table recorded (None: they are)."""
    if series_digest(arrays) != recorded:
        return "its kept series differ from what was written (checksum mismatch: edited or damaged)"
    return None
