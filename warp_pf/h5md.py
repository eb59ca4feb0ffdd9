"""H5MD trajectories: one file per batch, written atomically, checksummed per dataset.

Trajectory layout (H5MD 1.1 conventions, one file per batch of replicas)::

    h5md/                         attrs version, creator; author
    particles/cells/box           attrs dimension = 2, boundary = [periodic, periodic]; edges (2,)
    particles/cells/position/     step (S,), time (S,) [δt], value (S, B, N, 2) unwrapped centres [δx]
    particles/cells/theta/        step, time, value (S, B, N) [rad]
    particles/cells/area/         step, time, value (S, B, N)  ∫φ²/(πR²φ0²)
                                  (the three above only with run.keep = "full")
    observables/psi6/             step, time, value (S, B)     |Ψ6|(t)
    observables/defects/          step, time, value (S, B)     ⟨|ΔN_nn|⟩(t)
    observables/msd/              lag_time (S,) [δt], value (S, B)  MSD of the cells' centres [δx²]
    parameters/                   d, Pe, alpha, K, v0, seed, replica, status, L (B,); attrs config (JSON)
    fields/                       (optional) step (F,), value (F, B, N, L, L), offsets (F, B, N, 2)
    structure/                    (run.keep = "series" with snapshots) step (F,); n_nn, d_nn, chi, area,
                                  q, ecc (F, B, N): per-cell structure at the snapshots, instead of fields

The replica axis is the second axis of every time series; ``parameters`` gives
what each replica index means.  The root attribute ``warp_pf_manifest`` (JSON) says
which batch of which sweep the file belongs to; every dataset carries a Fletcher-32
checksum, so damaged data raises on reading instead of returning wrong numbers, and its H5MD
``unit`` attribute (:data:`UNITS`: δx, δt, rad, "1" for dimensionless).

Written like every result file (:mod:`warp_pf.files`): under a temporary name, synced, renamed.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from ._version import __version__
from .files import jsonable, temporary
from .paths import FileRefused, check_regular, parse_json

#: the H5MD ``unit`` attribute of each dataset (lattice units: δx the grid spacing, δt the time unit of
#: Δt = 0.5 δt; "1" dimensionless); readers get it as ``f[path].attrs["unit"]``
UNITS = {
    "particles/cells/box/edges": "δx",
    "particles/cells/position/value": "δx",
    "particles/cells/theta/value": "rad",
    "particles/cells/area/value": "1",  # ∫φ²/(πR²φ0²)
    "observables/psi6/value": "1",
    "observables/defects/value": "1",
    "observables/msd/lag_time": "δt",
    "observables/msd/value": "δx^2",
    "observables/msd_prefix/lag_time": "δt",
    "observables/msd_prefix/value": "δx^2",
    "fields/value": "1",  # φ (φ0 = 2 in a cell's bulk)
    "fields/offsets": "δx",
    "parameters/d": "1",
    "parameters/Pe": "1",
    "parameters/alpha": "1",
    "parameters/K": "δx^2",
    "parameters/v0": "δx/δt",
    "parameters/L": "δx",
    "structure/d_nn": "δx",
    "structure/area": "1",
    "structure/q": "1",
    "structure/ecc": "1",
    "structure/chi": "1",
    "structure/n_nn": "1",
}
SERIES_UNITS = {"step": "1", "time": "δt"}  # every series' step (count) and time axes


def _series(g: h5py.Group, name: str, step, time, value) -> None:
    s = g.create_group(name)
    s.create_dataset("step", data=np.asarray(step, dtype=np.int64), fletcher32=True)
    s.create_dataset("time", data=np.asarray(time, dtype=np.float64), fletcher32=True)
    s.create_dataset("value", data=value, compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)
    for k, u in SERIES_UNITS.items():
        s[k].attrs["unit"] = u


def _label_units(f: h5py.File) -> None:
    """Every dataset :data:`UNITS` names that the file holds gets its ``unit`` attribute."""
    for path, unit in UNITS.items():
        if path in f:
            f[path].attrs["unit"] = unit


class ErrorHoldingFile:
    """A file for h5py's file-object driver that never fails a write: the first ``OSError`` (a full disk, a
    quota, an I/O error) is held in :attr:`error`, and what HDF5 writes after it is kept in memory, so the library
    finishes and closes the file normally.  HDF5 does not survive a failed write (after ENOSPC its close fails
    and the process segfaults when it exits), so the writer raises the held error once the file is closed, and
    the partial file is removed (:func:`write_h5md`)."""

    def __init__(self, fd: int):
        self.fd, self.pos, self.size = fd, 0, 0
        self.error: OSError | None = None
        self._held: list[tuple[int, bytes]] = []  # (offset, bytes) written after the error, in order

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        base = {os.SEEK_SET: 0, os.SEEK_CUR: self.pos, os.SEEK_END: self.size}[whence]
        self.pos = base + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def write(self, data) -> int:
        data = bytes(data)
        if self.error is None:
            try:
                view, at = memoryview(data), self.pos
                while view:  # pwrite may write part of it
                    n = os.pwrite(self.fd, view, at)
                    view, at = view[n:], at + n
            except OSError as e:
                self.error = e
        if self.error is not None:
            self._held.append((self.pos, data))
        self.pos += len(data)
        self.size = max(self.size, self.pos)
        return len(data)

    def readinto(self, buf) -> int:
        n = len(buf)
        got = bytearray(os.pread(self.fd, n, self.pos))
        got.extend(bytes(n - len(got)))  # past the end of the file: zeros, as HDF5's own driver reads
        for at, data in self._held:  # what could not be written, over what is on disk
            lo, hi = max(at, self.pos), min(at + len(data), self.pos + n)
            if lo < hi:
                got[lo - self.pos : hi - self.pos] = data[lo - at : hi - at]
        buf[:] = got
        self.pos += n
        return n

    def read(self, n: int) -> bytes:
        buf = bytearray(n)
        self.readinto(buf)
        return bytes(buf)

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        if self.error is None:
            try:
                os.ftruncate(self.fd, size)
            except OSError as e:
                self.error = e
        self.size = size
        return size

    def flush(self) -> None:
        pass


def write_h5md(
    path: str | os.PathLike,
    box: tuple[int, int],
    samples: dict,
    parameters: dict,
    observables: dict,
    config: dict,
    fields: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
    manifest: dict | None = None,
    msd: tuple[np.ndarray, np.ndarray] | None = None,
    structure: dict | None = None,
    msd_prefix: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Write one batch's trajectory atomically (temporary file, then rename).

    ``fields`` is an iterable of ``(step (f,), value (f, B, N, L, L), offsets (f, B, N, 2))``
    blocks, appended in order, so a long run's snapshots never have to be in memory at once;
    ``msd`` is ``(lag_time (S,), value (S, B))``, ``msd_prefix`` the same for the production's first
    ``protocol.msd_prefix`` steps (``observables/msd_prefix``); ``structure`` the per-snapshot, per-cell rows
    ``{step: (F,), name: (F, B, N)}`` kept instead of the fields (``run.keep = "series"``).
    """
    path = Path(path)
    with temporary(path, ".h5.tmp") as (fd, tmp):
        out = ErrorHoldingFile(fd)
        try:
            _write_file(
                out, box, samples, parameters, observables, config, fields, manifest, msd, structure, msd_prefix
            )
            if out.error is not None:  # HDF5 closed the file cleanly; the partial one goes (temporary)
                raise out.error
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_file(out, box, samples, parameters, observables, config, fields, manifest, msd, structure, msd_prefix):
    """The trajectory's groups and datasets written through ``out`` (h5py's file-object driver)."""
    with h5py.File(out, "w") as f:
        if manifest is not None:
            f.attrs["warp_pf_manifest"] = json.dumps(manifest, sort_keys=True, default=jsonable)
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1])
        h.create_group("creator").attrs.update({"name": "warp_pf", "version": __version__})
        h.create_group("author").attrs["name"] = os.environ.get("USER", "warp_pf user")
        cells = f.create_group("particles/cells")
        b = cells.create_group("box")
        b.attrs["dimension"] = 2
        b.attrs["boundary"] = np.array([b"periodic", b"periodic"])
        b.create_dataset("edges", data=np.asarray(box, dtype=np.float64))
        st, t = samples["step"], samples["time"]
        if "position" in samples:  # run.keep = "series" keeps the observables only
            _series(cells, "position", st, t, samples["position"])
            _series(cells, "theta", st, t, np.asarray(samples["theta"]).astype(np.float32))
            _series(cells, "area", st, t, np.asarray(samples["area"]).astype(np.float32))
        obs = f.create_group("observables")
        for name, val in observables.items():
            _series(obs, name, st, t, np.asarray(val))
        for name, curves in (("msd", msd), ("msd_prefix", msd_prefix)):
            if curves is None:
                continue
            m = obs.create_group(name)
            m.create_dataset("lag_time", data=np.asarray(curves[0], dtype=np.float64), fletcher32=True)
            m.create_dataset(
                "value", data=np.asarray(curves[1], np.float64), compression="gzip", shuffle=True, fletcher32=True
            )
        par = f.create_group("parameters")
        for k, v in parameters.items():
            v = np.asarray(v)
            par.create_dataset(k, data=v.astype("S") if v.dtype.kind == "U" else v)
        par.attrs["config"] = json.dumps(config, default=jsonable)
        if fields is not None:
            _write_fields(f, fields)
        if structure is not None and len(structure["step"]):
            sg = f.create_group("structure")
            for k, v in structure.items():
                v = np.asarray(v)
                opts = {"compression": "gzip", "shuffle": True} if v.ndim > 1 else {}
                sg.create_dataset(k, data=v, fletcher32=True, **opts)
        _label_units(f)
        f.flush()


def _write_fields(f: h5py.File, blocks) -> None:
    fg = ds_step = ds_val = ds_off = None
    n = 0
    for step, value, offsets in blocks:
        step, value, offsets = np.asarray(step, np.int64), np.asarray(value), np.asarray(offsets)
        if fg is None:
            fg = f.create_group("fields")
            ds_step = fg.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
            chunk = (1, 1, *value.shape[2:])
            ds_val = fg.create_dataset(
                "value",
                shape=(0, *value.shape[1:]),
                maxshape=(None, *value.shape[1:]),
                dtype=value.dtype,
                chunks=chunk,
                compression="gzip",
                compression_opts=4,
                fletcher32=True,
            )
            ds_off = fg.create_dataset(
                "offsets", shape=(0, *offsets.shape[1:]), maxshape=(None, *offsets.shape[1:]), dtype=offsets.dtype
            )
        k = len(step)
        if k == 0:
            continue
        for ds, v in ((ds_step, step), (ds_val, value), (ds_off, offsets)):
            ds.resize(n + k, axis=0)
            ds[n : n + k] = v
        n += k


def open_h5(path: str | os.PathLike) -> h5py.File:
    """``h5py.File(path, "r")`` of a regular file only: a FIFO would block HDF5's open, a device never end, a loop of
    symbolic links is no file (``ValueError`` naming the file, before anything is opened)."""
    try:
        check_regular(path)
    except FileRefused as e:
        raise ValueError(f"{Path(path).name} {e}") from None
    return h5py.File(path, "r")


def h5md_manifest(path: str | os.PathLike) -> dict:
    """The manifest a trajectory was written with; raises ``ValueError`` if the file cannot be opened
    or has none (not written by this version, truncated, or not an HDF5 file)."""
    try:
        with open_h5(path) as f:
            if "warp_pf_manifest" not in f.attrs:
                raise ValueError(f"{Path(path).name}: no manifest (written by an older warp_pf?)")
            try:
                man = parse_json(f.attrs["warp_pf_manifest"])
            except FileRefused as e:
                raise ValueError(f"{Path(path).name}: its manifest {e}") from None
            shape = f["observables/psi6/value"].shape
            if "observables/msd/value" not in f:
                raise ValueError(f"{Path(path).name}: no MSD curves (observables/msd)")
            if f["observables/msd/value"].shape[1:] != shape[1:]:
                raise ValueError(f"{Path(path).name}: MSD of shape {f['observables/msd/value'].shape}, series {shape}")
            kept = "full" if "position" in f["particles/cells"] else "series"
    except ValueError:
        raise
    except Exception as e:  # h5py raises OSError/KeyError/RuntimeError for damaged files
        raise ValueError(f"{Path(path).name}: unreadable ({type(e).__name__}: {e})") from None
    return {"manifest": man, "series_shape": list(shape), "keep": kept}


#: the groups a batch's table checksums (warp_pf.identity.series_digest): what the tables, labels and figures
#: are computed from, whatever run.keep is; positions and fields (run.keep = "full") only carry Fletcher-32
KEPT_GROUPS = ("observables", "parameters", "structure")


def kept_series(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every dataset under :data:`KEPT_GROUPS`, by its path in the file; ``ValueError`` if unreadable."""
    out: dict[str, np.ndarray] = {}
    try:
        with open_h5(path) as f:

            def keep(name: str, obj) -> None:
                if isinstance(obj, h5py.Dataset):
                    out[obj.name.lstrip("/")] = obj[()]

            for group in KEPT_GROUPS:
                if group in f:
                    f[group].visititems(keep)
    except Exception as e:  # h5py raises OSError/KeyError/RuntimeError for damaged files
        raise ValueError(f"{Path(path).name}: unreadable ({type(e).__name__}: {e})") from None
    return out


def read_h5md(path: str | os.PathLike) -> dict:
    """Read a batch file back into plain NumPy arrays."""
    out: dict = {}
    with open_h5(path) as f:
        c = f["particles/cells"]
        out["box"] = c["box/edges"][()]
        for k in ("position", "theta", "area"):
            if k in c:
                out[k] = c[k]["value"][()]
        out["step"] = f["observables/psi6/step"][()]
        out["time"] = f["observables/psi6/time"][()]
        out["observables"] = {k: f["observables"][k]["value"][()] for k in f["observables"]}
        if "observables/msd" in f:
            out["lag_time"] = f["observables/msd/lag_time"][()]
        out["parameters"] = {k: f["parameters"][k][()] for k in f["parameters"]}
        out["config"] = json.loads(f["parameters"].attrs["config"])
        if "fields" in f:
            out["fields"] = {k: f["fields"][k][()] for k in f["fields"]}
        if "structure" in f:
            out["structure"] = {k: f["structure"][k][()] for k in f["structure"]}
    return out
