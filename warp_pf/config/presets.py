"""Named protocols (``protocol.preset``): one key chooses how long a sweep runs and what it can decide.

* ``paper`` (the default, every ensemble of the paper): the SM's protocol — 10⁴ steps of Pe = 0
  relaxation, 10⁶ of motile equilibration, 2·10⁷ of production (D_r t = 1000 at Δt = 0.5,
  D_r = 10⁻⁴), a sample every 1000 steps (2·10⁴ samples) — and the paper's thresholds
  (D̄_eff > 5·10⁻⁴, SE(|Ψ6|) > 5·10⁻⁴).
* ``explore``: a first look at a grid of one's own in minutes on a laptop — 5000 + 5000 steps
  before a production of 3·10⁴ (D_r t = 1.5), a sample every 250 steps (120 samples).  Its
  thresholds follow from it: the SE(|Ψ6|) threshold scales as 1/√(pooled samples) from the
  paper's (:func:`psi6_sem_threshold`), the D̄_eff threshold is the one measured for its fit
  window (:data:`EXPLORE_D_EFF`).

A preset only supplies the values of the keys a grid.toml leaves out: any [protocol] or [analysis]
key given explicitly wins, and the resolved values are what config.json stores and the config hash
covers (the preset's name itself changes nothing that is simulated, so it is not hashed).
:func:`thresholds_lines` says, for the plan, which thresholds a run labels with and where they come from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: the paper's pooled samples of |Ψ6| per point: 3 replicas × 2·10⁴ samples (SM); its SE threshold 5·10⁻⁴
#: is meant for that many
PAPER_POOLED_SAMPLES = 3 * 20_000
PAPER_PSI6_SEM = 5e-4
PAPER_D_EFF = 5e-4

#: explore's D̄_eff threshold.  Its fit window (D_r t ≈ 0.37–1.1 of lag, ensembles/demo.toml) lies before a
#: caged cell's MSD levels off: the demo's solid (d = 0.1, Pe = 1) shows an apparent D̄_eff ≈ 1·10⁻³ there,
#: its liquid (2.0, 3.0) ≈ 1·10⁻².  The paper's 5·10⁻⁴ is for D_r t ∈ [250, 750], long after the plateau,
#: and would call that solid liquid; 2·10⁻³ sits between the two (a measured value, not a law: a run with
#: another fit window needs its own, which the plan says).
EXPLORE_D_EFF = 2e-3
#: the fit window explore's D̄_eff threshold was measured for, in D_r t of lag (at the paper's Δt and D_r)
EXPLORE_WINDOW_DRT = (0.372, 1.116)


@dataclass(frozen=True)
class Preset:
    """A named protocol: the [protocol] values it gives keys left out, the D̄_eff threshold meant for it
    (None: the paper's), whether its SE(|Ψ6|) threshold is scaled to its samples, and what it is for."""

    name: str
    protocol: dict[str, int] = field(default_factory=dict)
    d_eff_threshold: float | None = None
    scale_psi6_sem: bool = False
    purpose: str = ""


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        "paper",
        dict(
            relax_steps=10_000,
            equilibrate_steps=1_000_000,
            production_steps=20_000_000,
            sample_every=1000,
            checkpoint_every=100_000,
        ),
        purpose="the SM's protocol and thresholds (D_r t = 1000 of production, 2e4 samples a replica)",
    ),
    "explore": Preset(
        "explore",
        dict(
            relax_steps=5000,
            equilibrate_steps=5000,
            production_steps=30_000,
            sample_every=250,
            checkpoint_every=10_000,
        ),
        d_eff_threshold=EXPLORE_D_EFF,
        scale_psi6_sem=True,
        purpose="a first look: solid or liquid in minutes on a CPU (D_r t = 1.5 of production, 120 samples)",
    ),
}

DEFAULT_PRESET = "paper"


def preset_words(protocol) -> str:
    """How the plan names a run's preset (``protocol``: a :class:`warp_pf.config.sections.Protocol`): with
    what it is for where the run keeps its steps, and the keys the grid.toml set instead where it does not
    (its purpose would then quote another production's D_r t and samples)."""
    preset = PRESETS[protocol.preset]
    own = [k for k, v in preset.protocol.items() if getattr(protocol, k) != v]
    if own:
        return f"{preset.name} (protocol.preset), with {', '.join(own)} of its own"
    return f"{preset.name} (protocol.preset: {preset.purpose})"


def psi6_sem_threshold(replicas: int, samples: int) -> float:
    """The SE(|Ψ6|) threshold for a point of ``replicas`` × ``samples`` pooled samples: the paper's 5·10⁻⁴
    × √(6·10⁴ / pooled), two significant digits, rounded up.  SE = std/√(samples)
    (:func:`warp_pf.analysis.phases.pool_psi6`), so the same fluctuations of |Ψ6| give a √ larger SE in
    a shorter run, and the paper's threshold would call every short liquid run SL."""
    pooled = max(int(replicas) * int(samples), 1)
    t = PAPER_PSI6_SEM * math.sqrt(PAPER_POOLED_SAMPLES / pooled)
    digits = 1 - math.floor(math.log10(t))
    return math.ceil(t * 10**digits) / 10**digits


def apply_preset(cfg: dict, given: dict) -> None:
    """Fill the keys of ``cfg`` (a table of sections, the schema's defaults filled in) that ``given`` (the
    grid.toml as written, overrides applied) leaves out with ``cfg``'s preset's values: its [protocol]
    steps, then its [analysis] thresholds (the SE threshold from the resolved samples and replicas)."""
    preset = PRESETS[cfg["protocol"]["preset"]]
    have_p, have_a = given.get("protocol", {}), given.get("analysis", {})
    for k, v in preset.protocol.items():
        if k not in have_p:
            cfg["protocol"][k] = v
    if preset.d_eff_threshold is not None and "d_eff_threshold" not in have_a:
        cfg["analysis"]["d_eff_threshold"] = preset.d_eff_threshold
    if preset.scale_psi6_sem and "psi6_sem_threshold" not in have_a:
        pr = cfg["protocol"]
        samples = pr["production_steps"] // max(pr["sample_every"], 1)
        cfg["analysis"]["psi6_sem_threshold"] = psi6_sem_threshold(cfg["grid"]["replicas"], samples)


def thresholds_lines(sweep) -> list[str]:
    """The plan's account of the label thresholds of ``sweep`` (a :class:`warp_pf.config.Sweep`): their values
    and where they come from (the paper's, a preset's derivation, or the grid.toml), and where the paper's
    are used outside what they are meant for (its fit window D_r t ∈ [250, 750], its 6·10⁴ pooled samples).
    What the run can decide with them is :attr:`Sweep.foresight` (the fit window, the samples, method B's
    dwells)."""
    an, pr = sweep.analysis, sweep.protocol
    preset = PRESETS[pr.preset]
    a, b = sweep.deff_window_drt
    pooled = sweep.grid.replicas * pr.samples
    if an.d_eff_threshold == PAPER_D_EFF:
        de = "the paper's"
    elif an.d_eff_threshold == preset.d_eff_threshold:
        lo, hi = EXPLORE_WINDOW_DRT
        de = f"{preset.name}'s, measured for a fit window D_r t ∈ [{lo:.3g}, {hi:.3g}]"
    else:
        de = "set in the grid.toml"
    derived = psi6_sem_threshold(sweep.grid.replicas, pr.samples)
    if an.psi6_sem_threshold == PAPER_PSI6_SEM:
        se = f"the paper's, for {PAPER_POOLED_SAMPLES} pooled samples"
    elif preset.scale_psi6_sem and an.psi6_sem_threshold == derived:
        se = f"{PAPER_PSI6_SEM:g} × √({PAPER_POOLED_SAMPLES} / {pooled} pooled samples), rounded up"
    else:
        se = "set in the grid.toml"
    out = [f"thresholds: D̄_eff > {an.d_eff_threshold:g} ({de}); SE(|Ψ6|) > {an.psi6_sem_threshold:g} ({se})"]
    if an.d_eff_threshold == PAPER_D_EFF and a < 250 * (1 - 1e-9):
        out.append(
            f"the paper's D̄_eff threshold is meant for a fit window D_r t ∈ [250, 750]; this run's, [{a:.3g}, "
            f"{b:.3g}], may lie before a caged cell's MSD levels off (a solid can read liquid; protocol.preset = "
            "'explore' gives a short run a threshold of its own)"
        )
    elif an.d_eff_threshold == EXPLORE_D_EFF and not all(
        math.isclose(x, y, rel_tol=0.05) for x, y in zip((a, b), EXPLORE_WINDOW_DRT, strict=True)
    ):
        out.append(
            f"D̄_eff > {an.d_eff_threshold:g} was measured for explore's fit window; this run's is [{a:.3g}, {b:.3g}] "
            "(check the threshold against a known solid)"
        )
    if an.psi6_sem_threshold == PAPER_PSI6_SEM and pooled < PAPER_POOLED_SAMPLES / 2:
        out.append(
            f"the paper's SE(|Ψ6|) threshold with {pooled} pooled samples: the same fluctuations give a "
            f"√({PAPER_POOLED_SAMPLES}/{pooled}) = {math.sqrt(PAPER_POOLED_SAMPLES / pooled):.2g} times larger SE, "
            "so liquids read SL (protocol.preset = 'explore' scales it)"
        )
    return out
