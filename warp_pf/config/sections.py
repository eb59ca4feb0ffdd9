"""The typed sections of a sweep (frozen dataclasses of its resolved tables) and the values derived from
them that validation and the :class:`warp_pf.config.Sweep` share: a grid's points, a system's box, a
point's subdomain side, a batch's Numerics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ..geometry import paper_sides
from ..params import ModelParams, Numerics, subdomain_for
from .schema import MELT_PE, MELT_STEPS


def model_from(table: dict) -> ModelParams:
    """The ModelParams of a resolved [model] table (its own rules checked)."""
    return ModelParams(**table)


def numerics_from(table: dict, L: int | None = None) -> Numerics:
    """The Numerics of a resolved [numerics] table for a batch with subdomain side ``L`` (required when
    numerics.L is 'auto')."""
    nm = {k: v for k, v in table.items() if k != "force_unstable"}
    if L is not None:
        nm["L"] = int(L)
    elif nm["L"] == "auto":
        raise ValueError("numerics.L = 'auto': pass the batch's L")
    nm["area_range"] = tuple(nm["area_range"])
    return Numerics(**nm)


def subdomain_side(model: ModelParams, L: int | str, d: float, Pe: float) -> int:
    """Subdomain side of the point (d, Pe): the setting ``L``, or ``subdomain_for`` when it is 'auto'."""
    return subdomain_for(model, d, Pe) if L == "auto" else int(L)


def grid_points(points, d, Pe, Pe_for_n: Mapping, n: int) -> list[tuple[float, float]]:
    """The (d, Pe) points of N = n², in grid order (d outer, Pe inner; or as listed in grid.points)."""
    if points is not None:
        return [(float(dd), float(pe)) for dd, pe in points]
    return [(dd, pe) for dd in d for pe in Pe_for_n.get(str(n), Pe)]


def box_sides(Lx: int | None, Ly: int | None, spacing: float, n: int) -> tuple[int, int]:
    """(Lx, Ly) of the box of N = n² cells [δx]: those given, else the paper's box of n rows of n cells."""
    px, py = paper_sides(n, spacing)
    return (px if Lx is None else Lx, py if Ly is None else Ly)


@dataclass(frozen=True)
class System:
    """[system]: N = n² cells per replica for each n, in the paper's box (or Lx × Ly) [δx]."""

    n: tuple[int, ...]
    spacing: float
    Lx: int | None
    Ly: int | None
    init_radius: float
    jitter: float

    @classmethod
    def from_table(cls, sy: dict) -> System:
        n = sy["n"]
        return cls(
            tuple(n) if isinstance(n, list) else (n,),
            sy["spacing"],
            sy["Lx"],
            sy["Ly"],
            sy["init_radius"],
            sy["jitter"],
        )

    def box(self, n: int) -> tuple[int, int]:
        """(Lx, Ly) of the box of N = n² cells [δx]: Lx/Ly, or the paper's box of n rows of n cells."""
        return box_sides(self.Lx, self.Ly, self.spacing, n)


@dataclass(frozen=True)
class Grid:
    """[grid]: the (d, Pe) axes (or explicit points), replicas per point, base seed."""

    d: tuple[float, ...] | None
    Pe: tuple[float, ...] | None
    points: tuple[tuple[float, float], ...] | None
    Pe_for_n: Mapping[str, tuple[float, ...]]  # read-only
    replicas: int
    seed: int

    @classmethod
    def from_table(cls, g: dict) -> Grid:
        return cls(
            None if g["d"] is None else tuple(g["d"]),
            None if g["Pe"] is None else tuple(g["Pe"]),
            None if g["points"] is None else tuple((float(d), float(pe)) for d, pe in g["points"]),
            MappingProxyType({k: tuple(v) for k, v in g["Pe_for_n"].items()}),
            g["replicas"],
            g["seed"],
        )

    def points_of(self, n: int) -> list[tuple[float, float]]:
        """The (d, Pe) points of N = n², in grid order (d outer, Pe inner; or as listed in grid.points)."""
        return grid_points(self.points, self.d, self.Pe, self.Pe_for_n, n)


@dataclass(frozen=True)
class Protocol:
    """[protocol] [steps]: relaxation at Pe = 0, (a liquid start's melt at ``melt_Pe``,) motile equilibration at
    the point's Pe, sampled production."""

    relax_steps: int
    equilibrate_steps: int
    production_steps: int
    sample_every: int
    fields_every: int
    checkpoint_every: int
    msd_every: int
    msd_prefix: int = 0  # also the MSD of the first msd_prefix production steps (a long run read as a short one)
    start: str = "lattice"  # the initial condition: "lattice", or "liquid" (melted at melt_Pe, then quenched)
    melt_Pe: float = MELT_PE
    melt_steps: int = MELT_STEPS
    preset: str = "paper"  # the named protocol the values above were filled in from (config.presets)

    @property
    def melt(self) -> int:
        """Steps at ``melt_Pe`` between the relaxation and the equilibration (0 for the lattice start)."""
        return self.melt_steps if self.start == "liquid" else 0

    @property
    def phase_ends(self) -> tuple[int, ...]:
        """The last step of each phase before production: the relaxation at Pe = 0, the liquid start's melt at
        ``melt_Pe`` (left out for the lattice start), the equilibration at the point's Pe."""
        R, M, E = self.relax_steps, self.melt, self.equilibrate_steps
        return (R, R + M, R + M + E) if M else (R, R + E)

    def sizing_Pe(self, Pe: float) -> float:
        """The Pe a point's subdomain must hold (``numerics.L = "auto"``): its own, or the melt's if faster."""
        return max(Pe, self.melt_Pe) if self.start == "liquid" else Pe

    @property
    def total_steps(self) -> int:
        return self.relax_steps + self.melt + self.equilibrate_steps + self.production_steps

    @property
    def production_start(self) -> int:
        return self.relax_steps + self.melt + self.equilibrate_steps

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
    confirm_above_hours: float = 2.0  # a longer estimate needs --yes before the first step


@dataclass(frozen=True)
class Analysis:
    """[analysis]: thresholds and settings of the labels (a change relabels from the kept series)."""

    deff_window: tuple[float, float]
    d_eff_threshold: float
    psi6_sem_threshold: float
    defect_threshold: float
    min_duration: float
    min_jumps: int
    min_state_fraction: float | None  # None: the rule set's (warp_pf.analysis.rules.state_fraction)
    figure: bool
    rule_set: str
