"""The structural phase rule on configurations with known answers (docs/hexatic.md §3, §7).

Each configuration is built so its label is known, and each test asserts the label and the exponent it
rests on within its bootstrap error bar: a perfect lattice and independent Gaussian displacements (solid,
flat C_G), harmonic phonons (solid; η_G as the exact mode sum gives it, growing with the amplitude past 1/3
with bound dislocation pairs only), liquids (Gaussian σ = 0.5 a; random sequential addition: ξ6 below a
spacing, from the fine bins or as a bound), a gas of free dislocations (hexatic: algebraic g6 with
η6 ≈ 9 n_d b²/π, a decaying C_G, free dislocations), a solid–liquid slab (coexistence), bicrystals at 15° and
30° (polycrystal) and a bound dislocation dipole (solid, Burgers vectors ±a1).  N ≤ 1600, a few seconds each.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import hexatic_configs as HC
from warp_pf.analysis.dislocations import Dislocations, periodic_triangles
from warp_pf.analysis.hexatic import ETA6_MAX, ETAG_MAX, DecayFit, DefectClusters, fit_decay
from warp_pf.analysis.hexatic_phase import (
    DecayEstimate,
    Estimate,
    StructuralPhase,
    decay_estimate,
    frame_blocks,
    integrated_time,
    short_range_xi,
    structural_phase,
)
from warp_pf.analysis.local_order import LocalOrder
from warp_pf.analysis.neighbors import minimum_image

A = 16.0  # lattice spacing [δx]
G0 = 4 * np.pi / (np.sqrt(3) * A)


def _phase(frames, box, **kw) -> StructuralPhase:
    return StructuralPhase(box, **kw).compute(np.asarray(frames))


def _binned_expectation(d, e, r_coarse, width=A, start=A / 2):
    """Mean of exact expectations e at lattice separations d in the windows of Correlations.coarse."""
    b = np.floor((d - start) / width).astype(int)
    ok = (b >= 0) & (b < len(r_coarse)) & (d > 0)
    n = np.bincount(b[ok], None, len(r_coarse))
    return np.bincount(b[ok], e[ok], len(r_coarse)) / np.maximum(n, 1)


def test_a_perfect_lattice_is_a_solid_with_flat_decays_and_no_scatter():
    p, box = HC.lattice(30)
    sp = _phase([p, p], box)
    assert sp.phase == sp.phase_kthny == "solid" and sp.note == "" and sp.agreement == 1.0
    for e in (sp.g6, sp.C_G):
        # two identical frames: every resample is the same curve, the error bar is zero
        assert e.fit.kind == "constant" and abs(e.eta.value) < 1e-6 and e.eta.err < 1e-12
    assert sp.ordered_fraction == 1.0 and sp.free_per_frame == sp.bound_per_frame == 0.0
    assert not any(lo.coexistence or lo.polycrystal for lo in sp.local)


def test_independent_gaussian_displacements_are_a_solid_on_the_debye_waller_plateau():
    rng = np.random.default_rng(3)
    sigma = 0.1 * A
    frames = [HC.gaussian_melt(30, sigma, rng)[0] for _ in range(4)]
    sp = _phase(frames, HC.lattice(30)[1])
    assert sp.phase == "solid" and sp.C_G.fit.kind == "constant"
    # C_G = exp(−G²σ²) at every r > 0: η_G = 0, within the error bar and the flat threshold (0.02: the choice
    # of G at the S(q) maximum, which favours the numerous far pairs, tilts the plateau by ≈ −0.015)
    assert abs(sp.C_G.eta.value) < 3 * sp.C_G.eta.err + 0.02
    assert sp.C_G.fit.plateau == pytest.approx(np.exp(-(G0**2) * sigma**2), rel=0.02)


def test_harmonic_phonons_stay_a_solid_as_eta_g_grows_past_one_third_with_bound_pairs_only():
    p0, box = HC.lattice(30)
    rng = np.random.default_rng(2)
    etas = []
    for rms in (0.1, 0.2, 0.3):
        frames = []
        for _ in range(6):
            q, _, eta_cont = HC.harmonic_crystal(30, rms * A, rng)
            frames.append(q)
        sp = _phase(frames, box)
        assert sp.phase == "solid", (rms, sp.note)
        assert sp.g6.fit.kind in ("constant", "algebraic") and sp.g6.eta.value < 0.05  # bond order long-ranged
        # η_G against the exact expectation of these displacements (the mode sum of HC.phonon_expected_cg),
        # both fitted beyond 2.5 a (closer, a window's pairs are selected by their own displacement along the
        # bond): within three of the bootstrap's standard errors
        est = decay_estimate(sp.correlations_, "C_G", frame_blocks(np.arange(6), 1), r_min=2.5 * A)
        co = sp.correlations_.coarse()
        d, e = HC.phonon_expected_cg(p0, box, eta_cont, G0)
        exact = fit_decay(co["r"], _binned_expectation(d, e, co["r"]), r_min=2.5 * A)
        assert abs(est.eta.value - exact.eta) < 3 * est.eta.err, (rms, est.eta, exact.eta)
        etas.append(sp.C_G.eta.value)
    assert etas[0] < etas[1] < etas[2] and etas[2] > ETAG_MAX
    # at 0.3 a: 5–7–5–7 quartets and 5–7 pairs bound within 3 a, no free dislocation on average
    assert sp.bound_per_frame > 0 and sp.free_per_frame < 1 and "bound in pairs" in sp.note
    assert sp.phase_kthny == "hexatic"  # what the decays alone said


def test_liquids_have_a_bond_order_length_below_a_spacing():
    rng = np.random.default_rng(7)
    # Gaussian σ = 0.5 a: g6 of the first shell at the noise floor, ξ6 a bound from ⟨|ψ6|²⟩ at r = 0
    frames = [HC.gaussian_melt(30, 0.5 * A, rng)[0] for _ in range(4)]
    melt = _phase(frames, HC.lattice(30)[1])
    assert melt.phase == "liquid" and melt.g6.fit.kind == "exponential"
    assert melt.g6.xi_source == "bound" and 0 < melt.g6.xi.value < 0.5 * A
    # random sequential addition (coverage 0.44): ξ6 from the fine bins, finite, with an error bar
    rsa = [HC.random_sequential_addition(30, 0.7 * A, rng) for _ in range(6)]
    box = rsa[0][1]
    halves = [_phase([q for q, _ in rsa[:3]], box), _phase([q for q, _ in rsa[3:]], box)]
    for sp in halves:
        assert sp.phase == "liquid" and sp.g6.xi_source == "fine bins"
        assert 0.2 * A < sp.g6.xi.value < A and np.isfinite(sp.g6.xi.err) and sp.g6.xi.err > 0
    # two independent sets of three agree within their error bars
    x1, x2 = halves[0].g6.xi, halves[1].g6.xi
    assert abs(x1.value - x2.value) < 3 * np.hypot(x1.err, x2.err)


def test_a_gas_of_free_dislocations_is_a_hexatic():
    rng = np.random.default_rng(11)
    frames, n_disl = [], 48
    for _ in range(6):
        q, box, cores, b = HC.dislocation_gas(40, n_disl // 2, 3 * A, rng)
        frames.append(q)
    sp = _phase(frames, box)
    assert sp.phase == "hexatic" and sp.agreement >= 0.84, sp.note
    e6 = sp.g6.eta
    assert sp.g6.fit.kind == "algebraic" and e6.hi < ETA6_MAX
    # the continuum spin-wave exponent of their rotation fields, η6 = 9 n_d b²/π; the periodic box bends the
    # logarithm below it near L/2, as for the spin-wave field of tests/test_hexatic.py (0.7 … 1)
    eta_th = 9 * n_disl / (box[0] * box[1]) * A**2 / np.pi
    assert 0.7 * eta_th < e6.value < eta_th + 3 * e6.err, (e6, eta_th)
    # positional order short-ranged: η_G well past 1/3 (or exponential) in every resample
    assert sp.C_G.fit.kind == "exponential" or sp.C_G.eta.lo > ETAG_MAX
    assert sp.free_per_frame >= 0.7 * n_disl  # most of them free (a few meet an opposite within 3 a)


def test_burgers_vectors_of_constructed_dislocations():
    # a dipole: ±a1 on one glide line, two spacings apart: both found, opposite, bound
    p, box, cores, b = HC.dislocation_dipole(20, 2)
    cl = DefectClusters(box).compute(p)
    d = Dislocations(box).compute(p, cl)
    assert cl.sizes.tolist() == [2, 2] and d.n_dislocations == d.n_bound == 2 and d.n_free == 0
    for c, bb in zip(cores, b, strict=True):
        i = np.argmin(np.hypot(*minimum_image(d.centre - c, box).T))
        # the lattice near a core turns by b/(2π r): the vector is a1 turned by the local orientation (< 5°)
        # (the ideal spacing is the density's, 15.996 δx in the paper box, strained by 1e-3)
        assert np.hypot(*d.burgers[i]) == pytest.approx(d.spacing_used, abs=1e-9)
        assert np.dot(d.burgers[i], bb) / A**2 > np.cos(np.radians(5))
    # the same dipole six spacings apart: free (no circuit of ≤ 3 a closes)
    p6, box6, _, _ = HC.dislocation_dipole(20, 6)
    assert Dislocations(box6).compute(p6).n_free == 2
    # the gas: every cluster's vector is one of the ideal lattice's (one reference per cluster): |b| ∈ {0, a, √3 a,
    # 2 a, …}, and each isolated 5–7 pair carries exactly one spacing
    q, box, cores, b = HC.dislocation_gas(40, 24, 3 * A, np.random.default_rng(5))
    cl = DefectClusters(box).compute(q)
    d = Dislocations(box).compute(q, cl)
    mag = np.hypot(d.burgers[:, 0], d.burgers[:, 1]) / d.spacing_used
    shells = np.sqrt([0, 1, 3, 4, 7, 9, 12])
    assert np.all(np.min(np.abs(mag[:, None] - shells[None]), axis=1) < 1e-6)
    pairs = [i for i, m in enumerate(cl.members) if sorted(cl.n_nn[m].tolist()) == [5, 7]]
    assert len(pairs) > 30 and np.allclose(mag[pairs], 1.0)
    # the periodic triangulation has 2N faces (Euler on the torus) and their contents cancel
    tri, _ = periodic_triangles(q, box)
    assert len(tri) == 2 * len(q)


def test_a_solid_liquid_slab_is_coexistence():
    rng = np.random.default_rng(4)
    frames, melted = [], None
    for _ in range(2):
        q, box, melted = HC.gaussian_melt(40, 0.5 * A, rng, fraction=0.5)
        frames.append(q)
    sp = _phase(frames, box)
    assert sp.phase == "coexistence" and sp.coexistence_share == 1.0
    # the crystal half is ordered, the melted half is not, within the coarse-graining's reach of the interfaces
    assert sp.ordered_fraction == pytest.approx(1 - melted.mean(), abs=0.05)
    for lo in sp.local:
        assert lo.ordered[~melted].mean() > 0.9 and lo.ordered[melted].mean() < 0.1
        assert lo.ordered_domain_share > 0.95 and lo.disordered_domain_share > 0.95
    assert sp.phase_kthny == "solid"  # the decays alone: the crystal half's C_G is flat


@pytest.mark.parametrize("m,k,repeats,angle", [(8, 5, 3, 15.18), (11, 4, 2, 29.84)])
def test_bicrystals_are_polycrystals(m, k, repeats, angle):
    p, box, mis = HC.bicrystal(m, k, repeats, 20 * A)
    assert mis == pytest.approx(angle, abs=0.01)
    sp = _phase([p], box)
    assert sp.phase == "polycrystal", sp.note
    lo = sp.local[0]
    # two grains, one per half, each turned by half the misorientation
    assert len(lo.grain_fractions) == 2 and np.all(lo.grain_fractions > 0.4)
    assert lo.misorientation == pytest.approx(mis, abs=0.5)
    left = p[:, 0] < box[0] / 2
    g_left = np.bincount(lo.grain[left & (lo.grain >= 0)]).argmax()
    assert np.mean(lo.grain[~left & (lo.grain >= 0)] == g_left) < 0.05


def test_a_bound_dislocation_dipole_is_a_solid():
    p, box, _, _ = HC.dislocation_dipole(20, 2)
    sp = _phase([p], box)
    assert sp.phase == "solid" and sp.bound_per_frame == 2 and sp.free_per_frame == 0
    # its far field turns and shifts the lattice by O(b d / r²): C_G nearly flat, η_G ≈ 0
    assert sp.C_G.eta.value < 0.1 and sp.g6.fit.kind == "constant"
    assert "no error bar" in sp.note  # one frame: nothing to resample


def _est(kind, eta, etas=None, kinds=None):
    etas = np.full(200, eta) if etas is None else np.asarray(etas)
    kinds = np.array([kind] * len(etas), dtype=object) if kinds is None else np.asarray(kinds, dtype=object)
    fit = DecayFit(kind, eta, np.nan, np.nan, np.nan, np.nan, 0.0, 1.0, 5, False)
    spread = Estimate(eta, np.std(etas), *np.quantile(etas, (0.16, 0.84)))
    return DecayEstimate(fit, spread, Estimate(*[np.nan] * 4), "", kinds, etas)


@pytest.mark.parametrize(
    "g6,cg,free,label,note",
    [
        (_est("constant", 0.01), _est("algebraic", 0.2), 0, "solid", ""),
        (_est("algebraic", 0.1), _est("algebraic", 0.6), 5, "hexatic", ""),
        (_est("algebraic", 0.1), _est("algebraic", 0.6), 0, "solid", "bound in pairs"),
        (_est("algebraic", 0.1), _est("exponential", 1.5), 0, "hexatic", "free dislocations"),
        (_est("exponential", 2.0), _est("exponential", 1.5), 9, "liquid", ""),
        # η6 = 0.24 with a scatter of 0.03: a third of the resamples past 1/4
        (_est("algebraic", 0.24, np.random.default_rng(0).normal(0.24, 0.03, 200)), _est("exponential", 2), 3,
         "undecided", "hexatic"),
        # η_G = 0.35 ± 0.04 with free dislocations: solid or hexatic
        (_est("algebraic", 0.1), _est("algebraic", 0.35, np.random.default_rng(1).normal(0.35, 0.04, 200)), 3,
         "undecided", "solid"),
        # the same without free dislocations: a solid whatever η_G
        (_est("algebraic", 0.1), _est("algebraic", 0.35, np.random.default_rng(1).normal(0.35, 0.04, 200)), 0,
         "solid", "bound"),
        (_est("undetermined", np.nan), _est("undetermined", np.nan), 0, "undetermined", ""),
        # g6 short-ranged: a liquid even where C_G has too few windows
        (_est("exponential", np.nan), _est("undetermined", np.nan), 0, "liquid", ""),
    ],
)  # fmt: skip
def test_the_rule_from_the_decays_the_dislocations_and_the_resamples(g6, cg, free, label, note):
    got, why, agree = structural_phase(g6, cg, float(free), 2.0, True)
    assert got == label and note in why, why
    assert (agree >= 0.84) == (label != "undecided")


def test_local_order_outcomes_come_first():
    g6, cg = _est("constant", 0.01), _est("constant", 0.0)
    assert structural_phase(g6, cg, 0.0, 0.0, False, coexistence_share=0.6)[0] == "coexistence"
    assert structural_phase(g6, cg, 0.0, 0.0, False, polycrystal_share=0.5)[0] == "polycrystal"
    assert structural_phase(g6, cg, 0.0, 0.0, False, polycrystal_share=0.4)[0] == "solid"


def test_a_homogeneous_field_at_the_threshold_is_not_coexistence():
    # an Ornstein–Zernike ψ6 field (ξ = 1.5 a, |ψ| Rayleigh-distributed about the threshold) splits into
    # patches of the coarse-graining size: both populations sizeable but nearly all interface
    p, box = HC.lattice(40)
    psi = HC.oz_field(p, box, 1.5 * A, np.random.default_rng(2))
    psi = psi / np.sqrt(np.mean(np.abs(psi) ** 2)) * 0.6
    lo = LocalOrder(box).compute(p, psi, np.full(len(p), 6))
    assert 0.15 < lo.ordered_fraction < 0.85 and not lo.coexistence
    assert lo.interface_fraction > 0.5 * min(lo.ordered_fraction, 1 - lo.ordered_fraction)


def test_integrated_time_and_blocks():
    rng = np.random.default_rng(0)
    # AR(1) with φ = 0.8: τ = (1 + φ)/(2(1 − φ)) = 4.5 frames; 2·10⁴ samples measure it to ≈ 10 %
    x = np.zeros(20000)
    for t in range(1, len(x)):
        x[t] = 0.8 * x[t - 1] + rng.normal()
    assert integrated_time(x) == pytest.approx(4.5, rel=0.15)
    assert integrated_time(rng.normal(size=20000)) == pytest.approx(0.5, abs=0.05)
    blocks = frame_blocks(np.array([0, 0, 0, 0, 0, 1, 1, 1]), 2)
    assert [b.tolist() for b in blocks] == [[0, 1], [2, 3], [4], [5, 6], [7]]


def test_short_range_xi_from_fine_bins_and_as_a_bound():
    r = A / 4 * (np.arange(18) + 0.5)
    for xi in (0.5 * A, 0.3 * A):
        c = np.where(r >= A / 2, 0.5 * np.exp(-(r - A / 2) / xi), np.nan)
        got, src = short_range_xi(r, c, A)
        assert src == "fine bins" and got == pytest.approx(xi, rel=1e-9)
    # a fall to the floor within one bin: an upper bound, above the true ξ
    c = np.where(r >= A / 2, 0.5 * np.exp(-(r - A / 2) / (0.05 * A)), np.nan)
    got, src = short_range_xi(r, c, A)
    assert src == "bound" and got >= 0.05 * A
    # nothing above twice the floor: a bound from the self term, or nothing
    flat = np.where(r >= A / 2, 0.01, np.nan)
    assert short_range_xi(r, flat, A)[1] == "" and short_range_xi(r, flat, A, c0=0.3)[1] == "bound"
