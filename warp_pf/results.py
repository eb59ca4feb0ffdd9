"""The one owner of a RESULTS_DIR's layout: every path and table name in it, and the readers of its
config, tables and trajectories into typed views.

A RESULTS_DIR (``run.output``) holds::

    .lock                                 who runs the sweep (warp_pf.cli.ResultsLock)
    config.json, versions.json, plan.json the resolved config, the software, the packing
    replicas.csv, points.csv, batches.csv the tables (warp_pf.tables); structure.csv (warp_pf.reports.structure)
    figures/                              the figures (warp_pf.reports.figures)
    tables/batch_XXX.json                 a finished batch's rows (written last: the batch is finished)
    trajectories/batch_XXX.h5             its H5MD trajectory (layout: warp_pf.h5md)
    batches/batch_XXX/                    a running batch: manifest.json, ckpt_{0,1}.npz/.json, seg_NNNNN.npz

Besides this module and :mod:`warp_pf.h5md` (the file format) no module opens HDF5 files or globs the
trajectories: a new reader goes here, so a change of the layout is made in one place.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from .config import Sweep, reload
from .h5md import read_h5md
from .params import ConfigError

#: every path warp_pf writes into a RESULTS_DIR (relative, a directory with a trailing "/"): the sweep's files
#: and those its analysis tools add there (figures, hexatic/structure tables, movies).  Anything else in a
#: RESULTS_DIR is someone else's, and the sweep refuses to run there (it never deletes such a file).
_TMP = r"\.[^/]*\.tmp"  # an atomic write a kill interrupted (warp_pf.files.temporary)
_FIGURES = (  # warp_pf.reports: figures (the sweep's too), curves, hexatic_figures
    r"(phase_diagram|phase_diagram_sl|psi6_series|msd|fss_collapse_d[^/]*|hexatic_correlations|cluster_sizes|chi6"
    r"|defect_clusters_N[^/]*)\.(png|pdf)|phase_diagram_labels\.csv"
)
RESULTS_DIR_PATHS = re.compile(
    rf"\.lock|\.warp_pf-probe-[^/]*|{_TMP}|(config|versions|plan)\.json|(replicas|points|batches|structure)\.csv"
    r"|hexatic\.csv|hexatic_correlations\.npz|defect_clusters\.csv|(tables|trajectories|batches|figures|movies)/"
    rf"|tables/(batch_\d+\.json|replicas_batch_\d+\.csv|{_TMP})|trajectories/(batch_\d+\.h5|{_TMP})"
    rf"|batches/batch_\d+/(manifest\.json|ckpt_[01]\.(npz|json)|seg_\d+\.npz|{_TMP})?"
    rf"|figures/({_FIGURES}|{_TMP})|movies/movie_[^/]*"
)


def first_foreign(out: Path, own) -> str | None:
    """The first entry under ``out`` (sorted, depth first; relative, a directory with a trailing "/") that
    ``own(path)`` does not claim: a claimed directory is searched, a symbolic link is never followed.
    None when every entry is claimed."""
    for e in sorted(os.scandir(out), key=lambda e: e.name):
        is_dir = e.is_dir(follow_symlinks=False)
        rel = e.name + ("/" if is_dir else "")
        if not own(rel):
            return rel
        if is_dir:
            inner = first_foreign(Path(e.path), lambda r, d=rel: own(d + r))
            if inner is not None:
                return rel + inner
    return None


def _is_config(path: Path) -> bool:
    """Whether ``path`` is a config.json a sweep wrote (a warp_pf config that validates)."""
    try:
        reload(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError, AttributeError, KeyError, RecursionError, ConfigError):
        return False
    return True


def decode_status(values) -> np.ndarray:
    """Replica status strings ('ok', 'nan', …) from an HDF5 dataset's bytes or a table's strings."""
    return np.array([v.decode() if isinstance(v, bytes) else str(v) for v in np.asarray(values).ravel()], dtype=str)


def healthy(values) -> np.ndarray:
    """(B,) whether each replica's status is 'ok'."""
    return decode_status(values) == "ok"


@dataclass(frozen=True)
class BatchFiles:
    """The files of batch ``id`` of the RESULTS_DIR ``out``."""

    out: Path
    id: int

    @property
    def bdir(self) -> Path:
        """Its working directory while it runs (removed once it is finished)."""
        return self.out / "batches" / f"batch_{self.id:03d}"

    @property
    def table(self) -> Path:
        return self.out / "tables" / f"batch_{self.id:03d}.json"

    @property
    def trajectory(self) -> Path:
        return self.out / "trajectories" / f"batch_{self.id:03d}.h5"

    @property
    def manifest(self) -> Path:
        return self.bdir / "manifest.json"

    def checkpoint(self, slot: int) -> Path:
        return self.bdir / f"ckpt_{slot}.npz"

    def checkpoint_record(self, slot: int) -> Path:
        return self.bdir / f"ckpt_{slot}.json"

    def segment(self, k: int) -> Path:
        return self.bdir / f"seg_{k:05d}.npz"


class ResultsDir:
    """A RESULTS_DIR: where each of its files is, and its config, tables and trajectories read back."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    # -------------------------------------------------------------- paths
    @property
    def lock(self) -> Path:
        return self.path / ".lock"

    @property
    def config(self) -> Path:
        return self.path / "config.json"

    @property
    def versions(self) -> Path:
        return self.path / "versions.json"

    @property
    def plan(self) -> Path:
        return self.path / "plan.json"

    @property
    def merge(self) -> Path:
        return self.path / "merge.json"

    @property
    def replicas_csv(self) -> Path:
        return self.path / "replicas.csv"

    @property
    def points_csv(self) -> Path:
        return self.path / "points.csv"

    @property
    def batches_csv(self) -> Path:
        return self.path / "batches.csv"

    @property
    def structure_csv(self) -> Path:
        return self.path / "structure.csv"

    @property
    def figures(self) -> Path:
        return self.path / "figures"

    @property
    def trajectory_dir(self) -> Path:
        return self.path / "trajectories"

    def batch(self, id: int) -> BatchFiles:
        return BatchFiles(self.path, id)

    def written_by_sweep(self) -> bool:
        """Whether a sweep has written here: its ``.lock`` (the first thing a sweep writes, never removed), a
        ``config.json`` that is a warp_pf config, or a batch's directory or table (what
        :func:`warp_pf.batch.run_batch` writes first and last; a directory also when a kill left it partly written)."""
        return (
            (self.path / ".lock").is_file()
            or _is_config(self.config)
            or any(p.is_dir() for p in self.path.glob("batches/batch_*"))
            or any(self.path.glob("tables/batch_*.json"))
        )

    # -------------------------------------------------------------- what it holds
    def trajectory_files(self, recursive: bool = False) -> list[Path]:
        """The batch trajectories, sorted; ``recursive``: also those of RESULTS_DIRs below this one."""
        pattern = "**/trajectories/batch_*.h5" if recursive else "trajectories/batch_*.h5"
        return sorted(self.path.glob(pattern))

    def table_files(self) -> list[Path]:
        """The finished batches' tables (``tables/batch_*.json``), sorted."""
        return sorted(self.path.glob("tables/batch_*.json"))

    def legacy_table_files(self) -> list[Path]:
        """Batch tables of an older warp_pf, written without a manifest."""
        return sorted(self.path.glob("tables/replicas_batch_*.csv"))

    def running_manifests(self) -> list[Path]:
        """The manifests of batches that have started and not finished."""
        return sorted(self.path.glob("batches/batch_*/manifest.json"))

    def temporary_files(self) -> list[Path]:
        """Writes a kill interrupted (:func:`warp_pf.files.temporary`), outside the batch directories."""
        return [*self.path.glob(".*.tmp"), *self.path.glob("tables/.*.tmp"), *self.path.glob("trajectories/.*.tmp")]

    # -------------------------------------------------------------- readers
    def read_config(self) -> dict | None:
        """config.json as stored (None when absent or unreadable)."""
        try:
            return json.loads(self.config.read_text())
        except (OSError, ValueError):
            return None

    def sweep(self) -> Sweep | None:
        """The typed sweep of config.json (None when absent, unreadable or not a config this version takes)."""
        stored = self.read_config()
        if stored is None:
            return None
        try:
            return reload(stored)
        except (ConfigError, TypeError, AttributeError, ValueError):
            return None

    def points(self) -> pd.DataFrame:
        return pd.read_csv(self.points_csv)

    def replicas(self) -> pd.DataFrame:
        return pd.read_csv(self.replicas_csv)


# ---------------------------------------------------------------------- trajectories
class Trajectory:
    """Typed reads of one batch trajectory (layout: :mod:`warp_pf.h5md`); each opens the file for just
    what it reads, so a large file's positions or fields are never loaded unasked."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def _open(self) -> h5py.File:
        return h5py.File(self.path, "r")

    def read(self) -> dict:
        """The whole file as plain NumPy arrays (:func:`warp_pf.h5md.read_h5md`)."""
        return read_h5md(self.path)

    def parameters(self, keys=None) -> dict[str, np.ndarray]:
        """``parameters/`` datasets (B,) by name (all of them without ``keys``); status as stored."""
        with self._open() as h:
            g = h["parameters"]
            return {k: g[k][()] for k in (g if keys is None else keys)}

    def config(self) -> dict:
        """The sweep's resolved config the batch ran with."""
        with self._open() as h:
            return json.loads(h["parameters"].attrs["config"])

    def manifest(self) -> dict:
        with self._open() as h:
            return json.loads(h.attrs["warp_pf_manifest"])

    def datasets(self, names) -> list[np.ndarray]:
        """The datasets at ``names`` (paths in the file), read whole."""
        with self._open() as h:
            return [h[n][()] for n in names]

    def has(self, name: str) -> bool:
        """Whether the file holds the group or dataset ``name`` (e.g. "structure", "fields")."""
        with self._open() as h:
            return name in h

    def has_positions(self) -> bool:
        with self._open() as h:
            return "position" in h["particles/cells"]

    def snapshot_source(self) -> str | None:
        """'fields' (run.keep = "full"), 'structure' (the per-cell rows of run.keep = "series"), or None."""
        with self._open() as h:
            return "fields" if "fields" in h else "structure" if "structure" in h else None

    def snapshot_cells(self) -> int:
        """N of the snapshots (fields or structure rows)."""
        with self._open() as h:
            src = "fields/value" if "fields" in h else "structure/n_nn"
            return int(h[src].shape[2])

    def observables(self) -> dict:
        """time (S,), psi6 and defects (S, B), config, and msd ({lag_time, value: [(S,) per replica]} or
        None): what a figure of the series needs, present whatever run.keep."""
        with self._open() as h:
            out = {
                "parameters": {k: h["parameters"][k][()] for k in h["parameters"]},
                "time": h["observables/psi6/time"][()],
                "psi6": h["observables/psi6/value"][()],
                "defects": h["observables/defects/value"][()],
                "config": json.loads(h["parameters"].attrs["config"]),
                "msd": None,
            }
            if "observables/msd" in h:
                v = h["observables/msd/value"][()]
                out["msd"] = {
                    "lag_time": h["observables/msd/lag_time"][()],
                    "value": [v[:, b] for b in range(v.shape[1])],
                }
        return out

    def hexatic_view(self) -> dict:
        """What the hexatic report reads of a batch: its manifest, parameters, |Ψ6| and ⟨|ΔN_nn|⟩ series,
        sample steps, box, config, and whether positions are kept."""
        with self._open() as h:
            return {
                "manifest": json.loads(h.attrs["warp_pf_manifest"]),
                "parameters": {k: h["parameters"][k][()] for k in ("d", "Pe", "replica", "status")},
                "psi6": h["observables/psi6/value"][()],
                "defects": h["observables/defects/value"][()],
                "step": h["observables/psi6/step"][()],
                "box": tuple(float(v) for v in h["particles/cells/box/edges"][()]),
                "config": json.loads(h["parameters"].attrs["config"]),
                "has_positions": "position" in h["particles/cells"],
            }

    def positions(self, replica_index: int, idx) -> np.ndarray:
        """Positions (len(idx), N, 2) [δx] of one replica at sample indices ``idx`` (increasing)."""
        with self._open() as h:
            ds = h["particles/cells/position/value"]
            return np.asarray(ds[np.asarray(idx, dtype=np.int64), replica_index], dtype=np.float64)

    def replica_fields(self, b: int) -> dict:
        """One replica's field snapshots (its slice only): step (F,), value (F, N, L, L), offsets (F, N, 2),
        box, config, status, and its centres at the snapshot steps where positions are kept (else None)."""
        with self._open() as h:
            step = h["fields/step"][()]
            out = {
                "step": step,
                "value": h["fields/value"][:, b],
                "offsets": h["fields/offsets"][:, b],
                "box": tuple(int(round(v)) for v in h["particles/cells/box/edges"][()]),
                "config": json.loads(h["parameters"].attrs["config"]),
                "status": str(decode_status(h["parameters/status"][b : b + 1])[0]),
                "centres": None,
            }
            cells = h["particles/cells"]
            if "position" in cells:  # run.keep = "full": the simulator's centres at the snapshot steps
                ps = cells["position/step"][()]
                idx = np.searchsorted(ps, step)
                if np.all(idx < len(ps)) and np.array_equal(ps[idx], step):
                    out["centres"] = np.mod(cells["position/value"][idx, b], out["box"])
        return out
