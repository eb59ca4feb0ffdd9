"""Model constants, numerical settings and their validation.

All quantities are in simulation units: lattice spacing δx = 1, time unit δt = 1
(docs/model.md §2).  The two control parameters of the phase diagram are the deformability
``d = ε/α`` and the Péclet number ``Pe = v0/(D_r R)``; the interface width
``ξ = sqrt(2K/α)`` is held fixed, so ``α = ε/d`` and ``K = α ξ²/2``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .errors import ConfigError  # noqa: F401  (params.ConfigError: the name every module imports)
from .layout import HELD_RINGS

# Column layout of the per-replica parameter table that the kernels read.
ALPHA, KAPPA, EPS, PHI0, LAMBDA, AREA0, INV_GAMMA, V0, DR, DT = range(10)
N_PARAMS = 10

LAPLACIANS = {"9pt": 9, "5pt": 5}
ADVECTIONS = {"upwind3": 3, "central": 2}
PRECISIONS = ("float32", "float64")
INTEGRATORS = ("euler", "area_implicit")
H_SUMS = ("float", "fixed")
L_RANGE = (9, 255)  # subdomain side [sites]
DT_MAX = 100.0  # [δt]; far past every stability bound, a typo guard


def check_range(name: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a real number with ``lo <= value <= hi`` (bounds optional)."""
    if isinstance(value, (str, bytes, bool)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} = {value!r}: expected a number")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} = {v!r}: must be finite")
    bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
    bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
    if bad_lo or bad_hi:
        raise range_error(name, f"{v:g}", lo, hi, lo_open=lo_open, hi_open=hi_open)


def range_error(name: str, shown: str, lo=None, hi=None, *, lo_open=False, hi_open=False) -> ConfigError:
    """The one message of a value outside its range, for the model's and numerics' checks
    (:func:`check_range`) and the schema's (:mod:`warp_pf.config.validate`):
    ``name = shown is out of range; allowed [lo, hi]``.  A missing bound is ±inf, bracketed open (an infinite
    value is refused as not finite: ``[0, inf)``)."""
    lb = "(" if lo_open or lo is None else "["
    rb = ")" if hi_open or hi is None else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return ConfigError(f"{name} = {shown} is out of range; allowed {lb}{lo_s}, {hi_s}{rb}")


def check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ConfigError(f"{name} = {value!r}: allowed values are {sorted(choices)}")


@dataclass(frozen=True)
class ModelParams:
    """Physical constants shared by all cells (docs/model.md §2).

    Parameters
    ----------
    eps : repulsion strength ε [energy / length²]
    phi0 : bulk value of φ inside a cell [-]
    R : target radius [δx]
    lam : area stiffness λ [energy]
    gamma : friction γ [energy·time / length²]
    Dr : rotational diffusion D_r [1/δt]
    xi : interface width ξ = sqrt(2K/α) [δx], held fixed across d
    """

    eps: float = 0.1
    phi0: float = 2.0
    R: float = 12.0
    lam: float = 6000.0
    gamma: float = 10.0
    Dr: float = 1e-4
    xi: float = 2.0

    def __post_init__(self):
        # the model's rules, for the API and grid.toml alike (the sweep's schema reads its defaults here)
        check_range("model.eps", self.eps, 0.0, None)
        if self.eps == 0:
            raise ConfigError("model.eps = 0 makes α = ε/d zero: no repulsion and no bulk stiffness; allowed > 0")
        check_range("model.phi0", self.phi0, 0.0, None, lo_open=True)
        check_range("model.R", self.R, 1.0, None)
        check_range("model.lam", self.lam, 0.0, None)
        if self.lam == 0:
            raise ConfigError(
                "model.lam = 0 removes the area constraint: cells shrink and every replica fails; "
                "allowed > 0 (the paper uses λ = 6000 ≥ 3000 K)"
            )
        check_range("model.gamma", self.gamma, 0.0, None, lo_open=True)
        check_range("model.Dr", self.Dr, 0.0, None)  # 0 freezes the angles: only at Pe = 0 (check_point)
        check_range("model.xi", self.xi, 0.0, None, lo_open=True)
        if self.xi < 1.0:
            raise ConfigError(
                f"model.xi = {self.xi:g}: an interface narrower than one lattice site is not resolved; allowed ≥ 1"
            )

    @property
    def area0(self) -> float:
        """π R² φ0²: the value of ∫φ² of a cell at its target area."""
        return math.pi * self.R**2 * self.phi0**2

    def alpha(self, d: float) -> float:
        """Bulk stiffness α = ε/d."""
        if self.eps == 0.0:
            raise ConfigError("model.eps = 0 leaves α = ε/d undefined")
        return self.eps / d

    def K(self, d: float) -> float:
        """Gradient stiffness K = α ξ²/2 (keeps ξ fixed)."""
        return self.alpha(d) * self.xi**2 / 2.0

    def v0(self, Pe: float) -> float:
        """Self-propulsion speed v0 = Pe · D_r · R [δx/δt]."""
        return Pe * self.Dr * self.R

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Numerics:
    """Discretisation choices (docs/model.md §4 defaults).

    Parameters
    ----------
    dt : time step Δt [δt]
    precision : "float32" (default) or "float64"
    laplacian : "9pt" isotropic stencil (default) or "5pt"
    advection : "upwind3" third-order upwind (default) or "central"
    L : side of each cell's square subdomain [sites]; the two outer rings stay 0
    recentre : re-centre a subdomain when the centre of mass drifts more than this [δx]
    border_tol : a cell is flagged when |φ| exceeds this on the outermost evolving ring (default φ0/8:
        the tanh tail may touch the border, the interface itself may not)
    area_range : a cell is flagged when ∫φ²/(πR²φ0²) leaves this interval (the initial disks of
        radius 7 start at 0.34; a healthy confluent cell stays within a few per cent of 1)
    integrator : "euler" (forward Euler, default) or "area_implicit" (forward Euler with the
        per-cell area term taken at the new time: removes the area-mode bound, two passes per step)
    h_sum : how h = Σφ² is accumulated: "float" (default: float atomics in the working precision;
        on CUDA their order is not fixed, so two GPU runs differ at round-off) or "fixed" (64-bit
        integer atomics on a fixed-point grid of 2⁻⁴⁰: the sum does not depend on the order in which
        cells add, so GPU runs are bitwise reproducible; see :mod:`warp_pf.kernels`)
    """

    dt: float = 0.5
    precision: str = "float32"
    laplacian: str = "9pt"
    advection: str = "upwind3"
    L: int = 41
    recentre: float = 2.0
    border_tol: float = 0.25
    area_range: tuple[float, float] = field(default=(0.2, 1.5))
    integrator: str = "euler"
    h_sum: str = "float"

    def __post_init__(self):
        check_range("numerics.dt", self.dt, 0.0, DT_MAX, lo_open=True)
        check_choice("numerics.precision", self.precision, PRECISIONS)
        check_choice("numerics.laplacian", self.laplacian, LAPLACIANS)
        check_choice("numerics.advection", self.advection, ADVECTIONS)
        check_choice("numerics.integrator", self.integrator, INTEGRATORS)
        check_choice("numerics.h_sum", self.h_sum, H_SUMS)
        check_range("numerics.L", self.L, *L_RANGE)
        if int(self.L) != self.L:
            raise ConfigError(f"numerics.L = {self.L!r}: must be an integer")
        check_range("numerics.recentre", self.recentre, 0.5, self.L / 4)
        check_range("numerics.border_tol", self.border_tol, 0.0, None, lo_open=True)
        if len(tuple(self.area_range)) != 2:
            raise ConfigError(f"numerics.area_range = {self.area_range!r}: expected (low, high)")
        lo, hi = self.area_range
        check_range("numerics.area_range[0]", lo, 0.0, 1.0)
        check_range("numerics.area_range[1]", hi, 1.0, None)

    @property
    def np_dtype(self):
        return np.float32 if self.precision == "float32" else np.float64

    def to_dict(self) -> dict:
        d = asdict(self)
        d["area_range"] = list(self.area_range)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Numerics:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"numerics: unknown keys {sorted(unknown)}; allowed {sorted(names)}")
        d = dict(d)
        if "area_range" in d:
            d["area_range"] = tuple(d["area_range"])
        return cls(**d)


@dataclass(frozen=True)
class StabilityReport:
    """Forward-Euler stability numbers of docs/model.md §4 for one (d, Δt).

    The local (site-wise) modes add: Δt/γ·(K λ_max + f''_max + 2ε h_max) must stay
    below 2; the per-cell area mode is a separate, rank-one mode that must too.
    """

    diffusion: float
    reaction: float
    interaction: float
    area: float
    area_implicit: bool = False

    @property
    def local(self) -> float:
        return self.diffusion + self.reaction + self.interaction

    @property
    def worst(self) -> float:
        return self.local if self.area_implicit else max(self.local, self.area)

    @property
    def stable(self) -> bool:
        return self.worst < 2.0


def stability(model: ModelParams, numerics: Numerics, d: float) -> StabilityReport:
    """Linear stability numbers of forward Euler for deformability ``d``.

    diffusion: Δt·K/γ·λ_max(−∇²), λ_max = 16/3 (9-point) or 8 (5-point);
    reaction: Δt·f''/γ with f'' = α φ0²/2, the double well's curvature at φ = 0 and φ0;
    interaction: Δt·2ε h_max/γ with h_max = 2 φ0² (two cells fully overlapping);
    area: Δt·8λ/(γ π R² φ0²), the stiff per-cell area mode of an isolated cell.
    """
    lam_max = 16.0 / 3.0 if numerics.laplacian == "9pt" else 8.0
    a, K = model.alpha(d), model.K(d)
    dt, g = numerics.dt, model.gamma
    return StabilityReport(
        diffusion=dt * K / g * lam_max,
        reaction=dt * a * model.phi0**2 / (2.0 * g),
        interaction=dt * 2.0 * model.eps * 2.0 * model.phi0**2 / g,
        area=dt * 8.0 * model.lam / (g * model.area0),
        area_implicit=numerics.integrator == "area_implicit",
    )


def check_stability(model: ModelParams, numerics: Numerics, d: float, *, force: bool = False) -> None:
    """Refuse a (d, Δt) past the forward-Euler bound unless ``force``."""
    rep = stability(model, numerics, d)
    if rep.stable or force:
        return
    parts = [
        f"local number {rep.local:.3g} (diffusion {rep.diffusion:.3g} + reaction {rep.reaction:.3g} + "
        f"interaction {rep.interaction:.3g})"
    ]
    if not rep.area_implicit:
        parts.append(f"area number {rep.area:.3g}")
    max_dt = numerics.dt * 2.0 / rep.worst
    hint = ""
    if not rep.area_implicit and rep.area >= 2.0 > rep.local:
        hint = " or numerics.integrator = 'area_implicit' (takes the area term implicitly),"
    raise ConfigError(
        f"numerics.dt = {numerics.dt:g} is past the forward-Euler stability bound at d = {d:g} "
        f"({', '.join(parts)}; each must be < 2). Use dt < {max_dt:.3g},{hint} or force=True "
        "(sweep: numerics.force_unstable = true) to run it anyway."
    )


#: the one allowed range of a point's deformability d = ε/α and Péclet number Pe, closed at both ends: the API
#: (:func:`check_point`) and a sweep's grid (:mod:`warp_pf.config.schema`) refuse with the same bounds and words
#: (d = 0 is an infinitely stiff cell, α = ε/d; past 100 and 1000 no cell of the model stays whole)
D_RANGE = (1e-6, 100.0)
PE_RANGE = (0.0, 1000.0)


def check_point(d: float, Pe: float, model: ModelParams | None = None) -> None:
    """A replica's (d, Pe) inside :data:`D_RANGE` and :data:`PE_RANGE`, and with ``model`` a defined speed
    v0 = Pe·D_r·R."""
    check_range("d", d, *D_RANGE)
    check_range("Pe", Pe, *PE_RANGE)
    if model is not None and model.Dr == 0 and Pe != 0:
        raise ConfigError(
            "model.Dr = 0 leaves Pe = v0/(D_r R) undefined (every v0 would be 0); allowed > 0 "
            "(D_r = 0, frozen angles, only at Pe = 0, with Simulator.set_speeds for the speeds)"
        )


def check_cells(model: ModelParams, numerics: Numerics) -> None:
    """The health checks must be able to fire: the border tolerance below the bulk φ0."""
    if numerics.border_tol >= model.phi0:
        raise ConfigError(
            f"numerics.border_tol = {numerics.border_tol:g} is not below model.phi0 = {model.phi0:g}: "
            "the subdomain-edge check could never fire"
        )


def min_subdomain(model: ModelParams, recentre: float) -> int:
    """Smallest L whose last evolving ring lies at least R + ξ + recentre from the centre.

    A cell of radius R has its tanh interface ~ξ wide; its centre may drift ``recentre``
    before the subdomain follows it; the outer ``HELD_RINGS`` rings are held at 0, so the last
    evolving ring is at (L − 1)/2 − HELD_RINGS.  (At the defaults this is 37: an isolated cell
    stays healthy at L = 35 with |φ| = 0.22 on the ring, fails at L = 33.)
    """
    return 2 * math.ceil(model.R + model.xi + recentre + HELD_RINGS) + 1


def check_subdomain(
    model: ModelParams, numerics: Numerics, *, force: bool = False, name: str = "numerics.L", where: str = ""
) -> None:
    """Refuse a subdomain side that cannot hold a cell (see :func:`min_subdomain`) unless ``force``
    (studies of where a too small subdomain fails); ``name``/``where`` word the message for a sweep."""
    L, need = numerics.L, min_subdomain(model, numerics.recentre)
    if L < need and not force:
        raise ConfigError(
            f"{where}{name} = {L} cannot hold a cell of radius model.R = {model.R:g}: its last evolving ring "
            f"is {(L - 1) / 2 - HELD_RINGS:g} sites from the centre, a cell needs R + ξ + numerics.recentre = "
            f"{model.R + model.xi + numerics.recentre:g}; use L ≥ {need}"
        )


def check_initial_radius(
    model: ModelParams, numerics: Numerics, init_radius: float, *, name: str = "numerics.L", where: str = ""
) -> None:
    """The initial disks (radius ``init_radius`` [δx]) must fit their subdomain and start inside
    ``numerics.area_range``, or every cell would be flagged at once."""
    start = (init_radius / model.R) ** 2
    lo, hi = numerics.area_range
    if not lo < start < hi:
        raise ConfigError(
            f"system.init_radius = {init_radius:g}: the initial area ratio (r/R)² = {start:.3g} "
            f"is outside numerics.area_range = [{lo:g}, {hi:g}], so every cell would be flagged at once"
        )
    L = numerics.L
    if init_radius + 2 >= L / 2 - HELD_RINGS:
        raise ConfigError(
            f"{where}system.init_radius = {init_radius:g} does not fit {name} = {L} "
            f"(needs init_radius < L/2 − 4 = {L / 2 - 4:g})"
        )


def param_table(model: ModelParams, numerics: Numerics, d: np.ndarray, Pe: np.ndarray) -> np.ndarray:
    """Per-replica parameter table (B, N_PARAMS) in the column layout of the kernels."""
    d = np.asarray(d, dtype=np.float64)
    Pe = np.asarray(Pe, dtype=np.float64)
    t = np.zeros((d.size, N_PARAMS), dtype=np.float64)
    t[:, ALPHA] = model.eps / d
    t[:, KAPPA] = model.eps / d * model.xi**2 / 2.0
    t[:, EPS] = model.eps
    t[:, PHI0] = model.phi0
    t[:, LAMBDA] = model.lam
    t[:, AREA0] = model.area0
    t[:, INV_GAMMA] = 1.0 / model.gamma
    t[:, V0] = Pe * model.Dr * model.R
    t[:, DR] = model.Dr
    t[:, DT] = numerics.dt
    return t


# Subdomain sides chosen by :func:`subdomain_for` ("numerics.L = 'auto'"), smallest first.
AUTO_L = (41, 51, 61)


def subdomain_for(model: ModelParams, d: float, Pe: float) -> int:
    """Subdomain side L [sites] that holds a cell at (d, Pe) ("numerics.L = 'auto'").

    A motile cell is stretched by its own friction force against its line tension:
    the stretch grows like γ v0 R / σ with σ ∝ α = ε/d and v0 = Pe D_r R, i.e. like
    the product d·Pe at the paper's other constants.  Stiff or slow cells (the
    paper's L = 41, results unchanged) up to d·Pe < 2.5; 51 up to 6; 61 beyond.
    The thresholds are scaled by the model's R/12 so other cell sizes keep their margin.
    """
    check_point(d, Pe)
    s = d * Pe
    scale = model.R / 12.0
    for L, limit in zip(AUTO_L, (2.5, 6.0, math.inf), strict=True):
        if s < limit:
            return int(2 * math.ceil(scale * (L - 1) / 2) + 1)
    raise AssertionError("unreachable")
