"""Hexatic observables on configurations with known answers (docs/hexatic.md §6).

A perfect lattice (g6 = C_G = 1, no defects), independent Gaussian displacements (C_G constant at
exp(−G²σ²)), correlated phonon-like displacements (C_G ∝ r^−η_G with η_G known from the spectrum),
a spin-wave bond-angle field (g6 ∝ r^−η6), an Ornstein–Zernike order-parameter field (g6 ∝ e^−r/ξ6),
a Brownian soft-disk liquid, a bicrystal (each grain boundary one wrapping defect cluster) and a bound
dislocation pair (two neutral 5–7 clusters); χ6 and U6 on series with known moments.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import hexatic_configs as HC
from warp_pf.analysis.hexatic import (
    ETA6_MAX,
    ETAG_MAX,
    Correlations,
    DecayFit,
    DefectClusters,
    bragg_peaks,
    fit_decay,
    kthny_phase,
    order_statistics,
    size_exponent,
)
from warp_pf.analysis.hexatic_phase import decay_estimate, frame_blocks
from warp_pf.analysis.neighbors import BondOrder

A = 16.0  # lattice spacing [δx]
G0 = 4 * np.pi / (np.sqrt(3) * A)  # first-shell |G| of the ideal triangular lattice


def _binned_expectation(d, e, r_coarse, width=A, start=A / 2):
    """Mean of exact expectations e at lattice separations d in the windows of Correlations.coarse."""
    b = np.floor((d - start) / width).astype(int)
    ok = (b >= 0) & (b < len(r_coarse)) & (d > 0)
    n = np.bincount(b[ok], None, len(r_coarse))
    return np.bincount(b[ok], e[ok], len(r_coarse)) / np.maximum(n, 1)


@pytest.mark.parametrize("method", ["pairs", "grid"])
def test_a_perfect_lattice_has_g6_and_cg_one_at_every_distance_and_no_defects(method):
    p, box = HC.lattice(20)
    bo = BondOrder(box, workers=1).compute(p[None])
    # the paper box strains the lattice by (16·√3/2·20 − 277)/277 ≈ 1e-3: |ψ6| = 1 to 1e-6
    assert np.allclose(np.abs(bo.psi6_local), 1.0, atol=1e-6)
    cor = Correlations(box, method=method).compute(p, bo.psi6_local[0])
    full = cor.pair_counts > 0
    # the grid's fine bins are exact pair sums up to 4.5 a (11 shells) and NaN beyond: only its windows are read
    assert full.sum() > (20 if method == "pairs" else 10) and cor.r_max == pytest.approx(
        min(box) / 2, abs=cor.r_edges[1]
    )
    assert np.allclose(cor.g6[full], 1.0, atol=2e-6)
    assert np.allclose(cor.C_G[full], 1.0, atol=1e-9)  # G·(R_j − R_k) ∈ 2πℤ for every pair
    assert np.all(np.isnan(cor.g6[~full]))
    if method == "grid":
        assert np.all(np.isnan(cor.g[cor.r > 4.5 * A])) and np.all(np.isfinite(cor.g[cor.r < 4.5 * A]))
    co = cor.coarse()
    assert np.allclose(co["g6"], 1.0, atol=2e-6) and np.allclose(co["C_G"], 1.0, atol=1e-9)
    # the peaks are reciprocal vectors of the lattice: G·a ∈ 2πℤ for both primitive vectors
    a1, a2 = p[1] - p[0], p[20] - p[0]
    for G in cor.G[0]:
        for a in (a1, a2):
            assert abs(np.angle(np.exp(1j * G @ a))) < 1e-9
    assert np.allclose(cor.S_G, len(p))  # S(G) = N: a Bragg peak
    f6, fg = (fit_decay(cor.coarse()["r"], cor.coarse()[k]) for k in ("g6", "C_G"))
    assert f6.kind == fg.kind == "constant" and kthny_phase(f6, fg) == "solid"
    cl = DefectClusters(box).compute(p, bo.n_nn[0])
    assert not cl.defect.any() and len(cl.sizes) == 0 and not cl.percolating


def test_independent_gaussian_displacements_leave_cg_flat_at_the_debye_waller_value():
    # ⟨cos G·(u_j − u_k)⟩ = exp(−G²σ²) for independent u of variance σ² per component, at every r > 0
    p, box = HC.lattice(30)
    sigma = 0.1 * A
    q = p + np.random.default_rng(3).normal(0.0, sigma, p.shape)
    cor = Correlations(box).compute(q)
    co = cor.coarse()
    dw = np.mean(np.exp(-np.sum(cor.G[0] ** 2, axis=1) * sigma**2))
    # one configuration: the far-pair average is |N⁻¹ Σ_j e^{iG·u_j}|² ± 2 e^{−G²σ²} √((1 − e^{−G²σ²})/2N)
    noise = 2 * dw * np.sqrt((1 - dw) / (2 * len(p)))
    assert np.all(np.abs(co["C_G"] - dw) < 4 * noise), (co["C_G"], dw, noise)
    fg = fit_decay(co["r"], co["C_G"])
    assert fg.kind == "constant" and fg.plateau == pytest.approx(dw, abs=2 * noise)


def test_correlated_phonon_displacements_give_an_algebraic_cg_with_the_exponent_of_their_spectrum():
    p, box = HC.lattice(30)
    eta = 0.25
    rng = np.random.default_rng(1)
    curves, g6s = [], []
    for _ in range(6):
        u = HC.phonon_displacements(p, box, eta, G0, rng)
        cor = Correlations(box).compute(p + u)
        co = cor.coarse()
        curves.append(co["C_G"])
        g6s.append(co["g6"])
    m = np.mean(curves, axis=0)
    se = np.std(curves, axis=0, ddof=1) / np.sqrt(len(curves))
    d, e = HC.phonon_expected_cg(p, box, eta, G0)
    expected = _binned_expectation(d, e, co["r"])
    # beyond two spacings (closer, a window's pairs are selected by their own displacement along the bond)
    far = co["r"] > 2 * A
    assert np.all(np.abs(m[far] - expected[far]) < 4 * se[far]), np.round((m - expected) / se, 1)
    fit = fit_decay(co["r"], m, r_min=2.5 * A)
    exact = fit_decay(co["r"], expected, r_min=2.5 * A)
    assert fit.kind == exact.kind == "algebraic"
    # the estimator: as the exact expectation, within the scatter of six realizations (≈ 0.02)
    assert fit.eta == pytest.approx(exact.eta, abs=0.05)
    # the construction: the continuum exponent, less what the periodic box's missing q = 0 mode bends
    # the logarithm near L/2 (≈ 20 % at this size)
    assert 0.7 * eta < exact.eta < eta
    f6 = fit_decay(co["r"], np.mean(g6s, axis=0))
    assert f6.kind == "constant"  # harmonic solid: long-range bond order
    assert kthny_phase(f6, fit) == "solid"


def test_a_spin_wave_bond_angle_field_gives_an_algebraic_g6():
    # the hexatic's g6: θ Gaussian with ⟨|θ_q|²⟩ ∝ 1/q², ⟨Δθ²⟩ ∝ ln r, g6 = exp(−18⟨Δθ²⟩) ∝ r^−η6
    p, box = HC.lattice(30)
    power, c = HC.angle_amplitude(box, eta6=0.2)
    rng = np.random.default_rng(7)
    psis = [np.exp(6j * HC.angle_field(p, box, power, c, rng)) for _ in range(4)]
    # four realizations as four frames, pooled pair by pair (equal pair counts: the mean of their curves)
    cor = Correlations(box, translational=False).compute(np.repeat(p[None], 4, axis=0), np.array(psis))
    co = cor.coarse()
    d, e = HC.angle_field_expected_g6(p, box, power, c)
    exact = fit_decay(co["r"], _binned_expectation(d, e, co["r"]))
    est = decay_estimate(cor, "g6", frame_blocks(np.arange(4), 1))
    fit = est.fit
    assert fit.kind == exact.kind == "algebraic"
    assert fit.eta == pytest.approx(exact.eta, abs=0.03)  # four realizations scatter by ≈ 0.01
    assert abs(fit.eta - exact.eta) < 3 * est.eta.err  # and the bootstrap over them says so
    assert 0.7 * 0.2 < exact.eta < 0.2 and est.eta.hi <= ETA6_MAX  # the box bends the log as above


def test_an_ornstein_zernike_order_parameter_field_gives_an_exponential_g6():
    # the liquid's g6: ψ complex Gaussian with ⟨|ψ_q|²⟩ ∝ (q² + ξ⁻²)^−3/2, the transform of e^−r/ξ
    p, box = HC.lattice(30)
    xi = 1.5 * A
    d, e = HC.oz_expected(p, box, xi)
    rng = np.random.default_rng(7)
    psis = [HC.oz_field(p, box, xi, rng) for _ in range(8)]
    cor = Correlations(box, translational=False).compute(np.repeat(p[None], 8, axis=0), np.array(psis))
    co = cor.coarse()
    exact = fit_decay(co["r"], _binned_expectation(d, e, co["r"]))
    assert exact.kind == "exponential" and exact.xi == pytest.approx(xi, rel=0.1)
    est = decay_estimate(cor, "g6", frame_blocks(np.arange(8), 1))
    fit = est.fit
    assert fit.kind == "exponential" and est.xi_source == "windows"
    assert fit.rss_algebraic > 4 * fit.rss_exponential
    # eight realizations of a field with (L/ξ)² ≈ 350 independent patches: ξ scatters by ≈ 15 %
    assert 0.6 * xi < fit.xi < 1.45 * xi
    assert abs(est.xi.value - exact.xi) < 3 * est.xi.err


def test_a_soft_disk_liquid_has_short_range_bond_order():
    p, box = HC.soft_disk_liquid(20, temperature=0.01, steps=1500, rng=np.random.default_rng(5))
    bo = BondOrder(box, workers=1).compute(p[None])
    # N = 400 independent bond phases would give |Ψ6| ≈ √(π/4N) ≈ 0.04: no global order
    assert bo.psi6[0] < 0.1 and (bo.n_nn[0] != 6).mean() > 0.2
    cor = Correlations(box).compute(p, bo.psi6_local[0])
    co = cor.coarse()
    f6, fg = fit_decay(co["r"], co["g6"]), fit_decay(co["r"], co["C_G"])
    assert f6.kind == "exponential" and f6.floor_reached and f6.xi < A
    assert kthny_phase(f6, fg) == "liquid"
    # a liquid's g(r): the first peak inside the contact distance σ = ℓ (the disks are soft and pressed to
    # the lattice's density), g → 1 beyond a few spacings
    assert 0.7 * A < cor.r[np.argmax(cor.g)] < A
    assert np.mean(cor.g[cor.r > 4 * A]) == pytest.approx(1.0, abs=0.05)


def _fit(kind, eta=np.nan, xi=np.nan):
    return DecayFit(kind, eta, xi, np.nan, np.nan, np.nan, 0.0, 1.0, 5, False)


@pytest.mark.parametrize(
    "g6,cg,phase",
    [
        (_fit("constant", 0.01), _fit("algebraic", 0.2), "solid"),
        (_fit("constant", 0.01), _fit("constant", 0.0), "solid"),
        (_fit("algebraic", 0.1), _fit("algebraic", 0.4), "hexatic"),  # η_G > 1/3: no positional QLRO
        (_fit("algebraic", 0.2), _fit("exponential", 1.0, 30.0), "hexatic"),
        (_fit("algebraic", 0.3), _fit("exponential", 1.0, 30.0), "liquid"),  # η6 > 1/4
        (_fit("exponential", 1.0, 20.0), _fit("exponential", 1.0, 10.0), "liquid"),
        (_fit("algebraic", 0.2), None, "solid or hexatic"),
        (_fit("undetermined"), None, "undetermined"),
    ],
)
def test_kthny_phase_from_the_two_decays(g6, cg, phase):
    assert ETA6_MAX == 0.25 and ETAG_MAX == pytest.approx(1 / 3)
    assert kthny_phase(g6, cg) == phase


def test_the_grid_method_agrees_with_exact_pair_distances():
    p, box = HC.lattice(20)
    q = p + HC.phonon_displacements(p, box, 0.25, G0, np.random.default_rng(2))
    bo = BondOrder(box, workers=1).compute(q[None])
    ce = Correlations(box, method="pairs").compute(q, bo.psi6_local[0])
    cg = Correlations(box, method="grid").compute(q, bo.psi6_local[0])
    exact, grid = ce.coarse(), cg.coarse()
    # separations rounded to 1 δx cells move a few pairs across the window edges, in windows of 16 δx
    assert np.allclose(grid["pair_counts"], exact["pair_counts"], rtol=0.03)
    assert np.allclose(grid["g6"], exact["g6"], atol=0.01)
    assert np.allclose(grid["C_G"], exact["C_G"], atol=0.01)
    # the fine bins: exact pair sums below 4.5 a in both (the grid's rounding put them off by up to 0.25 in g
    # at a crystal's shells), NaN beyond in the grid's, so nothing inaccurate is saved or drawn
    short = ce.r < 4.5 * A
    for k in ("g", "g6", "C_G", "pair_counts"):
        a, b = getattr(ce, k), getattr(cg, k)
        assert np.allclose(a[short], b[short], rtol=0, atol=1e-9, equal_nan=True), k
        assert np.all(np.isnan(b[~short])) and np.isfinite(a[~short]).any()


def test_bragg_peaks_follow_a_rotated_crystal():
    # a crystal turned by 90° (the bicrystal's right grain alone, periodic in both directions)
    Lx, Ly = 20 * A * np.sqrt(3) / 2, 20 * A
    pts = np.array([((c + 0.5) * Lx / 20, (k + 0.5 * (c % 2) + 0.25) * A) for c in range(20) for k in range(20)])
    pk = bragg_peaks(pts, (Lx, Ly))
    ang = np.degrees(np.arctan2(pk.G[:, 1], pk.G[:, 0])) % 60
    # rows along y: reciprocal vectors along x and ±60° from it
    assert np.allclose(np.minimum(ang, 60 - ang), 0.0, atol=1e-6) and np.allclose(pk.S, 400)


def test_each_grain_boundary_of_a_bicrystal_is_one_cluster_that_wraps_the_box():
    p, box = HC.rotated_strip(20, rows=30, cols=26)
    cl = DefectClusters(box).compute(p)
    assert cl.percolating
    wrapping = np.flatnonzero(cl.wraps.any(axis=1))
    assert len(wrapping) == 2  # the boundaries at x = Lx/2 and x = 0 (≡ Lx)
    for k in wrapping:
        assert cl.wraps[k].tolist() == [False, True]  # along y, the boundary's direction, not across it
        assert cl.winding[k].tolist() == [[0, 1]]
        assert cl.charge[k] == 0  # a grain boundary is a wall of dislocations: no net disclination
        x = cl_x = p[cl.members[k], 0]
        dist = np.minimum(np.abs(cl_x - box[0] / 2), np.minimum(cl_x, box[0] - cl_x))
        assert dist.max() < 2 * A, x  # all its cells within two spacings of one boundary
    assert cl.defect.sum() == cl.sizes[wrapping].sum()  # every defect sits on a boundary
    assert cl.mean_cluster_size() == 0.0


def test_a_bound_dislocation_pair_is_two_neutral_five_seven_clusters():
    p, box, cores = HC.dislocation_pair(20, separation=6)
    bo = BondOrder(box, workers=1).compute(p[None])
    cl = DefectClusters(box).compute(p, bo.n_nn[0])
    assert cl.sizes.tolist() == [2, 2] and not cl.percolating
    for m, q in zip(cl.members, cl.charge, strict=True):
        assert sorted(bo.n_nn[0][m].tolist()) == [5, 7] and q == 0
    # each 5–7 pair sits at one core (within one spacing of it), one pair per core
    centre = np.array([p[m].mean(axis=0) for m in cl.members])
    near = np.argmin(np.linalg.norm(centre[:, None] - cores[None], axis=2), axis=1)
    assert sorted(near.tolist()) == [0, 1]
    assert np.all(np.linalg.norm(centre - cores[near], axis=1) < A)
    assert cl.mean_cluster_size() == 2.0 and np.bincount(cl.sizes).tolist() == [0, 0, 2]


def test_order_statistics_of_ordered_liquid_and_coexisting_series():
    rng = np.random.default_rng(11)
    # ordered: a constant |Ψ6| has no fluctuations and U6 = 1 − m⁴/(2 m⁴) = 1/2
    st = order_statistics(np.full(500, 0.8), N=900)
    assert (
        st.chi6 == pytest.approx(0.0, abs=1e-10) and st.binder == pytest.approx(0.5) and st.mean == pytest.approx(0.8)
    )
    # liquid: Ψ6 = (1/N) Σ_j e^{iθ_j} of N independent phases, complex Gaussian of variance 1/N:
    # |Ψ6| Rayleigh, χ6 = N⟨|Ψ6|²⟩(1 − π/4) = 1 − π/4 at every N, U6 = 0
    chis = []
    for N in (36, 400):
        psi = np.abs(np.exp(1j * rng.uniform(0, 2 * np.pi, (4000, N))).mean(axis=1))
        st = order_statistics(psi, N)
        # 4000 samples: the variance to ≈ √(5/4000) ≈ 3.5 % (Rayleigh's kurtosis), U6 to ≈ 0.02
        assert st.chi6 == pytest.approx(1 - np.pi / 4, rel=0.12) and abs(st.binder) < 0.06
        chis.append(st.chi6)
    assert abs(size_exponent([36, 400], chis).exponent) < 0.1  # χ6 does not grow with N
    # coexistence (first order): |Ψ6| = m in a fraction f of the samples, ≈ 0 otherwise: χ6 = N f(1 − f) m²
    Ns = np.array([36, 100, 400, 900])
    chi = []
    for N in Ns:
        solid = rng.random(20000) < 0.5
        psi = np.where(solid, 0.8, np.abs(rng.normal(0, 1 / np.sqrt(2 * N), 20000) * (1 + 1j)))
        chi.append(order_statistics(psi, N).chi6)
    # the liquid's own |Ψ6| (mean √(2/πN)) shrinks with N and widens the gap to m: κ → 1 from above
    mu = np.sqrt(2 / (np.pi * Ns))
    var_l = (1 - 2 / np.pi) / Ns
    exact = Ns * (0.25 * (0.8 - mu) ** 2 + 0.5 * var_l)
    assert np.allclose(chi, exact, rtol=0.03)  # 2e4 samples of a 50/50 mixture: f to ±0.7 %
    fit = size_exponent(Ns, chi)
    assert 1.0 < fit.exponent < 1.1 and size_exponent(Ns, exact).exponent == pytest.approx(fit.exponent, abs=0.01)


def test_the_sweep_reader_and_figures(tiny_results, tmp_path, capsys):
    from warp_pf.reports.hexatic import main

    full, series = tiny_results("full"), tiny_results("series")
    assert main([str(full), "--out", str(tmp_path / "full"), "--figures", "--snapshots", "4", "--cluster-series"]) == 0
    import h5py
    import pandas as pd

    # the clusters of every kept sample against the runner's own ⟨|ΔN_nn|⟩(t): each defect has |ΔN_nn| ≥ 1
    cs = pd.read_csv(tmp_path / "full" / "defect_clusters.csv")
    assert len(cs) == 2 * 8
    with h5py.File(next((full / "trajectories").glob("batch_*.h5")), "r") as h:
        dnn = h["observables/defects/value"][()]
        pe = h["parameters/Pe"][()]
        d = h["parameters/d"][()]
    for b in range(len(pe)):
        rows = cs[np.isclose(cs["d"], d[b]) & np.isclose(cs["Pe"], pe[b])].sort_values("step")
        frac = rows["defect_fraction"].to_numpy()
        assert np.all(frac <= dnn[:, b] + 1e-12) and np.array_equal(frac == 0, dnn[:, b] == 0)

    t = pd.read_csv(tmp_path / "full" / "hexatic.csv")
    assert len(t) == 2 and (t["N"] == 9).all() and (t["snapshots"] == 4).all()
    assert np.all((t["defect_fraction"] >= 0) & (t["defect_fraction"] <= 1))
    # N = 9 in a 48 × 41 box: r_max = 20.5, less than one window of a spacing: nothing to fit
    assert (t["phase"] == "undetermined").all() and (t["phase_kthny"] == "undetermined").all()
    assert np.isfinite(t["chi6"]).all() and {"eta6_err", "etaG_lo", "xi6_source", "free_dislocations_per_frame"} <= set(
        t
    )
    figs = {f.name for f in (tmp_path / "full" / "figures").iterdir()}
    assert {"hexatic_correlations.png", "cluster_sizes.png", "chi6.png"} <= figs
    assert any(f.startswith("defect_clusters_N9_d0.1_Pe3") for f in figs)
    assert main([str(series), "--out", str(tmp_path / "series")]) == 0
    out = capsys.readouterr().out
    assert "no positions kept" in out
    ts = pd.read_csv(tmp_path / "series" / "hexatic.csv")
    assert (ts["snapshots"] == 0).all() and np.allclose(ts["chi6"], t["chi6"])


def test_size_dependence_takes_the_largest_chi6_over_pe_at_each_n():
    import pandas as pd

    from warp_pf.analysis.hexatic import size_dependence

    rows = []
    for N in (100, 400, 900):
        for pe in (1.9, 2.0, 2.1):
            # a peak ∝ N at Pe = 2.0 for d = 0.1 (first order); flat in N for d = 2.0 (liquid)
            rows.append({"N": N, "d": 0.1, "Pe": pe, "chi6": 0.01 * N if pe == 2.0 else 0.5})
            rows.append({"N": N, "d": 2.0, "Pe": pe, "chi6": 0.2 + 0.01 * (pe == 1.9)})
    sd = size_dependence(pd.DataFrame(rows))
    stiff, soft = sd[sd["d"] == 0.1], sd[sd["d"] == 2.0]
    assert stiff["Pe_at_max"].tolist() == [2.0, 2.0, 2.0] and stiff["chi6_max"].tolist() == [1.0, 4.0, 9.0]
    assert stiff["kappa"].iloc[0] == pytest.approx(1.0) and soft["kappa"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert soft["Pe_at_max"].tolist() == [1.9, 1.9, 1.9]
