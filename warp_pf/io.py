"""Result files: atomic writes, H5MD trajectories, tidy CSV tables.

Trajectory layout (H5MD 1.1 conventions, one file per batch of replicas)::

    h5md/                         attrs version, creator; author
    particles/cells/box           attrs dimension = 2, boundary = [periodic, periodic]; edges (2,)
    particles/cells/position/     step (S,), time (S,) [δt], value (S, B, N, 2) unwrapped centres [δx]
    particles/cells/theta/        step, time, value (S, B, N) [rad]
    particles/cells/area/         step, time, value (S, B, N)  ∫φ²/(πR²φ0²)
    observables/psi6/             step, time, value (S, B)     |Ψ6|(t)
    observables/defects/          step, time, value (S, B)     ⟨|ΔN_nn|⟩(t)
    parameters/                   d, Pe, alpha, K, v0, seed, replica, status (B,); attrs config (JSON)
    fields/                       (optional) step (F,), value (F, B, N, L, L), offsets (F, B, N, 2)

The replica axis is the second axis of every time series; ``parameters`` gives
what each replica index means.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pandas as pd


@contextmanager
def atomic_open(path: str | os.PathLike):
    """A binary file that appears at ``path`` only once it is completely written and synced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path) as f:
        f.write(data)


def atomic_write_json(path: str | os.PathLike, obj, indent: int | None = 1) -> None:
    """``obj`` as JSON (NumPy scalars and arrays converted); ``indent=None`` for long numeric series."""
    atomic_write_bytes(path, (json.dumps(obj, indent=indent, sort_keys=True, default=_jsonable) + "\n").encode())


def atomic_write_csv(path: str | os.PathLike, df: pd.DataFrame) -> None:
    atomic_write_bytes(path, df.to_csv(index=False, float_format="%.10g").encode())


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _series(g: h5py.Group, name: str, step, time, value) -> None:
    s = g.create_group(name)
    s.create_dataset("step", data=np.asarray(step, dtype=np.int64))
    s.create_dataset("time", data=np.asarray(time, dtype=np.float64))
    s.create_dataset("value", data=value, compression="gzip", compression_opts=4, shuffle=True)


def write_h5md(
    path: str | os.PathLike,
    box: tuple[int, int],
    samples: dict,
    parameters: dict,
    observables: dict,
    config: dict,
    fields: dict | None = None,
) -> None:
    """Write one batch's trajectory atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".h5.tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            h = f.create_group("h5md")
            h.attrs["version"] = np.array([1, 1])
            h.create_group("creator").attrs.update({"name": "warp_pf", "version": _version()})
            h.create_group("author").attrs["name"] = os.environ.get("USER", "warp_pf user")
            cells = f.create_group("particles/cells")
            b = cells.create_group("box")
            b.attrs["dimension"] = 2
            b.attrs["boundary"] = np.array([b"periodic", b"periodic"])
            b.create_dataset("edges", data=np.asarray(box, dtype=np.float64))
            st, t = samples["step"], samples["time"]
            _series(cells, "position", st, t, samples["position"])
            _series(cells, "theta", st, t, samples["theta"].astype(np.float32))
            _series(cells, "area", st, t, samples["area"].astype(np.float32))
            obs = f.create_group("observables")
            for name, val in observables.items():
                _series(obs, name, st, t, np.asarray(val))
            par = f.create_group("parameters")
            for k, v in parameters.items():
                v = np.asarray(v)
                par.create_dataset(k, data=v.astype("S") if v.dtype.kind == "U" else v)
            par.attrs["config"] = json.dumps(config, default=_jsonable)
            if fields:
                fg = f.create_group("fields")
                fg.create_dataset("step", data=np.asarray(fields["field_step"], dtype=np.int64))
                fg.create_dataset("value", data=fields["fields"], compression="gzip", compression_opts=4)
                fg.create_dataset("offsets", data=fields["field_offsets"])
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_h5md(path: str | os.PathLike) -> dict:
    """Read a batch file back into plain NumPy arrays."""
    out: dict = {}
    with h5py.File(path, "r") as f:
        c = f["particles/cells"]
        out["box"] = c["box/edges"][()]
        for k in ("position", "theta", "area"):
            out[k] = c[k]["value"][()]
        out["step"] = c["position/step"][()]
        out["time"] = c["position/time"][()]
        out["observables"] = {k: f["observables"][k]["value"][()] for k in f["observables"]}
        out["parameters"] = {k: f["parameters"][k][()] for k in f["parameters"]}
        out["config"] = json.loads(f["parameters"].attrs["config"])
        if "fields" in f:
            out["fields"] = {k: f["fields"][k][()] for k in f["fields"]}
    return out


def _version() -> str:
    from . import __version__

    return __version__
