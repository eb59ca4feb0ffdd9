"""The schema of a sweep's ``grid.toml``: every key with its type, default and range, and which keys a
RESULTS_DIR's identity covers (what is simulated, what only runs it).

The model's and the numerics' defaults and bounds are those of :class:`warp_pf.params.ModelParams` and
:class:`warp_pf.params.Numerics` (their rules hold for the API too).  The reference generated from this
schema is docs/configuration.md (:func:`warp_pf.describe.config_markdown`).
"""

from __future__ import annotations

from ..analysis.rules import DEFAULT_RULES, RULE_SETS
from ..geometry import BOX_SIDE
from ..params import (
    ADVECTIONS,
    D_RANGE,
    H_SUMS,
    INTEGRATORS,
    L_RANGE,
    LAPLACIANS,
    PE_RANGE,
    PRECISIONS,
    ModelParams,
    Numerics,
)
from .presets import DEFAULT_PRESET, PRESETS

#: the initial conditions of ``protocol.start``: the relaxed triangular lattice (the paper's; every point
#: reached by melting), or a liquid (the lattice melted at ``protocol.melt_Pe``, then quenched: reached by
#: freezing), so both sides of a first-order transition can be approached
STARTS = ("lattice", "liquid")

#: the liquid start's melt: Pe and steps (docs/choices.md, measured with scripts/melt_protocol.py)
MELT_PE, MELT_STEPS = 6.0, 40_000

# Limits checked before a grid is expanded (a typo in a step must not exhaust memory).
MAX_AXIS_VALUES = 10_000  # values of one grid axis


MAX_TASKS = 100_000  # (N, d, Pe, replica) tasks of one sweep


MAX_CONFIG_BYTES = 1 << 20  # a grid.toml is a few hundred bytes


#: version of the rules that turn kept series into the analysis columns; raised whenever a rule changes,
#: so that tables computed under the old ones are relabelled.  2: a replica's own method-A threshold is
#: scaled by √replicas, and replicas carry the stationarity columns (half means, ``stationary``).  3: two
#: rule sets (``analysis.rule_set``: the authors' scripts by default, ours), a label the run cannot decide
#: reads 'undecided' with ``why_undecided`` (the MSD's exponent over the fit window, the correlation times
#: |Ψ6| spans, method B's reach), and a replica's own method-A threshold is scaled by √n_ok.
ANALYSIS_RULES = 3

_MODEL, _NUMERICS = ModelParams(), Numerics()
_PAPER = PRESETS[DEFAULT_PRESET].protocol  # the paper's protocol: the defaults of its keys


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
        "d": ("axis", None, *D_RANGE),  # the API's range too (params.check_point)
        "Pe": ("axis", None, *PE_RANGE),
        "points": ("points", None, D_RANGE, PE_RANGE),
        "Pe_for_n": ("axis_table", {}, *PE_RANGE),
        "replicas": ("int", 3, 1, 100000),
        "seed": ("int", 0, 0, 2**31 - 1),
    },
    "protocol": {
        # a named protocol (presets.PRESETS) supplies the steps below and the thresholds it needs where a
        # grid.toml leaves them out; the defaults shown here are the paper's, the default preset
        "preset": ("choice", DEFAULT_PRESET, tuple(PRESETS), None),
        "relax_steps": ("int", _PAPER["relax_steps"], 0, 2**31 - 2),
        "equilibrate_steps": ("int", _PAPER["equilibrate_steps"], 0, 2**31 - 2),
        "production_steps": ("int", _PAPER["production_steps"], 1, 2**31 - 2),
        "sample_every": ("int", _PAPER["sample_every"], 1, 2**31 - 2),
        "fields_every": ("int", 0, 0, 2**31 - 2),
        "checkpoint_every": ("int", _PAPER["checkpoint_every"], 1, 2**31 - 2),
        "msd_every": ("int", 0, 0, 2**31 - 2),
        "msd_prefix": ("int", 0, 0, 2**31 - 2),
        # the initial condition (issue 35): the relaxed lattice, or a liquid made from it by running at
        # melt_Pe for melt_steps before the quench to the point's Pe (docs/choices.md: why these defaults)
        "start": ("choice", "lattice", STARTS, None),
        "melt_Pe": ("float", MELT_PE, 0.0, 1000.0),
        "melt_steps": ("int", MELT_STEPS, 1, 2**31 - 2),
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
        # a run estimated longer than this [hours of wall time] stops before its first step unless --yes
        "confirm_above_hours": ("float", 2.0, 0.0, None),
    },
    "analysis": {
        "deff_window": ("pair", [0.25, 0.75], 0.0, 1.0),
        "d_eff_threshold": ("float", 5e-4, 0.0, None),
        "psi6_sem_threshold": ("float", 5e-4, 0.0, None),
        "defect_threshold": ("float", 0.05, 0.0, 6.0),
        "min_duration": ("float", 5.0, 0.0, None),
        "min_jumps": ("int", 2, 1, 1 << 20),
        "min_state_fraction": ("float_or_none", None, 0.0, 0.5),  # None: the rule set's (authors' 0, ours 0.1)
        "rule_set": ("choice", DEFAULT_RULES, RULE_SETS, None),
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
    "run.confirm_above_hours",
    "analysis.figure",
    # a preset only fills in [protocol] and [analysis] values, which are stored and hashed as resolved
    "protocol.preset",
}


# keys that select which part of a sweep a RESULTS_DIR holds, or how much of it is kept: a resume must
# agree on them (physics_key), but shards of one sweep share one config hash, so the merge can tell
# they belong together
NOT_HASHED = {"run.shard", "run.keep"}


# sections whose values determine what is simulated; [analysis] only labels what was simulated, and a
# change there relabels a finished RESULTS_DIR from its kept series instead of recomputing it
SIMULATION_SECTIONS = ("system", "model", "grid", "protocol", "numerics")
