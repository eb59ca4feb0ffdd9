"""The sweep's ``grid.toml``: schema, defaults, validation and command-line overrides.

Every key is checked before any compute: unknown keys, wrong types, out-of-range
values and settings past the stability bound are refused with a message that
names the key, the value and what is allowed.  The README documents the schema;
``ensembles/*.toml`` are commented examples.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .params import ADVECTIONS, LAPLACIANS, PRECISIONS, ConfigError, ModelParams, Numerics, check_stability

# (type, default, lo, hi); lo/hi None = open.  type "int" accepts integral floats (1e5).
SCHEMA: dict[str, dict[str, tuple]] = {
    "system": {
        "n": ("int_or_list", 6, 2, 1000),
        "spacing": ("float", 16.0, 4.0, 1000.0),
        "Lx": ("int_or_none", None, 16, 1 << 14),
        "Ly": ("int_or_none", None, 16, 1 << 14),
        "init_radius": ("float", 7.0, 1.0, 100.0),
        "jitter": ("float", 0.5, 0.0, 4.0),
    },
    "model": {
        "eps": ("float", 0.1, 0.0, None),
        "phi0": ("float", 2.0, 1e-6, None),
        "R": ("float", 12.0, 1.0, None),
        "lam": ("float", 6000.0, 0.0, None),
        "gamma": ("float", 10.0, 1e-9, None),
        "Dr": ("float", 1e-4, 0.0, None),
        "xi": ("float", 2.0, 1e-6, None),
    },
    "grid": {
        "d": ("axis", None, 1e-6, 100.0),
        "Pe": ("axis", None, 0.0, 1000.0),
        "replicas": ("int", 3, 1, 100000),
        "seed": ("int", 0, 0, 2**31 - 1),
    },
    "protocol": {
        "relax_steps": ("int", 10_000, 0, 2**31 - 2),
        "equilibrate_steps": ("int", 1_000_000, 0, 2**31 - 2),
        "production_steps": ("int", 20_000_000, 1, 2**31 - 2),
        "sample_every": ("int", 1000, 1, 2**31 - 2),
        "fields_every": ("int", 0, 0, 2**31 - 2),
        "checkpoint_every": ("int", 100_000, 1, 2**31 - 2),
    },
    "numerics": {
        "dt": ("float", 0.5, 1e-9, 100.0),
        "precision": ("choice", "float32", PRECISIONS, None),
        "laplacian": ("choice", "9pt", tuple(LAPLACIANS), None),
        "advection": ("choice", "upwind3", tuple(ADVECTIONS), None),
        "L": ("int", 41, 9, 255),
        "recentre": ("float", 2.0, 0.5, 60.0),
        "border_tol": ("float", 0.25, 1e-9, 10.0),
        "area_range": ("pair", [0.2, 1.5], 0.0, 100.0),
        "force_unstable": ("bool", False, None, None),
        "integrator": ("choice", "euler", ("euler", "area_implicit"), None),
    },
    "run": {
        "device": ("str", "auto", None, None),
        "max_batch": ("int", 256, 1, 1 << 20),
        "output": ("str", "results", None, None),
        "executor": ("choice", "local", ("local", "dask"), None),
        "scheduler": ("str", "", None, None),
        "workers": ("int", 0, 0, 4096),
        "chunk": ("int", 1000, 1, 1 << 20),
    },
    "analysis": {
        "deff_window": ("pair", [0.25, 0.75], 0.0, 1.0),
        "d_eff_threshold": ("float", 5e-4, 0.0, None),
        "psi6_sem_threshold": ("float", 5e-4, 0.0, None),
        "defect_threshold": ("float", 0.05, 0.0, 6.0),
        "min_duration": ("float", 5.0, 0.0, None),
        "min_jumps": ("int", 2, 1, 1 << 20),
        "figure": ("bool", True, None, None),
    },
}

# keys that do not change results: a resumed run may differ in these
RUN_ONLY = {"run.device", "run.executor", "run.scheduler", "run.workers", "run.output", "analysis.figure"}


def _range_msg(key, v, lo, hi):
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{key} = {v!r} is out of range; allowed [{lo_s}, {hi_s}]"


def _num(key, v, kind, lo, hi):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{key} = {v!r}: expected {'an integer' if kind == 'int' else 'a number'}")
    if kind == "int":
        if isinstance(v, float) and (not math.isfinite(v) or v != int(v)):
            raise ConfigError(f"{key} = {v!r}: expected an integer")
        v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f"{key} = {v!r}: must be finite")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(_range_msg(key, v, lo, hi))
    return v


def expand_axis(key: str, v: Any, lo, hi) -> list[float]:
    """A grid axis: a list of values, or a table {start, stop, step} (stop included)."""
    if isinstance(v, dict):
        unknown = set(v) - {"start", "stop", "step"}
        if unknown or not {"start", "stop", "step"} <= set(v):
            raise ConfigError(f"{key}: a range needs exactly the keys start, stop, step (got {sorted(v)})")
        a, b, s = (_num(f"{key}.{k}", v[k], "float", None, None) for k in ("start", "stop", "step"))
        if s <= 0 or b < a:
            raise ConfigError(f"{key}: need step > 0 and stop ≥ start (got start={a}, stop={b}, step={s})")
        n = int(math.floor((b - a) / s + 1e-9)) + 1
        vals = [round(a + i * s, 12) for i in range(n)]
    elif isinstance(v, list):
        if not v:
            raise ConfigError(f"{key}: the list is empty")
        vals = [_num(f"{key}[{i}]", x, "float", None, None) for i, x in enumerate(v)]
    else:
        vals = [_num(key, v, "float", None, None)]
    for x in vals:
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise ConfigError(_range_msg(key, x, lo, hi))
    if len(set(vals)) != len(vals):
        raise ConfigError(f"{key}: repeated values {vals}")
    return vals


def _check_value(key: str, spec: tuple, v: Any):
    kind, _default, lo, hi = spec
    if kind in ("int", "float"):
        return _num(key, v, kind, lo, hi)
    if kind == "int_or_none":
        return None if v is None else _num(key, v, "int", lo, hi)
    if kind == "int_or_list":
        if isinstance(v, list):
            if not v:
                raise ConfigError(f"{key}: the list is empty")
            return [_num(f"{key}[{i}]", x, "int", lo, hi) for i, x in enumerate(v)]
        return _num(key, v, "int", lo, hi)
    if kind == "choice":
        if v not in lo:
            raise ConfigError(f"{key} = {v!r}: allowed values are {list(lo)}")
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise ConfigError(f"{key} = {v!r}: expected a string")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(f"{key} = {v!r}: expected true or false")
        return v
    if kind == "pair":
        if not (isinstance(v, list) and len(v) == 2):
            raise ConfigError(f"{key} = {v!r}: expected a list of two numbers")
        a, b = (_num(f"{key}[{i}]", x, "float", lo, hi) for i, x in enumerate(v))
        if not a < b:
            raise ConfigError(f"{key} = {v!r}: need the first value below the second")
        return [a, b]
    if kind == "axis":
        return expand_axis(key, v, lo, hi)
    raise AssertionError(kind)


def parse_override(s: str) -> tuple[str, Any]:
    """``section.key=value`` with a TOML value (bare words are taken as strings)."""
    if "=" not in s:
        raise ConfigError(f"--set {s!r}: expected section.key=value")
    k, v = s.split("=", 1)
    k = k.strip()
    try:
        val = tomllib.loads(f"x = {v.strip()}")["x"]
    except tomllib.TOMLDecodeError:
        val = v.strip()
    return k, val


def load_toml(path: str | Path) -> dict:
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such file")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: TOML syntax error: {e}") from None


def resolve(raw: dict, overrides: list[tuple[str, Any]] = ()) -> dict:
    """Validate ``raw`` (+ overrides) against the schema and fill in defaults."""
    raw = copy.deepcopy(raw)
    for k, v in overrides:
        if "." not in k:
            raise ConfigError(f"--set {k}: expected section.key")
        sec, key = k.split(".", 1)
        raw.setdefault(sec, {})
        if not isinstance(raw[sec], dict):
            raise ConfigError(f"[{sec}] must be a table")
        raw[sec][key] = v
    unknown = set(raw) - set(SCHEMA)
    if unknown:
        raise ConfigError(f"unknown section(s) {sorted(unknown)}; allowed {list(SCHEMA)}")
    cfg: dict[str, dict] = {}
    for sec, keys in SCHEMA.items():
        given = raw.get(sec, {})
        if not isinstance(given, dict):
            raise ConfigError(f"[{sec}] must be a table")
        bad = set(given) - set(keys)
        if bad:
            raise ConfigError(f"unknown key(s) {', '.join(f'{sec}.{b}' for b in sorted(bad))}; allowed: {sorted(keys)}")
        cfg[sec] = {}
        for key, spec in keys.items():
            name = f"{sec}.{key}"
            if key in given:
                cfg[sec][key] = _check_value(name, spec, given[key])
            elif spec[0] == "axis":
                raise ConfigError(f"{name} is required (a list, or a table with start, stop, step)")
            else:
                cfg[sec][key] = copy.deepcopy(spec[1])
    _cross_checks(cfg)
    return cfg


def _cross_checks(cfg: dict) -> None:
    pr = cfg["protocol"]
    if pr["production_steps"] % pr["sample_every"]:
        raise ConfigError(
            f"protocol.production_steps = {pr['production_steps']} must be a multiple of "
            f"protocol.sample_every = {pr['sample_every']}"
        )
    if pr["checkpoint_every"] % pr["sample_every"]:
        raise ConfigError(
            f"protocol.checkpoint_every = {pr['checkpoint_every']} must be a multiple of "
            f"protocol.sample_every = {pr['sample_every']}"
        )
    if pr["fields_every"] and pr["fields_every"] % pr["sample_every"]:
        raise ConfigError("protocol.fields_every must be a multiple of protocol.sample_every (or 0)")
    total = pr["relax_steps"] + pr["equilibrate_steps"] + pr["production_steps"]
    if total > 2**31 - 2:
        raise ConfigError(f"protocol: {total} steps in all exceed the step counter (2^31 - 2)")
    if pr["production_steps"] // pr["sample_every"] < 8:
        raise ConfigError("protocol: production_steps / sample_every must give at least 8 samples for the MSD fit")
    if cfg["run"]["executor"] == "dask" and not (cfg["run"]["scheduler"] or cfg["run"]["workers"]):
        raise ConfigError("run.executor = 'dask' needs run.scheduler (an address) or run.workers (> 0, a LocalCluster)")
    model = model_of(cfg)
    nm = numerics_of(cfg)
    for d in cfg["grid"]["d"]:
        check_stability(model, nm, d, force=cfg["numerics"]["force_unstable"])
    sy = cfg["system"]
    for n in sizes_of(cfg):
        Lx, Ly = box_of(cfg, n)
        if Lx < nm.L or Ly < nm.L:
            raise ConfigError(
                f"system: box {Lx}×{Ly} for n = {n} is smaller than numerics.L = {nm.L}; "
                "use n ≥ 3 or a smaller subdomain"
            )
        if sy["init_radius"] + 2 >= nm.L / 2 - 2:
            raise ConfigError(f"system.init_radius = {sy['init_radius']} does not fit numerics.L = {nm.L}")


def sizes_of(cfg: dict) -> list[int]:
    n = cfg["system"]["n"]
    return list(n) if isinstance(n, list) else [n]


def box_of(cfg: dict, n: int) -> tuple[int, int]:
    sy = cfg["system"]
    Lx = sy["Lx"] if sy["Lx"] is not None else int(round(sy["spacing"] * n))
    Ly = sy["Ly"] if sy["Ly"] is not None else int(math.floor(sy["spacing"] * n * math.sqrt(3.0) / 2.0))
    return Lx, Ly


def model_of(cfg: dict) -> ModelParams:
    return ModelParams(**cfg["model"])


def numerics_of(cfg: dict) -> Numerics:
    nm = {k: v for k, v in cfg["numerics"].items() if k != "force_unstable"}
    nm["area_range"] = tuple(nm["area_range"])
    return Numerics(**nm)


def physics_key(cfg: dict) -> dict:
    """The part of the config that determines results (for the resume check)."""
    out = {}
    for sec, keys in cfg.items():
        for k, v in keys.items():
            if f"{sec}.{k}" not in RUN_ONLY:
                out[f"{sec}.{k}"] = v
    return json.loads(json.dumps(out))


def task_seed(base: int, n: int, d: float, Pe: float, replica: int) -> int:
    """A task's seed depends on its own coordinates only, never on batch packing."""
    ss = np.random.SeedSequence([base, n, int(round(d * 1e6)), int(round(Pe * 1e6)), replica])
    return int(ss.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)
