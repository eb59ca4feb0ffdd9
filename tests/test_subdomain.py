"""Soft, fast cells need larger subdomains (issue 12): how the rule behaves, the room it leaves, a replica it saves."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from warp_pf import ModelParams, Numerics, Simulator
from warp_pf.params import subdomain_for

pytestmark = pytest.mark.slow  # long motile runs: the full suite, not the fast subset


def reach(phi: np.ndarray, level: float) -> float:
    """Largest Chebyshev distance from the subdomain centre of a site with |φ| > level [sites]."""
    L = phi.shape[-1]
    c = (L - 1) / 2
    yy, xx = np.mgrid[0:L, 0:L]
    return float(np.where(np.abs(phi) > level, np.maximum(np.abs(xx - c), np.abs(yy - c)), 0.0).max())


def test_the_subdomain_depends_on_d_pe_only_grows_with_it_and_scales_with_the_cell():
    m = ModelParams()
    # the stretch of a motile cell goes like γ v0 R / σ ∝ d·Pe: equal products, equal subdomains
    for s in (0.5, 2.4, 2.6, 5.9, 6.1, 12.0):
        assert len({subdomain_for(m, d, s / d) for d in (0.5, 1.0, 2.0, 4.0) if s / d <= 3.0}) == 1
    Ls = [subdomain_for(m, d, 3.0) for d in np.linspace(0.1, 4.0, 40)]
    assert Ls == sorted(Ls) and all(L % 2 == 1 for L in Ls)  # odd: the cell's centre on a site
    assert subdomain_for(m, 2.0, 0.0) == min(Ls)  # a passive cell needs the least
    # the margin scales with the cell: twice the radius, twice the side (minus the shared centre site)
    for d, pe in [(0.1, 3.0), (2.0, 2.8), (4.0, 3.0)]:
        assert subdomain_for(replace(m, R=24.0), d, pe) == 2 * subdomain_for(m, d, pe) - 1


@pytest.mark.parametrize(
    "d,pe,smaller",
    [
        (0.85, 2.94, True),  # d·Pe = 2.499, just below the first threshold: L = 41
        (2.0, 2.99, False),  # d·Pe = 5.98, just below the second: L = 51
    ],
)
def test_just_below_each_threshold_the_rules_subdomain_leaves_room(d, pe, smaller):
    """N = 16, one replica, 2000 steps of relaxation and 4000 with motility (≈ 8 s on one core).

    The reach of |φ| > border_tol must stay at least 5 sites (half the 10-site step between the
    rule's sizes) inside the outermost evolving ring at (L − 1)/2 − 2, and the border itself far
    below border_tol.  At the first threshold the next smaller side, 31, leaves ≈ 2 sites, so
    the check can fail.  A short run measures typical shapes, not the rare stretched cell that
    lost the d = 4, Pe = 3 replica after 21670 steps (the slow test below; the 61 beyond
    d·Pe = 6 is checked there): over 4e4 steps at N = 36 the room at (0.85, 2.94) shrinks to
    4 sites (docs/model.md §3), which this short check cannot see.
    """
    m = ModelParams()
    tol = Numerics().border_tol

    def margin(L):
        # force: the smaller side is below min_subdomain on purpose (the simulator refuses it otherwise)
        sim = Simulator.lattice([(d, pe)], n=4, seeds=[11], numerics=Numerics(L=L), device="cpu", force=True)
        sim.relax(2000)
        r = 0.0
        for _ in range(8):
            sim.advance(500, chunk=500)
            r = max(r, reach(sim.fields()[0], tol))
        assert sim.status[0] == "ok"
        return (L - 1) / 2 - 2 - r, float(sim.border_max[0])

    L = subdomain_for(m, d, pe)
    room, border = margin(L)
    assert room >= 5 and border < 0.1 * tol, (L, room, border)
    if smaller:
        assert margin(L - 10)[0] < 5


@pytest.mark.slow
def test_the_replica_lost_with_l41_at_d4_pe3_stays_in_its_auto_subdomain():
    """N = 36, d = 4, Pe = 3, seed 11: with L = 41 the cell stretches past the subdomain at
    step 21670 (border |φ| > 0.25); with subdomain_for's L = 61 the same replica keeps its
    outermost evolving ring below 0.01 over the same 24000 steps."""
    m = ModelParams()

    def run(L):
        sim = Simulator.lattice([(4.0, 3.0)], n=6, seeds=[11], numerics=Numerics(L=L), device="cpu")
        sim.relax(3000)
        for _ in range(7):
            sim.advance(3000, chunk=500)
            if sim.status[0] != "ok":
                break
        return sim

    lost = run(41)
    assert lost.status[0] == "left_subdomain" and 3000 < lost.fail_step[0] < 24000
    kept = run(subdomain_for(m, 4.0, 3.0))
    assert kept.L == 61 and kept.status[0] == "ok" and kept.step == 24000
    assert kept.border_max[0] < 0.01
