"""Analysis observables on inputs whose answers are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf.analysis.fss import fit_fss
from warp_pf.analysis.msd import MSD, d_eff, msd_fft
from warp_pf.analysis.neighbors import BondOrder, bond_order, periodic_delaunay_bonds
from warp_pf.analysis.phases import (
    Thresholds,
    bimodality_coefficient,
    intermittency,
    label_method_a,
    label_method_b,
    psi6_stats,
)
from warp_pf.analysis.structure import (
    allowed_wavevectors,
    eccentricity,
    local_overlap,
    reciprocal_vectors,
    shape_index,
    structure_factor,
)


def tri_lattice(n=10, a=16.0, angle=0.0, shift=(0.0, 0.0)):
    """Perfect triangular lattice commensurate with its box (Lx = n a, Ly = n a √3/2)."""
    box = (n * a, n * a * np.sqrt(3) / 2)
    pts = np.array([((k + 0.5 * (r % 2)) * a, r * a * np.sqrt(3) / 2) for r in range(n) for k in range(n)])
    return pts + shift, box


# ------------------------------------------------------------------ neighbours and Ψ6
@pytest.mark.parametrize("shift", [(0.0, 0.0), (7.3, -3.1), (150.0, 130.0)])
def test_perfect_lattice_has_psi6_one_and_six_neighbours(shift):
    pts, box = tri_lattice(shift=shift)
    f = bond_order(pts, box)
    assert np.all(f.n_nn == 6)
    assert abs(f.psi6_global) == pytest.approx(1.0, abs=1e-12)
    assert f.mean_abs_dnn == 0.0
    assert np.allclose(f.d_nn, 16.0)


def test_rotated_lattice_keeps_psi6_modulus():
    # a lattice rotated by 60° maps onto itself in a commensurate box; |Ψ6| is rotation-invariant
    # and a rotation by φ multiplies Ψ6 by exp(6iφ): check with an infinite-plane patch
    pts, box = tri_lattice(n=12)
    c = pts.mean(axis=0)
    phi = 0.3
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    big_box = (1e4, 1e4)
    f0 = bond_order(pts + 5000, big_box)
    f1 = bond_order((pts - c) @ R.T + c + 5000, big_box)
    inner = np.linalg.norm(pts - c, axis=1) < 50  # away from the patch edge
    assert np.allclose(np.abs(f1.psi6_local[inner]), 1.0)
    assert np.allclose(f1.psi6_local[inner], f0.psi6_local[inner] * np.exp(6j * phi))


def test_random_points_psi6_scale_and_defects():
    rng = np.random.default_rng(0)
    N, box = 400, (100.0, 100.0)
    vals, defects = [], []
    for _ in range(20):
        f = bond_order(rng.uniform(0, 100, (N, 2)), box)
        vals.append(abs(f.psi6_global))
        defects.append(np.mean(f.n_nn != 6))
        assert f.n_nn.mean() == pytest.approx(6.0, abs=1e-9)  # Euler: mean coordination 6 on a torus
    # Ψ6 of random points is a sum of N weakly correlated unit-order phases: |Ψ6| ~ 1/√N
    assert 0.2 / np.sqrt(N) < np.mean(vals) < 3 / np.sqrt(N)
    # Poisson–Voronoi cells: P(6 sides) ≈ 0.295, so ≈ 70 % of points are defects
    assert np.mean(defects) == pytest.approx(0.705, abs=0.03)


def test_neighbours_agree_with_freud():
    freud = pytest.importorskip("freud")
    rng = np.random.default_rng(1)
    L = 60.0
    pts = rng.uniform(0, L, (150, 2))
    ours = {tuple(p) for p in periodic_delaunay_bonds(pts, (L, L))}
    fbox = freud.box.Box.square(L)
    p3 = np.column_stack([pts - L / 2, np.zeros(len(pts))])
    vor = freud.locality.Voronoi()
    vor.compute((fbox, p3))
    nl = vor.nlist
    theirs = {(min(i, j), max(i, j)) for i, j in zip(nl.query_point_indices, nl.point_indices, strict=True) if i != j}
    assert ours == theirs


def test_bond_order_time_series_object():
    pts, box = tri_lattice()
    traj = np.stack([pts, pts + 1.0, pts + [500.0, -300.0]])
    bo = BondOrder(box).compute(traj)
    assert bo.psi6.shape == (3,) and np.allclose(bo.psi6, 1.0)
    assert np.all(bo.defects == 0)


# ------------------------------------------------------------------ MSD and D_eff
def test_msd_of_ballistic_motion_is_v2_t2_with_drift_removed():
    T, N = 200, 50
    rng = np.random.default_rng(2)
    v = rng.normal(size=(N, 2))
    v -= v.mean(axis=0)  # rest frame: no net motion
    t = np.arange(T)[:, None, None]
    drift = np.array([3.0, -1.0]) * t  # a common drift, removed by the rest frame
    x = 1e6 + v[None] * t + drift  # large unwrapped coordinates
    m = msd_fft(x)
    expected = (v**2).sum(axis=1).mean() * np.arange(T) ** 2
    np.testing.assert_allclose(m, expected, rtol=1e-9, atol=1e-6)


def test_msd_fft_equals_brute_force_average_over_origins():
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.normal(size=(64, 5, 2)), axis=0) + 1e5
    xr = x - x.mean(axis=1, keepdims=True)
    brute = [np.mean(((xr[t:] - xr[: len(xr) - t]) ** 2).sum(-1)) for t in range(64)]
    np.testing.assert_allclose(msd_fft(x), brute, rtol=1e-9, atol=1e-9)


def test_msd_of_diffusion_gives_the_built_in_D_eff():
    rng = np.random.default_rng(3)
    T, N, dt, D = 2000, 1000, 1.0, 0.25
    x = np.cumsum(rng.normal(scale=np.sqrt(2 * D * dt), size=(T, N, 2)), axis=0)
    ms = MSD().compute(x, dt)
    # choose v0, Dr with D0 = v0²/(2Dr) = D, so D_eff = 1 (less the 1/N of the rest frame)
    Dr = 0.1
    v0 = np.sqrt(2 * D * Dr)
    r = d_eff(ms.msd[:200], ms.lag_time[:200], v0, Dr)
    # fit window lags 50–150 of T = 2000 over 1000 walkers: statistical error ≈ 1 %
    assert r.slope == pytest.approx(4 * D * (1 - 1 / N), rel=0.05)
    assert r.value == pytest.approx(1 - 1 / N, rel=0.05)
    assert np.isnan(d_eff(ms.msd, ms.lag_time, 0.0, Dr).value)


# ------------------------------------------------------------------ phases
def telegraph(rng, dwells, low=0.01, high=0.2):
    """Solid/liquid telegraph signal with the given dwell lengths, plus noise and short blips."""
    truth = np.concatenate([np.full(n, k % 2) for k, n in enumerate(dwells)])
    sig = np.where(truth == 1, high, low) + rng.normal(scale=0.005, size=truth.size)
    # one-sample blips of the other state, far shorter than 5/D_r: must be ignored
    blips = rng.choice(truth.size, size=truth.size // 100, replace=False)
    sig[blips] = np.where(truth[blips] == 1, low, high)
    return sig, truth


def test_intermittency_detector_on_telegraph_signals():
    rng = np.random.default_rng(4)
    Dr, dt = 1e-4, 500.0  # sample every 500 δt → 5/D_r = 100 samples
    dwells = rng.integers(300, 1000, size=8)
    slow, truth = telegraph(rng, dwells)
    r = intermittency(slow, dt, Dr)
    assert r.n_jumps == len(dwells) - 1
    # a blip on the first sample of a run moves that switch by one sample, nothing more
    wrong = np.flatnonzero(r.binary != truth)
    switches = np.cumsum(dwells)[:-1]
    assert all(np.min(np.abs(switches - w)) <= 1 for w in wrong)
    assert r.fraction_liquid == pytest.approx(truth.mean(), abs=len(dwells) / truth.size)
    flicker, _ = telegraph(rng, [5000])
    assert intermittency(flicker, dt, Dr).n_jumps == 0
    assert intermittency(np.full(5000, 0.01), dt, Dr).fraction_liquid == 0
    assert intermittency(np.full(5000, 0.2), dt, Dr).fraction_liquid == 1
    t = Thresholds()
    assert label_method_b(0.01, r.n_jumps, t) == "SL"
    assert label_method_b(1e-4, r.n_jumps, t) == "solid"
    assert label_method_b(0.01, 0, t) == "liquid"
    assert label_method_a(0.01, 1e-3, t) == "SL" and label_method_a(0.01, 1e-4, t) == "liquid"
    assert label_method_a(np.nan, 1e-3, t) == "undefined"


def test_psi6_standard_error_and_bimodality():
    rng = np.random.default_rng(5)
    a, b = rng.normal(0.8, 0.01, 1000), rng.normal(0.8, 0.01, 1000)
    st = psi6_stats([a, b])
    assert st.sem == pytest.approx(np.concatenate([a, b]).std() / np.sqrt(2000))
    assert st.n_samples == 2000
    assert bimodality_coefficient(rng.normal(size=5000)) == pytest.approx(1 / 3, abs=0.03)
    two = np.concatenate([rng.normal(0.2, 0.03, 2500), rng.normal(0.8, 0.03, 2500)])
    assert bimodality_coefficient(two) > 5 / 9


# ------------------------------------------------------------------ structure and shape
def test_structure_factor_of_lattice_peaks_at_reciprocal_vectors():
    pts, box = tri_lattice(n=10)
    q = allowed_wavevectors(box, 1.0)
    S = structure_factor(pts, q)
    N = len(pts)
    for bvec in reciprocal_vectors(16.0):
        k = np.argmin(np.linalg.norm(q - bvec, axis=1))
        assert np.linalg.norm(q[k] - bvec) < 1e-9  # the box admits the lattice's reciprocal vectors
        assert S[k] == pytest.approx(N, rel=1e-9)
    # away from the reciprocal lattice, S vanishes for a perfect crystal
    far = np.min([np.linalg.norm(q - g, axis=1) for g in _recip_points(16.0, 1.0)], axis=0) > 1e-6
    assert np.all(S[far] < 1e-9)


def _recip_points(a, qmax):
    b = reciprocal_vectors(a)
    pts = [i * b[0] + j * b[1] for i in range(-5, 6) for j in range(-5, 6)]
    return [p for p in pts if 0 < np.linalg.norm(p) <= qmax + 1e-9]


def _disk_field(L, R, sx=1.0, sy=1.0, hexagon=False):
    yy, xx = np.mgrid[0:L, 0:L].astype(float)
    c = (L - 1) / 2
    x, y = (xx - c) / sx, (yy - c) / sy
    if hexagon:
        # signed "distance" of a regular hexagon of circumradius R (flat-top)
        ang = np.arctan2(y, x)
        r = np.hypot(x, y)
        sector = np.mod(ang, np.pi / 3) - np.pi / 6
        apothem = R * np.cos(np.pi / 6)
        dist = r * np.cos(sector) - apothem
        return 2.0 / (1 + np.exp(np.clip(dist, -50, 50)))
    return 2.0 / (1 + np.exp((np.hypot(x, y) - R) / 0.5))


def test_shape_index_circle_and_hexagon():
    circ = shape_index(_disk_field(161, 60))
    assert circ.shape_index == pytest.approx(2 * np.sqrt(np.pi), rel=2e-3)
    hexa = shape_index(_disk_field(161, 60, hexagon=True))
    assert hexa.shape_index == pytest.approx(2**1.5 * 3**0.25, rel=3e-3)
    # a contour that leaves the subdomain is reported, not measured
    assert np.isnan(shape_index(_disk_field(41, 30)).shape_index)


def test_eccentricity_of_an_ellipse():
    a, b = 2.0, 1.0
    e = eccentricity(_disk_field(201, 40, sx=a, sy=b))
    # gyration tensor eigenvalues ∝ a², b² → (a² − b²)/(a² + b²)
    assert e == pytest.approx((a**2 - b**2) / (a**2 + b**2), abs=0.01)
    assert eccentricity(_disk_field(201, 40)) < 0.01


def _squares(L, boxes):
    """Indicator fields (len(boxes), L, L): φ = 2 on [y0:y1, x0:x1] of each subdomain, 0 elsewhere."""
    f = np.zeros((len(boxes), L, L))
    for k, (y0, y1, x0, x1) in enumerate(boxes):
        f[k, y0:y1, x0:x1] = 2.0
    return f


def test_local_overlap_is_the_overlapped_area_fraction_across_the_periodic_edge():
    # two 7×7 squares, cell 1 four sites right of cell 0 and wrapping at x = 30:
    # the shared part is 3 × 7 of each 49-site region Ω_i, so χ = 21/49 = 3/7 for both
    f = _squares(11, [(2, 9, 2, 9), (2, 9, 2, 9)])
    chi = local_overlap(f, np.array([[25, 0], [29, 0]]), (30, 30))
    np.testing.assert_allclose(chi, [3 / 7, 3 / 7], rtol=0, atol=1e-15)


def test_local_overlap_sums_other_cells_and_can_exceed_one():
    # cell 0: a 10 × 10 square; cells 1 and 2 each cover a 10 × 5 half-open strip of it,
    # sharing columns 3-4 (a triple overlap); cell 3 lies far away.
    L, box = 20, (100, 100)
    f = _squares(L, [(0, 10, 0, 10), (0, 10, 0, 5), (0, 10, 3, 8), (0, 4, 0, 4)])
    off = np.array([[0, 0], [0, 0], [0, 0], [60, 60]])
    chi = local_overlap(f, off, box)
    # SM: χ_i(r) = Σ_{j≠i} H(φ_i − 1) H(φ_j − 1), a sum: columns 3-4 count twice for cell 0,
    # (50 + 50)/100 = 1.0 (the union would give 80/100)
    assert chi[0] == pytest.approx(1.0, abs=1e-15)
    # cell 1 (50 sites) is inside cell 0 everywhere and inside cell 2 on 20 sites: (50 + 20)/50
    assert chi[1] == pytest.approx(70 / 50, abs=1e-15)
    assert chi[2] == pytest.approx(70 / 50, abs=1e-15)
    assert chi[3] == 0.0  # no neighbour: no overlap
    # three identical cells: each site of Ω_i is covered by two others, χ = 2
    same = local_overlap(_squares(L, [(2, 12, 2, 12)] * 3), np.zeros((3, 2), int), box)
    np.testing.assert_allclose(same, 2.0, rtol=0, atol=1e-15)
    # an empty Ω_i (φ ≤ 1 everywhere) has no area fraction
    g = _squares(L, [(0, 10, 0, 10), (0, 10, 0, 10)])
    g[1] *= 0.4
    assert np.isnan(local_overlap(g, np.zeros((2, 2), int), box)[1])


def test_local_overlap_of_two_digital_disks_matches_a_direct_count():
    # disks of radius 9 at distance 12 on the lattice: the exact lattice answer counted directly
    L = 41
    yy, xx = np.mgrid[0:L, 0:L]
    disk = np.where((xx - 20) ** 2 + (yy - 20) ** 2 < 81, 2.0, 0.0)
    f = np.stack([disk, disk])
    chi = local_overlap(f, np.array([[0, 0], [12, 0]]), (200, 200))
    a = (xx - 20) ** 2 + (yy - 20) ** 2 < 81
    b = (xx - 32) ** 2 + (yy - 20) ** 2 < 81
    assert chi[0] == pytest.approx((a & b).sum() / a.sum(), abs=1e-15)
    # the continuum lens area / πr² for d = 12, r = 9 is 0.3023; the digital disk is within 2 %
    r, dd = 9.0, 12.0
    lens = 2 * r**2 * np.arccos(dd / (2 * r)) - dd / 2 * np.sqrt(4 * r**2 - dd**2)
    assert chi[0] == pytest.approx(lens / (np.pi * r**2), rel=0.03)


# ------------------------------------------------------------------ finite-size scaling
def test_fss_fit_recovers_synthetic_exponents():
    pe_star, nu, zeta = 1.967, 0.75, -0.044
    sizes = [36, 100, 256, 400, 900]
    # dense enough that every N has several points inside its transition window |p N^ν| < 2
    pe = np.linspace(1.85, 2.1, 26)

    def f(x):
        return 0.05 + 0.8 / (1 + np.exp(2.0 * x))

    psi = [N**zeta * f((pe / pe_star - 1) * N**nu) for N in sizes]
    fit = fit_fss(sizes, [pe] * len(sizes), psi)
    assert fit.pe_star == pytest.approx(pe_star, abs=0.005)
    assert fit.nu == pytest.approx(nu, abs=0.03)
    assert fit.zeta == pytest.approx(zeta, abs=0.01)
    assert all(e > 0 for e in fit.errors)


def test_defect_ks_uses_frames_with_defects_and_signed_classes():
    from warp_pf.analysis.structure import by_defect, defect_frames, defect_ks

    rng = np.random.default_rng(8)
    F, N = 400, 100
    n_nn = rng.choice([4, 5, 6, 6, 6, 7, 8], size=(F, N))
    n_nn[::2] = 6  # every other frame is a perfect crystal: no defects
    chi = rng.normal(0.5, 0.05, size=(F, N))  # independent frames
    chi[::2] = 0.9  # …with a χ far from the rest: a test that used them would see it
    assert np.array_equal(defect_frames(n_nn), np.arange(F) % 2 == 1)
    g = by_defect(chi, n_nn)
    assert np.array_equal(np.isfinite(g["negative"]), n_nn < 6)  # 4-fold counts as negative
    assert np.array_equal(np.isfinite(g["positive"]), n_nn > 6)  # 8-fold counts as positive
    same = defect_ks(chi, n_nn, permutations=99, boot=50)
    assert same["frames"] == F // 2
    # only the defect frames' cells enter "all": 200 frames × 100 cells
    assert same["all_vs_negative"].n1 == (F // 2) * N
    assert same["all_vs_negative"].n2 == int((n_nn < 6).sum())
    assert same["six_vs_negative"].n1 == int((n_nn[1::2] == 6).sum())
    for k in ("all_vs_positive", "all_vs_negative", "positive_vs_negative", "six_vs_positive", "six_vs_negative"):
        # ≈ 2e4 samples a class: a null distance is ≈ 1/√(n_eff) ≈ 0.01, far below 0.05
        assert same[k].pvalue > 1e-2 and same[k].statistic < 0.05
    # the sign of the SM's KS table (S2): negative defects overlap more, positive ones less
    shifted = chi + np.where(n_nn < 6, 0.05, 0.0) - np.where(n_nn > 6, 0.05, 0.0)
    diff = defect_ks(shifted, n_nn, permutations=99, boot=50)
    for k in ("all_vs_negative", "all_vs_positive", "six_vs_negative", "positive_vs_negative"):
        assert diff[k].pvalue == pytest.approx(1 / 100)  # none of the 99 permutations comes near
    D = {k: r.statistic for k, r in diff.items() if k != "frames"}
    assert D["positive_vs_negative"] > D["six_vs_negative"] > D["all_vs_negative"]
    assert diff["all_vs_negative"].statistic > 0.2
    # no defect anywhere: nothing to test
    none = defect_ks(chi[::2], n_nn[::2], permutations=9, boot=9)
    assert none["frames"] == 0 and np.isnan(none["all_vs_negative"].pvalue)


def test_fss_collapse_figure_from_a_points_table(tmp_path):
    import pandas as pd

    from warp_pf.reports.curves import draw_fss

    pe_star, nu, zeta = 1.967, 0.75, -0.044
    pe = np.linspace(1.85, 2.1, 26)
    rows = [
        {"N": N, "d": 0.1, "Pe": p, "psi6_mean": N**zeta * (0.05 + 0.8 / (1 + np.exp(2.0 * (p / pe_star - 1) * N**nu)))}
        for N in (36, 100, 256, 400, 900)
        for p in pe
    ]
    paths = draw_fss(pd.DataFrame(rows), tmp_path)
    assert any(p.suffix == ".png" and p.stat().st_size > 10_000 for p in paths)


def test_fss_collapse_figure_quotes_bootstrap_errors_from_replicas(tmp_path):
    import pandas as pd

    from warp_pf.reports.curves import _replica_matrix, draw_fss

    pe_star, nu, zeta = 1.967, 0.75, -0.044
    pe = np.linspace(1.85, 2.1, 26)
    rng = np.random.default_rng(3)
    rows = []
    for N in (36, 100, 256, 400, 900):
        for p in pe:
            m = N**zeta * (0.05 + 0.8 / (1 + np.exp(2.0 * (p / pe_star - 1) * N**nu)))
            for r in range(3):
                row = {"N": N, "d": 0.1, "Pe": p, "replica": r, "status": "ok"}
                rows.append({**row, "psi6_mean": m + 0.01 * rng.normal()})
    rows[0]["status"] = "non_finite"  # a failed replica is left out, not averaged in
    reps = pd.DataFrame(rows)
    mat = _replica_matrix(reps, 36, 0.1, pe)
    assert mat.shape == (26, 3) and np.isnan(mat[0]).sum() == 1 and np.isfinite(mat[1:]).all()
    points = reps[reps["status"] == "ok"].groupby(["N", "d", "Pe"], as_index=False)["psi6_mean"].mean()
    paths = draw_fss(points, tmp_path, reps, n_boot=4)
    assert any(p.suffix == ".png" for p in paths)


# ------------------------------------------------------------------ phase-diagram figure
def _points_with_pe0():
    import pandas as pd

    rows = []
    for d in (0.1, 2.0):
        for pe in (0.0, 1.0, 3.0):
            liquid = d == 2.0 and pe == 3.0
            rows.append(
                {
                    "N": 16,
                    "d": d,
                    "Pe": pe,
                    "psi6_mean": 0.3 if liquid else 0.95,
                    "psi6_sem": 1e-3,
                    "D_eff": np.nan if pe == 0 else (1e-2 if liquid else 1e-5),
                    "label_A": "undefined" if pe == 0 else ("liquid" if liquid else "solid"),
                    "label_structural": "solid",
                }
            )
    # a disordered Pe = 0 state: labelled liquid by structure
    rows.append({**rows[0], "d": 4.0, "psi6_mean": 0.2, "label_structural": "liquid"})
    return pd.DataFrame(rows)


def test_pe0_points_are_labelled_by_structure():
    from warp_pf.reports.figures import display_labels

    pts = _points_with_pe0()
    shown = display_labels(pts, "label_A")
    pe0 = shown[shown["Pe"] == 0]
    assert pe0["by_structure"].all() and not shown[shown["Pe"] > 0]["by_structure"].any()
    assert list(pe0.sort_values("d")["label"]) == ["solid", "solid", "liquid"]
    assert list(shown[shown["Pe"] > 0]["label"]) == list(pts[pts["Pe"] > 0]["label_A"])
    # without the label_structural column the label is recomputed from ⟨|Ψ6|⟩ > 0.5
    again = display_labels(pts.drop(columns="label_structural"), "label_A")
    assert list(again["label"]) == list(shown["label"])


def test_phase_diagram_figure_draws_and_records_pe0_by_structure(tmp_path):
    import pandas as pd

    from warp_pf.reports.figures import draw_phase_diagram

    paths = draw_phase_diagram(_points_with_pe0(), tmp_path)
    assert any(p.suffix == ".png" and p.stat().st_size > 10_000 for p in paths)
    rec = pd.read_csv(tmp_path / "phase_diagram_labels.csv")
    assert "undefined" not in set(rec["label"])
    assert set(rec[rec["by_structure"]]["Pe"]) == {0.0}
