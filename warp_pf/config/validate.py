"""Validation of a sweep's ``grid.toml``: loading, overrides, the schema's types and ranges, and the
cross-checks between keys.

Every key is checked before any compute and before anything is written: unknown
keys, wrong types, out-of-range values, settings past the stability bound, grids
too large to expand, subdomains that cannot hold a cell and parameters that make
the model degenerate are refused with a message that names the key, the value and
what is allowed (in the one vocabulary of :func:`warp_pf.params.range_error`).  Checks that depend on
the machine (memory, disk, devices) are in :mod:`warp_pf.resources`.
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

from ..params import (
    L_RANGE,
    ConfigError,
    check_cells,
    check_initial_radius,
    check_point,
    check_stability,
    check_subdomain,
    range_error,
)
from ..paths import MAX_NESTING, nesting_depth
from .presets import apply_preset
from .schema import MAX_AXIS_VALUES, MAX_CONFIG_BYTES, MAX_TASKS, SCHEMA
from .sections import Grid, Protocol, System, model_from, numerics_from, subdomain_side

_SHARD = re.compile(r"^(\d{1,6})/(\d{1,6})$")

_DEVICE = re.compile(r"^(auto|cpu|cuda(:\d{1,3})?)$")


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
        raise range_error(key, repr(v), lo, hi)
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
            raise range_error(key, repr(x), lo, hi)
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
    if kind == "float_or_none":
        return None if v is None else _num(key, v, "float", lo, hi)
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
    except RecursionError:  # the parser recurses per level: refused before Python's limit is a traceback
        val = None
    if val is None or k.count(".") >= MAX_NESTING or nesting_depth(val) > MAX_NESTING:
        raise ConfigError(f"--set {s[:60]!r}{'…' if len(s) > 60 else ''}: nested deeper than {MAX_NESTING} levels")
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
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: TOML syntax error: {e}") from None
    except RecursionError:  # the parser recurses per level of arrays and inline tables
        doc = None
    if doc is None or nesting_depth(doc) > MAX_NESTING:
        raise ConfigError(f"{p}: arrays or tables nested deeper than {MAX_NESTING} levels")
    return doc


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


def validated(raw: dict, overrides: list[tuple[str, Any]] = ()) -> dict:
    """``raw`` (+ overrides) checked against the schema, every default filled in, and cross-checked: the
    resolved table of sections a :class:`warp_pf.config.Sweep` is made of (``ConfigError`` if refused)."""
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
    apply_preset(cfg, raw)  # the named protocol's steps and thresholds where none are given
    model_from(cfg["model"])  # the model's own rules (ModelParams)
    # and the numerics' (per L below)
    numerics_from(cfg["numerics"], L_RANGE[1] if cfg["numerics"]["L"] == "auto" else None)
    _check_grid(cfg)
    _cross_checks(cfg)
    return cfg


def _check_grid(cfg: dict) -> None:
    g = cfg["grid"]
    sizes, grid = System.from_table(cfg["system"]).n, Grid.from_table(g)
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
    tasks = sum(len(grid.points_of(n)) for n in sizes) * g["replicas"]
    if tasks > MAX_TASKS:
        raise ConfigError(
            f"grid: {tasks} tasks (points × replicas × N) is more than one sweep can plan (at most {MAX_TASKS}); "
            "split it into several sweeps"
        )


def _check_model(cfg: dict) -> None:
    """Every point's (d, Pe) under this model.  A sweep needs D_r > 0 even at Pe = 0: its analysis
    counts time in units of 1/D_r (the D_eff window, method B's smoothing)."""
    model = model_from(cfg["model"])
    if model.Dr == 0:
        raise ConfigError("model.Dr = 0 leaves Pe = v0/(D_r R) undefined (every v0 would be 0); allowed > 0")
    system, grid = System.from_table(cfg["system"]), Grid.from_table(cfg["grid"])
    for n in system.n:
        for d, pe in grid.points_of(n):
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
    _check_start(pr)
    protocol = Protocol(**pr)
    total = protocol.total_steps
    if total > 2**31 - 2:
        raise ConfigError(f"protocol: {total} steps in all exceed the step counter (2^31 - 2)")
    if pr["production_steps"] // pr["sample_every"] < 8:
        raise ConfigError("protocol: production_steps / sample_every must give at least 8 samples for the MSD fit")
    if pr["fields_every"]:
        if pr["fields_every"] % pr["sample_every"]:
            raise ConfigError("protocol.fields_every must be a multiple of protocol.sample_every (or 0)")
        start = protocol.production_start
        if start % pr["sample_every"]:
            melt = " + melt_steps" if protocol.melt else ""
            raise ConfigError(
                f"protocol.fields_every > 0 needs relax_steps{melt} + equilibrate_steps to be a multiple of "
                "sample_every (snapshots are taken at sample steps that are multiples of fields_every)"
            )
        if protocol.field_count == 0:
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
    model = model_from(cfg["model"])
    sy = cfg["system"]
    system, grid, L_setting = System.from_table(sy), Grid.from_table(cfg["grid"]), cfg["numerics"]["L"]
    auto = L_setting == "auto"
    for n in system.n:
        Lx, Ly = system.box(n)
        for L, (d, pe) in _subdomains(model, L_setting, grid.points_of(n), protocol).items():
            where = f"numerics.L = 'auto' gives L = {L} at (d, Pe) = ({d:g}, {pe:g}); " if auto else ""
            name = "L" if auto else "numerics.L"
            if Lx < L or Ly < L:
                raise ConfigError(
                    f"{where}the box {Lx}×{Ly} for n = {n} is smaller than {name} = {L}: a cell would overlap "
                    f"itself; use a larger n{' or set numerics.L' if auto else ' or a smaller subdomain'}"
                )
            nm = numerics_from(cfg["numerics"], L)  # recentre ≤ L/4 and the rest of Numerics' own checks
            check_cells(model, nm)
            check_subdomain(model, nm, name=name, where=where)
            check_initial_radius(model, nm, sy["init_radius"], name=name, where=where)
    checked: set[float] = set()
    for n in system.n:
        for d, pe in grid.points_of(n):
            if d not in checked:
                checked.add(d)
                nm = numerics_from(cfg["numerics"], subdomain_side(model, L_setting, d, protocol.sizing_Pe(pe)))
                check_stability(model, nm, d, force=cfg["numerics"]["force_unstable"])


def _subdomains(model, L_setting, points, protocol: Protocol) -> dict[int, tuple[float, float]]:
    """The distinct subdomain sides of the points (of one N), each with the first point that uses it (a
    liquid start's sized for the faster of its Pe and the melt's)."""
    out: dict[int, tuple[float, float]] = {}
    for d, pe in points:
        out.setdefault(subdomain_side(model, L_setting, d, protocol.sizing_Pe(pe)), (d, pe))
    return out


def _check_start(pr: dict) -> None:
    """The melt keys belong to the liquid start: set with the lattice start they would change the config hash
    and nothing else, so they are refused there."""
    if pr["start"] == "liquid":
        return
    given = [k for k in ("melt_Pe", "melt_steps") if pr[k] != SCHEMA["protocol"][k][1]]
    if given:
        names = " and ".join(f"protocol.{k} = {pr[k]!r}" for k in given)
        raise ConfigError(
            f"{names}: the melt is the liquid start's; allowed only with protocol.start = 'liquid' "
            f"(protocol.start = {pr['start']!r})"
        )
