"""Cross-checks of the hexatic toolkit against freud (``freud-analysis``, a test extra; skipped where absent).

On the same constructed configurations (a harmonic crystal, a random sequential addition, a dislocation gas):
per-cell ψ6 against ``freud.order.Hexatic`` on freud's Voronoi neighbours, and g6(r) against
``freud.density.CorrelationFunction``, to freud's float32 precision (1e-5; measured ≈ 8e-6 for ψ6 and
≈ 1e-15 for g6, whose values freud takes as given).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import hexatic_configs as HC
from warp_pf.analysis.hexatic import Correlations
from warp_pf.analysis.neighbors import BondOrder

freud = pytest.importorskip("freud")

A = 16.0


def _configs():
    rng = np.random.default_rng(0)
    yield "harmonic crystal", HC.harmonic_crystal(20, 0.2 * A, rng)[:2]
    yield "random sequential addition", HC.random_sequential_addition(20, 0.7 * A, rng)
    q, box, _, _ = HC.dislocation_gas(30, 8, 3 * A, rng)
    yield "dislocation gas", (q, box)


def _freud_system(p, box):
    L = np.asarray(box, float)
    pts = np.zeros((len(p), 3), np.float32)
    pts[:, :2] = np.mod(p, L) - L / 2  # freud's box is centred on the origin
    return freud.box.Box.from_box([L[0], L[1]]), pts


@pytest.mark.parametrize("name,config", list(_configs()))
def test_psi6_and_g6_agree_with_freud(name, config):
    p, box = config
    fbox, pts = _freud_system(p, box)
    # both on freud's float32 coordinates
    p = np.mod(pts[:, :2].astype(np.float64) + np.asarray(box) / 2, box)
    vor = freud.locality.Voronoi()
    vor.compute((fbox, pts))
    hexo = freud.order.Hexatic(k=6)
    hexo.compute((fbox, pts), neighbors=vor.nlist)
    bo = BondOrder(box, workers=1).compute(p[None])
    # the periodic Delaunay neighbours are the Voronoi ones: ψ6,j = (1/N_nn) Σ_k e^{6iθ_jk} over the same k
    assert np.abs(hexo.particle_order - bo.psi6_local[0]).max() < 1e-5, name
    # g6(r) = Σ Re ψ6,j ψ6,k* / pairs over the same bins (freud requires r_max < L/2)
    r_max, bins = 0.999 * min(box) / 2, 40
    cf = freud.density.CorrelationFunction(bins=bins, r_max=r_max)
    cf.compute((fbox, pts), values=bo.psi6_local[0])
    cor = Correlations(box, dr=r_max / bins, r_max=r_max, translational=False).compute(p, bo.psi6_local[0])
    full = np.isfinite(cor.g6)
    assert full.sum() > 30
    # the same ordered pairs per bin, but for one pair (±2 ordered) that freud's float32 distance puts across
    # an edge it sits on to 1e-6 (a lattice's shells can); g6 then agrees wherever the pairs are the same
    dn = cf.bin_counts[full] - cor.pair_counts[full]
    assert np.all(np.abs(dn) <= 2) and np.mean(dn == 0) > 0.8
    same = full & (cf.bin_counts == cor.pair_counts)
    assert np.abs(cf.correlation.real[same] - cor.g6[same]).max() < 1e-5
    assert np.abs(cf.correlation.imag[full]).max() < 1e-5  # Σ over ordered pairs: g6 is real
