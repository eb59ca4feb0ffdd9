"""Soft, fast cells need larger subdomains (issue 12): the rule, and a replica it saves."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from warp_pf import ModelParams, Numerics, Simulator
from warp_pf.params import subdomain_for


def test_stiff_or_slow_cells_keep_the_papers_subdomain_and_soft_fast_ones_get_more():
    m = ModelParams()
    for d, pe in [(0.1, 3.0), (0.5, 3.0), (1.0, 2.0), (4.0, 0.6), (2.0, 0.0)]:
        assert subdomain_for(m, d, pe) == 41
    assert subdomain_for(m, 1.5, 2.2) == 51 and subdomain_for(m, 2.0, 2.8) == 51
    assert subdomain_for(m, 3.0, 2.6) == 61 and subdomain_for(m, 4.0, 3.0) == 61
    Ls = [subdomain_for(m, d, 3.0) for d in np.linspace(0.1, 4.0, 40)]
    assert Ls == sorted(Ls) and all(L % 2 == 1 for L in Ls)
    # the margin scales with the cell: twice the radius, twice the side (minus the shared centre site)
    assert subdomain_for(replace(m, R=24.0), 0.1, 3.0) == 81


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
