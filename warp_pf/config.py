"""The sweep's ``grid.toml``: schema, defaults, validation and command-line overrides.

Every key is checked before any compute and before anything is written: unknown
keys, wrong types, out-of-range values, settings past the stability bound, grids
too large to expand, subdomains that cannot hold a cell and parameters that make
the model degenerate are refused with a message that names the key, the value and
what is allowed.  Checks that depend on the machine (memory, disk, devices) are in
:mod:`warp_pf.resources`.  docs/configuration.md documents the schema; ``ensembles/*.toml`` are
commented examples.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .analysis.phases import Thresholds, min_run_samples
from .geometry import BOX_SIDE, paper_sides
from .params import (
    ADVECTIONS,
    H_SUMS,
    INTEGRATORS,
    L_RANGE,
    LAPLACIANS,
    PRECISIONS,
    ConfigError,
    ModelParams,
    Numerics,
    check_cells,
    check_initial_radius,
    check_point,
    check_stability,
    check_subdomain,
    subdomain_for,
)

# Limits checked before a grid is expanded (a typo in a step must not exhaust memory).
MAX_AXIS_VALUES = 10_000  # values of one grid axis
MAX_TASKS = 100_000  # (N, d, Pe, replica) tasks of one sweep
MAX_CONFIG_BYTES = 1 << 20  # a grid.toml is a few hundred bytes

_MODEL, _NUMERICS = ModelParams(), Numerics()

#: version of the rules that turn kept series into the analysis columns; raised whenever a rule changes,
#: so that tables computed under the old ones are relabelled.  2: a replica's own method-A threshold is
#: scaled by √replicas, and replicas carry the stationarity columns (half means, ``stationary``).
ANALYSIS_RULES = 2

# (type, default, lo, hi); lo/hi None = open.  type "int" accepts integral floats (1e5).  The model's and
# the numerics' defaults and bounds are those of ModelParams and Numerics (their rules hold for the API
# too): the schema checks only the type of those keys, resolve() builds the dataclasses to check the rest.
SCHEMA: dict[str, dict[str, tuple]] = {
    "system": {
        "n": ("int_or_list", 6, 2, 1000),
        "spacing": ("float", 16.0, 4.0, 1000.0),
        "Lx": ("int_or_none", None, *BOX_SIDE),
        "Ly": ("int_or_none", None, *BOX_SIDE),
        "init_radius": ("float", 7.0, 1.0, 100.0),
        "jitter": ("float", 0.5, 0.0, 4.0),
    },
    "model": {k: ("float", getattr(_MODEL, k), None, None) for k in ("eps", "phi0", "R", "lam", "gamma", "Dr", "xi")},
    "grid": {
        "d": ("axis", None, 1e-6, 100.0),
        "Pe": ("axis", None, 0.0, 1000.0),
        "points": ("points", None, (1e-6, 100.0), (0.0, 1000.0)),
        "Pe_for_n": ("axis_table", {}, 0.0, 1000.0),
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
        "msd_every": ("int", 0, 0, 2**31 - 2),
        "msd_prefix": ("int", 0, 0, 2**31 - 2),
    },
    "numerics": {
        "dt": ("float", _NUMERICS.dt, None, None),
        "precision": ("choice", _NUMERICS.precision, PRECISIONS, None),
        "laplacian": ("choice", _NUMERICS.laplacian, tuple(LAPLACIANS), None),
        "advection": ("choice", _NUMERICS.advection, tuple(ADVECTIONS), None),
        "L": ("L", "auto", *L_RANGE),  # the sweep's default picks L per point (subdomain_for)
        "recentre": ("float", _NUMERICS.recentre, None, None),
        "border_tol": ("float", _NUMERICS.border_tol, None, None),
        "area_range": ("pair", list(_NUMERICS.area_range), None, None),
        "force_unstable": ("bool", False, None, None),
        "integrator": ("choice", _NUMERICS.integrator, INTEGRATORS, None),
        "h_sum": ("choice", _NUMERICS.h_sum, H_SUMS, None),
    },
    "run": {
        "device": ("device", "auto", None, None),
        "max_batch": ("int", 256, 1, 1 << 20),
        "output": ("path", "results", None, None),
        "executor": ("choice", "local", ("local", "dask"), None),
        "scheduler": ("str", "", None, None),
        "workers": ("int", 0, 0, 1024),
        "chunk": ("int", 1000, 1, 1 << 20),
        "shard": ("shard", "", None, None),
        "keep": ("choice", "full", ("full", "series"), None),
        "concurrent": ("int", 1, 1, 16),
        "processes": ("L", "auto", 1, 1024),
    },
    "analysis": {
        "deff_window": ("pair", [0.25, 0.75], 0.0, 1.0),
        "d_eff_threshold": ("float", 5e-4, 0.0, None),
        "psi6_sem_threshold": ("float", 5e-4, 0.0, None),
        "defect_threshold": ("float", 0.05, 0.0, 6.0),
        "min_duration": ("float", 5.0, 0.0, None),
        "min_jumps": ("int", 2, 1, 1 << 20),
        "min_state_fraction": ("float", 0.1, 0.0, 0.5),
        "figure": ("bool", True, None, None),
    },
}

# keys that do not change results: a resumed run may differ in these (run.max_batch only changes the
# packing of a new RESULTS_DIR; a resume keeps the stored plan, and a replica's results do not depend on its batch)
RUN_ONLY = {
    "run.device",
    "run.max_batch",
    "run.executor",
    "run.scheduler",
    "run.workers",
    "run.output",
    "run.chunk",
    "run.concurrent",
    "run.processes",
    "analysis.figure",
}
# keys that select which part of a sweep a RESULTS_DIR holds, or how much of it is kept: a resume must
# agree on them (physics_key), but shards of one sweep share one config hash, so the merge can tell
# they belong together
NOT_HASHED = {"run.shard", "run.keep"}
_SHARD = re.compile(r"^(\d{1,6})/(\d{1,6})$")

_DEVICE = re.compile(r"^(auto|cpu|cuda(:\d{1,3})?)$")


def _range_msg(key, v, lo, hi):
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{key} = {v!r} is out of range; allowed [{lo_s}, {hi_s}]"


def _num(key, v, kind, lo, hi):
    what = "an integer" if kind == "int" else "a number"
    if lo is not None or hi is not None:
        what += f" in [{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{key} = {v!r}: expected {what}")
    if kind == "int":
        if isinstance(v, float) and (not math.isfinite(v) or v != int(v)):
            raise ConfigError(f"{key} = {v!r}: expected {what}")
        v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f"{key} = {v!r}: must be finite")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(_range_msg(key, v, lo, hi))
    return v


def expand_axis(key: str, v: Any, lo, hi) -> list[float]:
    """A grid axis: a list of values, or a table {start, stop, step} (stop included).

    The number of values is checked before they are made (at most ``MAX_AXIS_VALUES``).
    """
    if isinstance(v, dict):
        unknown = set(v) - {"start", "stop", "step"}
        if unknown or not {"start", "stop", "step"} <= set(v):
            raise ConfigError(f"{key}: a range needs exactly the keys start, stop, step (got {sorted(v)})")
        a, b, s = (_num(f"{key}.{k}", v[k], "float", None, None) for k in ("start", "stop", "step"))
        if s <= 0 or b < a:
            raise ConfigError(f"{key}: need step > 0 and stop ≥ start (got start={a}, stop={b}, step={s})")
        count = (b - a) / s
        if not math.isfinite(count) or count + 1 > MAX_AXIS_VALUES:
            raise ConfigError(
                f"{key}: start={a:g}, stop={b:g}, step={s:g} expands to {count + 1:.3g} values; "
                f"at most {MAX_AXIS_VALUES} (check the step)"
            )
        n = int(math.floor(count + 1e-9)) + 1
        vals = [round(a + i * s, 12) for i in range(n)]
    elif isinstance(v, list):
        if not v:
            raise ConfigError(f"{key}: the list is empty")
        if len(v) > MAX_AXIS_VALUES:
            raise ConfigError(f"{key}: {len(v)} values; at most {MAX_AXIS_VALUES}")
        vals = [_num(f"{key}[{i}]", x, "float", None, None) for i, x in enumerate(v)]
    else:
        vals = [_num(key, v, "float", None, None)]
    for x in vals:
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise ConfigError(_range_msg(key, x, lo, hi))
    if len(set(vals)) != len(vals):
        raise ConfigError(f"{key}: repeated values {_repeated(vals)}")
    return vals


def _repeated(vals) -> list:
    seen, rep = set(), []
    for x in vals:
        if x in seen and x not in rep:
            rep.append(x)
        seen.add(x)
    return rep


def expand_points(key: str, v: Any, d_range, pe_range) -> list[list[float]]:
    """An explicit list of (d, Pe) pairs: ``[[0.1, 1.6], [2.0, 0.6]]``."""
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{key}: expected a non-empty list of [d, Pe] pairs, e.g. [[0.1, 1.6], [2.0, 0.6]]")
    if len(v) > MAX_TASKS:
        raise ConfigError(f"{key}: {len(v)} points; at most {MAX_TASKS}")
    out = []
    for i, p in enumerate(v):
        if not (isinstance(p, list) and len(p) == 2):
            raise ConfigError(f"{key}[{i}] = {p!r}: expected a pair [d, Pe]")
        out.append([_num(f"{key}[{i}] d", p[0], "float", *d_range), _num(f"{key}[{i}] Pe", p[1], "float", *pe_range)])
    pairs = [tuple(p) for p in out]
    if len(set(pairs)) != len(pairs):
        raise ConfigError(f"{key}: repeated points {[list(p) for p in _repeated(pairs)]}")
    return out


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
            vals = [_num(f"{key}[{i}]", x, "int", lo, hi) for i, x in enumerate(v)]
            if len(set(vals)) != len(vals):
                raise ConfigError(f"{key}: repeated values {_repeated(vals)}")
            return vals
        return _num(key, v, "int", lo, hi)
    if kind == "L":
        if v == "auto":
            return v
        if isinstance(v, str):
            raise ConfigError(f"{key} = {v!r}: expected an integer in [{lo}, {hi}] or 'auto'")
        return _num(key, v, "int", lo, hi)
    if kind == "choice":
        if v not in lo:
            raise ConfigError(f"{key} = {v!r}: allowed values are {list(lo)}")
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise ConfigError(f"{key} = {v!r}: expected a string")
        return v
    if kind == "path":
        if not isinstance(v, str):
            raise ConfigError(f"{key} = {v!r}: expected a directory path (a string)")
        if not v.strip():
            raise ConfigError(f"{key} is empty; give the directory the results go to (default 'results')")
        if "\x00" in v:
            raise ConfigError(f"{key} = {v!r}: a path cannot contain NUL characters")
        return os.path.expanduser(v)
    if kind == "shard":
        return parse_shard(key, v)
    if kind == "device":
        if not isinstance(v, str) or not _DEVICE.match(v):
            raise ConfigError(f"{key} = {v!r}: allowed 'auto', 'cpu', 'cuda' or 'cuda:N'")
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
    if kind == "points":
        return expand_points(key, v, lo, hi)
    if kind == "axis_table":
        if not isinstance(v, dict):
            raise ConfigError(f"{key} = {v!r}: expected a table whose keys are values of system.n")
        return {str(k): expand_axis(f"{key}.{k}", x, lo, hi) for k, x in v.items()}
    raise AssertionError(kind)


def parse_shard(key: str, v: Any) -> str:
    """``"i/k"`` (0 ≤ i < k), or ``""`` for the whole sweep; returned normalised (no leading zeros)."""
    if v == "":
        return ""
    m = _SHARD.match(v) if isinstance(v, str) else None
    if not m:
        raise ConfigError(f"{key} = {v!r}: expected 'i/k' with 0 ≤ i < k, e.g. '0/4' (or '' for the whole sweep)")
    i, k = int(m.group(1)), int(m.group(2))
    if not 0 <= i < k:
        raise ConfigError(f"{key} = {v!r}: need 0 ≤ i < k (shards are numbered 0 … k-1)")
    return f"{i}/{k}"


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
    """Read a grid.toml; anything that is not a small UTF-8 TOML file is refused with a message."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot be read ({e.strerror or e})") from None
    if p.is_dir():
        raise ConfigError(f"{p} is a directory; expected a grid.toml file")
    if not p.is_file():
        raise ConfigError(f"{p} is not a regular file; expected a grid.toml file")
    if st.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{p}: {st.st_size} bytes is far too large for a grid.toml (at most {MAX_CONFIG_BYTES})")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"{p}: cannot be read ({e.strerror or e})") from None
    if b"\x00" in data:
        raise ConfigError(f"{p}: binary file (contains NUL bytes); expected a grid.toml text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); TOML files must be UTF-8"
        ) from None
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors add is not TOML, but harmless
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: TOML syntax error: {e}") from None


def _apply_override(raw: dict, k: str, v: Any) -> None:
    parts = k.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"--set {k}: expected section.key")
    node = raw
    for depth, part in enumerate(parts[:-1]):
        node.setdefault(part, {})
        if not isinstance(node[part], dict):
            where = "[" + ".".join(parts[: depth + 1]) + "]"
            raise ConfigError(f"--set {k}: {where} is not a table")
        node = node[part]
    node[parts[-1]] = v


def _did_you_mean(name: str, allowed, fmt: str) -> str:
    """``" (did you mean X?)"`` for the closest allowed name, if one is close (a typo, another case)."""
    import difflib

    by_lower = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=1, cutoff=0.6)
    return f" (did you mean {fmt.format(by_lower[close[0]])} for {fmt.format(name)}?)" if close else ""


def resolve(raw: dict, overrides: list[tuple[str, Any]] = ()) -> Sweep:
    """Validate ``raw`` (+ overrides) against the schema and fill in defaults."""
    raw = copy.deepcopy(raw)
    for k, v in overrides:
        _apply_override(raw, k, v)
    unknown = set(raw) - set(SCHEMA)
    if unknown:
        hint = "".join(_did_you_mean(u, SCHEMA, "[{}]") for u in sorted(unknown))
        raise ConfigError(f"unknown section(s) {sorted(unknown)}; allowed {list(SCHEMA)}{hint}")
    cfg: dict[str, dict] = {}
    for sec, keys in SCHEMA.items():
        given = raw.get(sec, {})
        if not isinstance(given, dict):
            raise ConfigError(f"[{sec}] must be a table")
        bad = set(given) - set(keys)
        if bad:
            hint = "".join(_did_you_mean(b, keys, f"{sec}.{{}}") for b in sorted(bad))
            names = ", ".join(f"{sec}.{b}" for b in sorted(bad))
            raise ConfigError(f"unknown key(s) {names}; allowed: {sorted(keys)}{hint}")
        cfg[sec] = {}
        for key, spec in keys.items():
            name = f"{sec}.{key}"
            cfg[sec][key] = _check_value(name, spec, given[key]) if key in given else copy.deepcopy(spec[1])
    _model(cfg)  # the model's own rules (ModelParams)
    _numerics(cfg, L_RANGE[1] if cfg["numerics"]["L"] == "auto" else None)  # and the numerics' (per L below)
    _check_grid(cfg)
    _cross_checks(cfg)
    return Sweep.from_resolved(cfg)


def reload(stored: dict, overrides: list[tuple[str, Any]] = ()) -> Sweep:
    """Validate a resolved config again (a RESULTS_DIR's ``config.json``), with overrides."""
    if not isinstance(stored, dict):
        raise ConfigError("config.json: expected a table of sections")
    raw = {
        sec: {k: v for k, v in keys.items() if v is not None} for sec, keys in stored.items() if isinstance(keys, dict)
    }
    return resolve(raw, overrides)


def _check_grid(cfg: dict) -> None:
    g = cfg["grid"]
    sizes = _sizes(cfg)
    if g["points"] is not None:
        given = [k for k in ("d", "Pe") if g[k] is not None]
        if given:
            raise ConfigError(
                f"grid.points and grid.{'/grid.'.join(given)} are exclusive: give either a list of (d, Pe) "
                "points or the axes grid.d and grid.Pe"
            )
        if g["Pe_for_n"]:
            raise ConfigError("grid.Pe_for_n overrides grid.Pe per N; it cannot be combined with grid.points")
    else:
        if g["d"] is None:
            raise ConfigError(
                "grid.d is required (a list, or a table with start, stop, step), or give grid.points = [[d, Pe], ...]"
            )
        for k in g["Pe_for_n"]:
            if not (k.isdigit() and str(int(k)) == k and int(k) in sizes):
                raise ConfigError(f"grid.Pe_for_n.{k}: keys must be values of system.n = {cfg['system']['n']}")
        uncovered = [n for n in sizes if str(n) not in g["Pe_for_n"]]
        if g["Pe"] is None and uncovered:
            raise ConfigError(
                "grid.Pe is required (a list, or a table with start, stop, step)"
                + (f" for n = {uncovered} (not in grid.Pe_for_n)" if g["Pe_for_n"] else "")
            )
    tasks = sum(len(_points(cfg, n)) for n in sizes) * g["replicas"]
    if tasks > MAX_TASKS:
        raise ConfigError(
            f"grid: {tasks} tasks (points × replicas × N) is more than one sweep can plan (at most {MAX_TASKS}); "
            "split it into several sweeps"
        )


def _check_model(cfg: dict) -> None:
    """Every point's (d, Pe) under this model.  A sweep needs D_r > 0 even at Pe = 0: its analysis
    counts time in units of 1/D_r (the D_eff window, method B's smoothing)."""
    model = _model(cfg)
    if model.Dr == 0:
        raise ConfigError("model.Dr = 0 leaves Pe = v0/(D_r R) undefined (every v0 would be 0); allowed > 0")
    for n in _sizes(cfg):
        for d, pe in _points(cfg, n):
            check_point(d, pe, model)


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
    total = pr["relax_steps"] + pr["equilibrate_steps"] + pr["production_steps"]
    if total > 2**31 - 2:
        raise ConfigError(f"protocol: {total} steps in all exceed the step counter (2^31 - 2)")
    if pr["production_steps"] // pr["sample_every"] < 8:
        raise ConfigError("protocol: production_steps / sample_every must give at least 8 samples for the MSD fit")
    if pr["fields_every"]:
        if pr["fields_every"] % pr["sample_every"]:
            raise ConfigError("protocol.fields_every must be a multiple of protocol.sample_every (or 0)")
        start = pr["relax_steps"] + pr["equilibrate_steps"]
        if start % pr["sample_every"]:
            raise ConfigError(
                "protocol.fields_every > 0 needs relax_steps + equilibrate_steps to be a multiple of sample_every "
                "(snapshots are taken at sample steps that are multiples of fields_every)"
            )
        if Protocol(**cfg["protocol"]).field_count == 0:
            raise ConfigError(
                f"protocol.fields_every = {pr['fields_every']} gives no snapshot during production "
                f"(steps {start} to {total}); use a smaller value or 0"
            )
    if pr["msd_every"]:
        if pr["msd_every"] % pr["sample_every"] or pr["production_steps"] % pr["msd_every"]:
            raise ConfigError(
                f"protocol.msd_every = {pr['msd_every']} must be a multiple of protocol.sample_every = "
                f"{pr['sample_every']} and divide protocol.production_steps = {pr['production_steps']} (or be 0)"
            )
        if pr["production_steps"] // pr["msd_every"] < 8:
            raise ConfigError("protocol: production_steps / msd_every must give at least 8 MSD samples for the fit")
    if pr["msd_prefix"]:
        stride = pr["msd_every"] or pr["sample_every"]
        mp = pr["msd_prefix"]
        if mp > pr["production_steps"] or mp % stride or mp % pr["sample_every"]:
            raise ConfigError(
                f"protocol.msd_prefix = {pr['msd_prefix']}: allowed a multiple of the MSD's stride ({stride}) and of "
                f"sample_every, at most production_steps = {pr['production_steps']} (0: none)"
            )
        if pr["msd_prefix"] // stride < 8:
            raise ConfigError(
                f"protocol.msd_prefix = {pr['msd_prefix']}: its MSD needs at least 8 samples "
                f"(≥ {8 * stride} steps at a stride of {stride})"
            )
    S = pr["production_steps"] // (pr["msd_every"] or pr["sample_every"])
    a, b = cfg["analysis"]["deff_window"]
    in_window = math.floor(b * (S - 1) + 1e-9) - math.ceil(a * (S - 1) - 1e-9) + 1
    if in_window < 2:
        raise ConfigError(
            f"analysis.deff_window = [{a:g}, {b:g}] holds {max(in_window, 0)} of the {S} lags of production; "
            "the D_eff fit needs at least 2 (widen it or take more samples)"
        )
    run = cfg["run"]
    if run["executor"] == "dask" and not (run["scheduler"] or run["workers"]):
        raise ConfigError("run.executor = 'dask' needs run.scheduler (an address) or run.workers (> 0, a LocalCluster)")
    if run["executor"] == "local" and (run["scheduler"] or run["workers"]):
        raise ConfigError("run.scheduler and run.workers are for run.executor = 'dask'; set it or remove them")
    if run["executor"] == "dask" and run["concurrent"] > 1:
        raise ConfigError(
            f"run.concurrent = {run['concurrent']}: allowed 1 with run.executor = 'dask' (a Dask worker runs one "
            "batch at a time; batches at once are run.workers there)"
        )
    if run["scheduler"] and run["workers"]:
        raise ConfigError("run.scheduler (an existing cluster) and run.workers (a LocalCluster) are exclusive")
    if run["processes"] != "auto" and run["processes"] > 1 and run["executor"] != "local":
        raise ConfigError(
            f"run.processes = {run['processes']}: allowed 'auto' or 1 with run.executor = 'dask' (its workers are "
            "the processes there: run.workers)"
        )
    if run["processes"] != "auto" and run["processes"] > 1 and run["concurrent"] > 1:
        raise ConfigError(
            f"run.processes = {run['processes']} with run.concurrent = {run['concurrent']}: one or the other (batches "
            "in processes of their own on the CPU, or in turns on one GPU)"
        )
    _check_model(cfg)
    model = _model(cfg)
    sy = cfg["system"]
    auto = cfg["numerics"]["L"] == "auto"
    for n in _sizes(cfg):
        Lx, Ly = _box(cfg, n)
        for L, (d, pe) in _subdomains(cfg, n).items():
            where = f"numerics.L = 'auto' gives L = {L} at (d, Pe) = ({d:g}, {pe:g}); " if auto else ""
            name = "L" if auto else "numerics.L"
            if Lx < L or Ly < L:
                raise ConfigError(
                    f"{where}the box {Lx}×{Ly} for n = {n} is smaller than {name} = {L}: a cell would overlap "
                    f"itself; use a larger n{' or set numerics.L' if auto else ' or a smaller subdomain'}"
                )
            nm = _numerics(cfg, L)  # recentre ≤ L/4 and the rest of Numerics' own checks
            check_cells(model, nm)
            check_subdomain(model, nm, name=name, where=where)
            check_initial_radius(model, nm, sy["init_radius"], name=name, where=where)
    checked: set[float] = set()
    for n in _sizes(cfg):
        for d, pe in _points(cfg, n):
            if d not in checked:
                checked.add(d)
                check_stability(model, _numerics(cfg, _L(cfg, d, pe)), d, force=cfg["numerics"]["force_unstable"])


def _subdomains(cfg: dict, n: int) -> dict[int, tuple[float, float]]:
    """The distinct subdomain sides of N = n², each with the first point that uses it."""
    out: dict[int, tuple[float, float]] = {}
    for d, pe in _points(cfg, n):
        out.setdefault(_L(cfg, d, pe), (d, pe))
    return out


def _sizes(cfg: dict) -> list[int]:
    n = cfg["system"]["n"]
    return list(n) if isinstance(n, list) else [n]


def _points(cfg: dict, n: int) -> list[tuple[float, float]]:
    g = cfg["grid"]
    return grid_points(g["points"], g["d"], g["Pe"], g["Pe_for_n"], n)


def grid_points(points, d, Pe, Pe_for_n: Mapping, n: int) -> list[tuple[float, float]]:
    """The (d, Pe) points of N = n², in grid order (d outer, Pe inner; or as listed in grid.points)."""
    if points is not None:
        return [(float(dd), float(pe)) for dd, pe in points]
    return [(dd, pe) for dd in d for pe in Pe_for_n.get(str(n), Pe)]


def _L(cfg: dict, d: float, Pe: float) -> int:
    """Subdomain side of the point (d, Pe): numerics.L, or ``subdomain_for`` when it is 'auto'."""
    L = cfg["numerics"]["L"]
    return subdomain_for(_model(cfg), d, Pe) if L == "auto" else int(L)


def _box(cfg: dict, n: int) -> tuple[int, int]:
    sy = cfg["system"]
    return box_sides(sy["Lx"], sy["Ly"], sy["spacing"], n)


def box_sides(Lx: int | None, Ly: int | None, spacing: float, n: int) -> tuple[int, int]:
    """(Lx, Ly) of the box of N = n² cells [δx]: those given, else the paper's box of n rows of n cells."""
    px, py = paper_sides(n, spacing)
    return (px if Lx is None else Lx, py if Ly is None else Ly)


def _model(cfg: dict) -> ModelParams:
    return ModelParams(**cfg["model"])


def _numerics(cfg: dict, L: int | None = None) -> Numerics:
    """The Numerics of a batch with subdomain side ``L`` (required when numerics.L is 'auto')."""
    nm = {k: v for k, v in cfg["numerics"].items() if k != "force_unstable"}
    if L is not None:
        nm["L"] = int(L)
    elif nm["L"] == "auto":
        raise ValueError("numerics.L = 'auto': pass the batch's L")
    nm["area_range"] = tuple(nm["area_range"])
    return Numerics(**nm)


# sections whose values determine what is simulated; [analysis] only labels what was simulated, and a
# change there relabels a finished RESULTS_DIR from its kept series instead of recomputing it
SIMULATION_SECTIONS = ("system", "model", "grid", "protocol", "numerics")


def _non_default(cfg: dict, sections, extra=()) -> dict:
    """``section.key: value`` of the given sections (and extra keys) where the value is not the schema's
    default, as plain JSON types.  Leaving defaults out keeps a stored config's identity when a later
    version adds a key whose default reproduces the old behaviour."""
    out = {}
    missing = object()  # a key this version does not know always differs
    for sec in sections:
        for k, v in cfg.get(sec, {}).items():
            if f"{sec}.{k}" not in RUN_ONLY and v != SCHEMA[sec].get(k, (None, missing))[1]:
                out[f"{sec}.{k}"] = v
    for name in extra:
        sec, k = name.split(".")
        if cfg.get(sec, {}).get(k, SCHEMA[sec][k][1]) != SCHEMA[sec][k][1]:
            out[name] = cfg[sec][k]
    return json.loads(json.dumps(out))


def simulation_key(cfg: dict) -> dict:
    """``section.key: value`` of what is simulated, defaults left out: what the config hash covers."""
    return _non_default(cfg, SIMULATION_SECTIONS)


def physics_key(cfg: dict) -> dict:
    """What a RESULTS_DIR must agree on to be resumed: the simulation (:data:`SIMULATION_SECTIONS`), the
    shard it holds and what it keeps (``run.shard``, ``run.keep``); keys at their default left out."""
    return _non_default(cfg, SIMULATION_SECTIONS, sorted(NOT_HASHED))


def config_hash(cfg: dict) -> str:
    """SHA-256 (16 hex digits) of what is simulated, the same on every machine and for every shard of a
    sweep and every analysis setting (``run.shard``, ``run.keep`` and ``[analysis]`` are left out)."""
    text = json.dumps(simulation_key(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def task_seed(base: int, n: int, d: float, Pe: float, replica: int) -> int:
    """A task's seed depends on its own coordinates only, never on batch packing."""
    ss = np.random.SeedSequence([base, n, int(round(d * 1e6)), int(round(Pe * 1e6)), replica])
    return int(ss.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


# ---------------------------------------------------------------------- the typed sweep
@dataclass(frozen=True)
class System:
    """[system]: N = n² cells per replica for each n, in the paper's box (or Lx × Ly) [δx]."""

    n: tuple[int, ...]
    spacing: float
    Lx: int | None
    Ly: int | None
    init_radius: float
    jitter: float


@dataclass(frozen=True)
class Grid:
    """[grid]: the (d, Pe) axes (or explicit points), replicas per point, base seed."""

    d: tuple[float, ...] | None
    Pe: tuple[float, ...] | None
    points: tuple[tuple[float, float], ...] | None
    Pe_for_n: Mapping[str, tuple[float, ...]]  # read-only
    replicas: int
    seed: int


@dataclass(frozen=True)
class Protocol:
    """[protocol] [steps]: relaxation at Pe = 0, motile equilibration, sampled production."""

    relax_steps: int
    equilibrate_steps: int
    production_steps: int
    sample_every: int
    fields_every: int
    checkpoint_every: int
    msd_every: int
    msd_prefix: int = 0  # also the MSD of the first msd_prefix production steps (a long run read as a short one)

    @property
    def total_steps(self) -> int:
        return self.relax_steps + self.equilibrate_steps + self.production_steps

    @property
    def production_start(self) -> int:
        return self.relax_steps + self.equilibrate_steps

    @property
    def samples(self) -> int:
        """Samples of production per replica (|Ψ6|, defects)."""
        return self.production_steps // self.sample_every

    @property
    def msd_stride(self) -> int:
        """Steps between the positions the MSD uses (``msd_every``, or every sample)."""
        return self.msd_every or self.sample_every

    @property
    def field_count(self) -> int:
        """Field snapshots per replica: sample steps of production that are multiples of fields_every."""
        fe, start = self.fields_every, self.production_start
        if not fe or start % self.sample_every:
            return 0
        return (start + self.production_steps) // fe - start // fe


@dataclass(frozen=True)
class Run:
    """[run]: where and how a sweep runs; none of it changes a result (``run.shard``/``keep`` say which
    part of the sweep a RESULTS_DIR holds and how much of it is kept)."""

    device: str
    max_batch: int
    output: str
    executor: str
    scheduler: str
    workers: int
    chunk: int
    shard: str
    keep: str
    concurrent: int
    processes: int | str  # "auto" or a count (resources.cpu_processes)


@dataclass(frozen=True)
class Analysis:
    """[analysis]: thresholds and settings of the labels (a change relabels from the kept series)."""

    deff_window: tuple[float, float]
    d_eff_threshold: float
    psi6_sem_threshold: float
    defect_threshold: float
    min_duration: float
    min_jumps: int
    min_state_fraction: float
    figure: bool


@dataclass(frozen=True)
class Sweep:
    """A validated grid.toml (:func:`resolve`): typed sections and the values derived from them.

    ``model`` is the :class:`ModelParams` of every batch; ``numerics`` the :class:`Numerics` with the
    fixed subdomain side, or with ``numerics.L = "auto"`` the smallest side the rule picks (a batch's
    own is :meth:`numerics_at`); ``L`` is the setting as given, ``force_unstable`` the escape past the
    stability bound.  ``raw`` is the resolved table of sections (what config.json stores, and what the
    config hash is taken of): read it, never change it (a changed sweep is :meth:`with_overrides`).
    """

    system: System
    model: ModelParams
    grid: Grid
    protocol: Protocol
    numerics: Numerics
    L: int | str
    force_unstable: bool
    run: Run
    analysis: Analysis
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_resolved(cls, cfg: dict) -> Sweep:
        sy, g, an = cfg["system"], cfg["grid"], cfg["analysis"]
        pts = None if g["points"] is None else tuple((float(d), float(pe)) for d, pe in g["points"])
        sizes = _sizes(cfg)
        auto = cfg["numerics"]["L"] == "auto"
        L0 = min(_L(cfg, d, pe) for n in sizes for d, pe in _points(cfg, n)) if auto else None
        return cls(
            system=System(tuple(sizes), sy["spacing"], sy["Lx"], sy["Ly"], sy["init_radius"], sy["jitter"]),
            model=_model(cfg),
            grid=Grid(
                None if g["d"] is None else tuple(g["d"]),
                None if g["Pe"] is None else tuple(g["Pe"]),
                pts,
                MappingProxyType({k: tuple(v) for k, v in g["Pe_for_n"].items()}),
                g["replicas"],
                g["seed"],
            ),
            protocol=Protocol(**cfg["protocol"]),
            numerics=_numerics(cfg, L0),
            L=cfg["numerics"]["L"],
            force_unstable=cfg["numerics"]["force_unstable"],
            run=Run(**cfg["run"]),
            analysis=Analysis(**{**an, "deff_window": tuple(an["deff_window"])}),
            raw=copy.deepcopy(cfg),
        )

    # -------------------------------------------------------------- derived
    @property
    def sizes(self) -> list[int]:
        """The n of N = n², in the order given."""
        return list(self.system.n)

    def points(self, n: int) -> list[tuple[float, float]]:
        """The (d, Pe) points of N = n², in grid order (d outer, Pe inner; or as listed in grid.points)."""
        g = self.grid
        return grid_points(g.points, g.d, g.Pe, g.Pe_for_n, n)

    def pe_axis(self, n: int) -> tuple[float, ...]:
        """The Pe axis of N = n² (``grid.Pe_for_n``, else ``grid.Pe``); ``ValueError`` for a sweep of
        explicit ``grid.points``, which has none."""
        g = self.grid
        if g.points is not None:
            raise ValueError("grid.points: this sweep has no Pe axis")
        return tuple(g.Pe_for_n.get(str(n), g.Pe))

    def box(self, n: int) -> tuple[int, int]:
        """(Lx, Ly) of the box of N = n² cells [δx]: system.Lx/Ly, or the paper's box of n rows of n cells."""
        sy = self.system
        return box_sides(sy.Lx, sy.Ly, sy.spacing, n)

    def L_at(self, d: float, Pe: float) -> int:
        """Subdomain side of the point (d, Pe): numerics.L, or ``subdomain_for`` when it is 'auto'."""
        return subdomain_for(self.model, d, Pe) if self.L == "auto" else int(self.L)

    def numerics_at(self, L: int) -> Numerics:
        """The Numerics of a batch with subdomain side L."""
        return replace(self.numerics, L=int(L))

    @property
    def shard(self) -> tuple[int, int] | None:
        """(i, k) of ``run.shard``, or None for the whole sweep."""
        if not self.run.shard:
            return None
        i, k = self.run.shard.split("/")
        return int(i), int(k)

    @property
    def thresholds(self) -> Thresholds:
        an = self.analysis
        return Thresholds(
            d_eff=an.d_eff_threshold,
            psi6_sem=an.psi6_sem_threshold,
            defects=an.defect_threshold,
            min_duration=an.min_duration,
            min_jumps=an.min_jumps,
            min_state_fraction=an.min_state_fraction,
        )

    # -------------------------------------------------------------- time in units of 1/D_r
    def drt(self, steps: float) -> float:
        """D_r t of ``steps`` time steps: steps · Δt · D_r (Δt = numerics.dt [δt], D_r = model.Dr [1/δt])."""
        return float(steps) * self.numerics.dt * self.model.Dr

    @property
    def production_drt(self) -> float:
        """D_r t of the production (the paper's 2 × 10⁷ steps of Δt = 0.5 at D_r = 10⁻⁴: 1000)."""
        return self.drt(self.protocol.production_steps)

    @property
    def samples_per_drt(self) -> float:
        """Samples of |Ψ6| and ⟨|ΔN_nn|⟩ per unit of D_r t (the paper's: 20)."""
        return 1.0 / self.drt(self.protocol.sample_every)

    @property
    def lag_times(self) -> np.ndarray:
        """The MSD's lag times [δt]: one per ``protocol.msd_stride`` steps of production."""
        every = self.protocol.msd_stride
        return np.arange(self.protocol.production_steps // every) * every * self.numerics.dt

    @property
    def deff_window_drt(self) -> tuple[float, float]:
        """The D̄_eff fit window in D_r t: ``analysis.deff_window`` as fractions of the longest lag
        (:func:`warp_pf.analysis.msd.d_eff`; the paper's D_r t ∈ [250, 750])."""
        tmax = float(self.lag_times[-1]) * self.model.Dr
        a, b = self.analysis.deff_window
        return a * tmax, b * tmax

    @property
    def min_duration_samples(self) -> int:
        """Method B's shortest kept excursion, ``analysis.min_duration``/D_r, in samples (the paper's: 100)."""
        dt = self.protocol.sample_every * self.numerics.dt
        return min_run_samples(self.analysis.min_duration, self.model.Dr, dt)

    @property
    def method_b_dwells(self) -> int:
        """The most dwells of ``analysis.min_duration``/D_r that one replica's production can hold."""
        return self.protocol.samples // max(self.min_duration_samples, 1)

    @property
    def method_b_reachable(self) -> bool:
        """Whether a replica can be intermittent at all: ``min_jumps`` jumps need ``min_jumps + 1`` dwells
        of at least ``min_duration``/D_r each (shorter ones are removed before the jumps are counted)."""
        return self.method_b_dwells >= self.analysis.min_jumps + 1

    @property
    def analysis_key(self) -> dict:
        """The [analysis] settings the labels depend on (the figure switch aside), with the version of the
        rules that compute them (:data:`ANALYSIS_RULES`): a batch table stored under other settings or
        older rules is relabelled from its kept series (:func:`warp_pf.tables.batch_rows`)."""
        key = {k: v for k, v in self.raw["analysis"].items() if k != "figure"}
        key["rules"] = ANALYSIS_RULES
        return key

    @property
    def simulation_key(self) -> dict:
        return simulation_key(self.raw)

    @property
    def physics_key(self) -> dict:
        return physics_key(self.raw)

    @cached_property
    def config_hash(self) -> str:
        """SHA-256 (16 hex digits) of what is simulated (:func:`config_hash`), computed once."""
        return config_hash(self.raw)

    def with_shard(self, shard: str) -> Sweep:
        """This sweep as shard ``"i/k"`` of itself (``""``: the whole sweep); nothing else changes, so
        nothing else is validated again (the planner asks for every shard of every count it tries)."""
        raw = copy.deepcopy(self.raw)
        raw["run"]["shard"] = parse_shard("run.shard", shard)
        return replace(self, run=replace(self.run, shard=raw["run"]["shard"]), raw=raw)

    def with_overrides(self, overrides: list[tuple[str, Any]]) -> Sweep:
        """This sweep with ``section.key = value`` overrides, validated again."""
        return reload(self.raw, overrides)
