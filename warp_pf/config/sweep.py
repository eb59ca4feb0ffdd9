"""The typed sweep: a validated grid.toml (:func:`resolve`) as a frozen :class:`Sweep` of typed sections
with the values derived from them (boxes, subdomain sides, time in units of 1/D_r, thresholds), and the
keys and hash that say what a RESULTS_DIR holds.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from ..analysis.decide import Foresight, foresee
from ..analysis.phases import Thresholds, min_run_samples
from ..analysis.rules import RuleSet, max_jumps, rule_set, state_fraction
from ..params import ConfigError, ModelParams, Numerics
from .schema import ANALYSIS_RULES, NOT_HASHED, RUN_ONLY, SCHEMA, SIMULATION_SECTIONS
from .sections import Analysis, Grid, Protocol, Run, System, model_from, numerics_from, subdomain_side
from .validate import parse_shard, validated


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


def _with_melt(cfg: dict, key: dict) -> dict:
    """``key`` with a liquid start's melt (``protocol.melt_Pe``, ``melt_steps``) named even at its defaults, so
    that a later change of those defaults cannot give an old liquid-start RESULTS_DIR the new sweep's hash
    (the lattice start, the default, leaves the key as it was)."""
    pr = cfg.get("protocol", {})
    if pr.get("start") == "liquid":
        for k in ("melt_Pe", "melt_steps"):
            key.setdefault(f"protocol.{k}", pr.get(k, SCHEMA["protocol"][k][1]))
    return key


def simulation_key(cfg: dict) -> dict:
    """``section.key: value`` of what is simulated, defaults left out (but a liquid start's melt): what the
    config hash covers."""
    return _with_melt(cfg, _non_default(cfg, SIMULATION_SECTIONS))


def physics_key(cfg: dict) -> dict:
    """What a RESULTS_DIR must agree on to be resumed: the simulation (:data:`SIMULATION_SECTIONS`), the
    shard it holds and what it keeps (``run.shard``, ``run.keep``); keys at their default left out."""
    return _with_melt(cfg, _non_default(cfg, SIMULATION_SECTIONS, sorted(NOT_HASHED)))


def config_hash(cfg: dict) -> str:
    """SHA-256 (16 hex digits) of what is simulated, the same on every machine and for every shard of a
    sweep and every analysis setting (``run.shard``, ``run.keep`` and ``[analysis]`` are left out)."""
    text = json.dumps(simulation_key(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


#: the one time axis of every figure, movie frame and table time column: D_r t counted from the step motility is
#: switched on (the end of the Pe = 0 relaxation, as the SM's movies count), so the production of the paper's
#: protocol spans D_r t ∈ [50, 1050] and explore's [0.25, 1.75]; a lag (MSD, fit window) is a difference of
#: times and needs no origin
TIME_AXIS = "D_r t since motility on"
#: its column name in the tables (beside ``step``)
TIME_COLUMN = "Dr_t"


def motile_drt(step, cfg: dict):
    """D_r t since motility on (:data:`TIME_AXIS`) of absolute ``step`` (a number or an array) under a
    resolved config table (config.json, a trajectory's ``config``): (step − relax_steps) · Δt · D_r."""
    pr, nm, m = cfg.get("protocol", {}), cfg.get("numerics", {}), cfg.get("model", {})
    relax = pr.get("relax_steps", SCHEMA["protocol"]["relax_steps"][1])
    dt = nm.get("dt", SCHEMA["numerics"]["dt"][1])
    Dr = m.get("Dr", SCHEMA["model"]["Dr"][1])
    return (np.asarray(step, dtype=np.float64) - relax) * dt * Dr if np.ndim(step) else (float(step) - relax) * dt * Dr


def task_seed(base: int, n: int, d: float, Pe: float, replica: int) -> int:
    """A task's seed depends on its own coordinates only, never on batch packing."""
    ss = np.random.SeedSequence([base, n, int(round(d * 1e6)), int(round(Pe * 1e6)), replica])
    return int(ss.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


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
        an = cfg["analysis"]
        system, grid, model = System.from_table(cfg["system"]), Grid.from_table(cfg["grid"]), model_from(cfg["model"])
        L, protocol = cfg["numerics"]["L"], Protocol(**cfg["protocol"])
        L0 = (
            min(subdomain_side(model, L, d, protocol.sizing_Pe(pe)) for n in system.n for d, pe in grid.points_of(n))
            if L == "auto"
            else None
        )
        return cls(
            system=system,
            model=model,
            grid=grid,
            protocol=protocol,
            numerics=numerics_from(cfg["numerics"], L0),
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
        return self.grid.points_of(n)

    def pe_axis(self, n: int) -> tuple[float, ...]:
        """The Pe axis of N = n² (``grid.Pe_for_n``, else ``grid.Pe``); ``ValueError`` for a sweep of
        explicit ``grid.points``, which has none."""
        g = self.grid
        if g.points is not None:
            raise ValueError("grid.points: this sweep has no Pe axis")
        return tuple(g.Pe_for_n.get(str(n), g.Pe))

    def box(self, n: int) -> tuple[int, int]:
        """(Lx, Ly) of the box of N = n² cells [δx]: system.Lx/Ly, or the paper's box of n rows of n cells."""
        return self.system.box(n)

    def L_at(self, d: float, Pe: float) -> int:
        """Subdomain side of the point (d, Pe): numerics.L, or ``subdomain_for`` when it is 'auto' (for a liquid
        start at the faster of Pe and the melt's, ``Protocol.sizing_Pe``)."""
        return subdomain_side(self.model, self.L, d, self.protocol.sizing_Pe(Pe))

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
    def rules(self) -> RuleSet:
        """The rule set of ``analysis.rule_set`` (:mod:`warp_pf.analysis.rules`)."""
        return rule_set(self.analysis.rule_set)

    @property
    def thresholds(self) -> Thresholds:
        """The labels' thresholds; method B's state fraction is ``analysis.min_state_fraction`` where it is
        set, else the rule set's (the authors': none; ours: 0.1)."""
        an = self.analysis
        return Thresholds(
            d_eff=an.d_eff_threshold,
            psi6_sem=an.psi6_sem_threshold,
            defects=an.defect_threshold,
            min_duration=an.min_duration,
            min_jumps=an.min_jumps,
            min_state_fraction=state_fraction(self.rules, an.min_state_fraction),
        )

    # -------------------------------------------------------------- time in units of 1/D_r
    def drt(self, steps: float) -> float:
        """D_r t of ``steps`` time steps: steps · Δt · D_r (Δt = numerics.dt [δt], D_r = model.Dr [1/δt])."""
        return float(steps) * self.numerics.dt * self.model.Dr

    def motile_drt(self, step):
        """D_r t since motility on (:data:`TIME_AXIS`) of absolute ``step``."""
        return motile_drt(step, self.raw)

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
    def method_b_jumps(self) -> tuple[int, int]:
        """(the most jumps, the most with every dwell at least ``min_duration``/D_r long) one replica's
        smoothed defect signal can hold under the rule set (:func:`warp_pf.analysis.rules.max_jumps`: ours
        removes shorter dwells before counting; the authors' hold lets a short first or last one stand)."""
        dt = self.protocol.sample_every * self.numerics.dt
        return max_jumps(self.rules, self.protocol.samples, self.analysis.min_duration, self.model.Dr, dt)

    @property
    def method_b_reachable(self) -> bool:
        """Whether a replica can be intermittent at all: ``min_jumps`` jumps must fit in its smoothed
        signal (:attr:`method_b_jumps`; under ours they need ``min_jumps + 1`` dwells of ``min_duration``/D_r)."""
        return self.method_b_jumps[0] >= self.analysis.min_jumps

    @property
    def foresight(self) -> Foresight:
        """What a run of this config can decide, from the config alone (the dry run's lines,
        :func:`warp_pf.analysis.decide.foresee`): the fit window against 1/D_r, the correlation times |Ψ6|
        will likely span (τ_int ≈ 1/D_r), the jumps method B can hold."""
        jumps, full = self.method_b_jumps
        frames = (
            1 + int(round(self.analysis.min_duration / self.drt(self.protocol.sample_every)))
            if self.rules.debounce == "hold"
            else self.min_duration_samples
        )
        return foresee(
            self.deff_window_drt,
            self.production_drt,
            self.protocol.samples,
            self.grid.replicas,
            frames,
            jumps,
            full,
            self.analysis.min_jumps,
            self.analysis.rule_set,
        )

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


def resolve(raw: dict, overrides: list[tuple[str, Any]] = ()) -> Sweep:
    """Validate ``raw`` (+ overrides) against the schema and fill in defaults (``validate.validated``)."""
    return Sweep.from_resolved(validated(raw, overrides))


def reload(stored: dict, overrides: list[tuple[str, Any]] = ()) -> Sweep:
    """Validate a resolved config again (a RESULTS_DIR's ``config.json``), with overrides."""
    if not isinstance(stored, dict):
        raise ConfigError("config.json: expected a table of sections")
    raw = {
        sec: {k: v for k, v in keys.items() if v is not None} for sec, keys in stored.items() if isinstance(keys, dict)
    }
    return resolve(raw, overrides)
