"""The sweep's ``grid.toml``: its schema (:mod:`.schema`), its validation (:mod:`.validate`), its typed
sections (:mod:`.sections`) and the typed, frozen :class:`Sweep` a validated file becomes (:mod:`.sweep`).

``resolve(load_toml(path), overrides)`` is the way in; docs/configuration.md documents the schema and
``ensembles/*.toml`` are commented examples.  Checks that depend on the machine (memory, disk, devices)
are in :mod:`warp_pf.resources`.
"""

from __future__ import annotations

from ..params import ConfigError
from .schema import (
    ANALYSIS_RULES,
    MAX_AXIS_VALUES,
    MAX_CONFIG_BYTES,
    MAX_TASKS,
    NOT_HASHED,
    RUN_ONLY,
    SCHEMA,
    SIMULATION_SECTIONS,
)
from .sections import Analysis, Grid, Protocol, Run, System, box_sides, grid_points
from .sweep import (
    TIME_AXIS,
    TIME_COLUMN,
    Sweep,
    config_hash,
    motile_drt,
    physics_key,
    reload,
    resolve,
    simulation_key,
    task_seed,
)
from .validate import expand_axis, expand_points, load_toml, parse_override, parse_shard

__all__ = [
    "ANALYSIS_RULES",
    "MAX_AXIS_VALUES",
    "MAX_CONFIG_BYTES",
    "MAX_TASKS",
    "NOT_HASHED",
    "RUN_ONLY",
    "SCHEMA",
    "SIMULATION_SECTIONS",
    "TIME_AXIS",
    "TIME_COLUMN",
    "Analysis",
    "ConfigError",
    "Grid",
    "Protocol",
    "Run",
    "Sweep",
    "System",
    "box_sides",
    "config_hash",
    "expand_axis",
    "expand_points",
    "grid_points",
    "load_toml",
    "motile_drt",
    "parse_override",
    "parse_shard",
    "physics_key",
    "reload",
    "resolve",
    "simulation_key",
    "task_seed",
]
