"""Configurations made for the tests of warp_pf.analysis.hexatic, each with a known answer.

Constructions and the answers they give are in docs/hexatic.md §6.  Lengths in δx; the lattice is
the paper's (spacing 16 in a box 16 n × ⌊16 n √3/2⌋, n even, so it is a Bravais lattice of the
periodic box).
"""

from __future__ import annotations

import numpy as np

from warp_pf.geometry import paper_box, triangular_lattice


def lattice(n: int) -> tuple[np.ndarray, tuple[float, float]]:
    """The paper's n × n triangular lattice and its box (Lx, Ly)."""
    box = paper_box(n)
    return triangular_lattice(n, box), (float(box.Lx), float(box.Ly))


def phonon_modes(box, n_points: int) -> np.ndarray:
    """Allowed wave vectors q = 2π (m/Lx, k/Ly) of the box in the Debye disk |q| ≤ q_D (π q_D² A/(2π)² = N
    modes in the full disk), one of each ±q pair (the half plane m > 0, or m = 0 and k > 0), (M, 2)."""
    Lx, Ly = box
    qd = np.sqrt(4 * np.pi * n_points / (Lx * Ly))
    mx, my = int(qd * Lx / (2 * np.pi)) + 1, int(qd * Ly / (2 * np.pi)) + 1
    m, k = np.meshgrid(np.arange(-mx, mx + 1), np.arange(-my, my + 1), indexing="ij")
    m, k = m.ravel(), k.ravel()
    half = (m > 0) | ((m == 0) & (k > 0))
    q = np.stack([2 * np.pi * m[half] / Lx, 2 * np.pi * k[half] / Ly], axis=1)
    return q[np.hypot(q[:, 0], q[:, 1]) <= qd]


def phonon_amplitude(eta_g: float, G: float, box) -> float:
    """The c of ⟨|u_q,α|²⟩ = c/q² per mode and component for which C_G(r) ∝ r^−η_G at |G| (continuum limit).

    ⟨(G·Δu)²⟩ = 2 G² c Σ_half (1 − cos q·r)/q² → (G² c A/2π) [ln(q_D r) + γ − ln 2], so that
    C_G = exp(−⟨(G·Δu)²⟩/2) ∝ r^−η_G with η_G = G² c A/(4π)."""
    return 4 * np.pi * eta_g / (G**2 * box[0] * box[1])


def phonon_displacements(points, box, eta_g: float, G: float, rng: np.random.Generator) -> np.ndarray:
    """Correlated Gaussian displacements (N, 2) of elastic-like modes: u_α(R) = Σ_q √c/q (a cos q·R + b sin q·R),
    a, b standard normal per mode and component (isotropic, equal longitudinal and transverse stiffness)."""
    q = phonon_modes(box, len(points))
    c = phonon_amplitude(eta_g, G, box)
    s = np.sqrt(c) / np.hypot(q[:, 0], q[:, 1])
    ph = np.asarray(points) @ q.T  # (N, M)
    cos, sin = np.cos(ph), np.sin(ph)
    u = np.empty((len(points), 2))
    for a in range(2):
        A, B = rng.standard_normal(len(q)) * s, rng.standard_normal(len(q)) * s
        u[:, a] = cos @ A + sin @ B
    return u


def phonon_expected_cg(points, box, eta_g: float, G: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact expectation of C_G for the displacements above, per lattice separation.

    Returns the minimum-image distances |R_k − R_0| (N,) and C_G = exp(−G² c Σ_half (1 − cos q·Δ)/q²)
    at each; on a Bravais lattice of the box every point sees the same set of separations."""
    p = np.asarray(points)
    q = phonon_modes(box, len(p))
    c = phonon_amplitude(eta_g, G, box)
    L = np.asarray(box)
    d = p - p[0]
    d -= L * np.round(d / L)
    var = (1 - np.cos(d @ q.T)) @ (1.0 / np.sum(q**2, axis=1))
    return np.hypot(d[:, 0], d[:, 1]), np.exp(-(G**2) * c * var)


def rotated_strip(n: int, rows: int, cols: int, spacing: float = 16.0) -> tuple[np.ndarray, tuple[float, float]]:
    """A bicrystal: the left half a triangular lattice with rows along x, the right half the same lattice
    turned by 90° (30° of misorientation, the largest), both periodic along y: two grain boundaries
    along y, at x = 0 and at x = Lx/2.

    ``rows`` rows of the left grain and ``cols`` columns of the right one share Ly, so each grain is
    strained along y by at most the mismatch between rows·ℓ√3/2 and cols·ℓ (pick them close)."""
    Ly = 0.5 * (rows * spacing * np.sqrt(3) / 2 + cols * spacing)
    half = n * spacing / 2
    Lx = 2 * half
    ay = Ly / rows  # left grain: rows along x, spacing ℓ along x, Ly/rows between rows
    left = [((k + 0.5 * (r % 2) + 0.25) * spacing, (r + 0.5) * ay) for r in range(rows) for k in range(n // 2)]
    ax_ = spacing * np.sqrt(3) / 2  # right grain: columns along y, ℓ' = Ly/cols along y
    ncol = int(np.floor(half / ax_))
    by = Ly / cols
    right = [
        (half + (c + 0.5) * half / ncol, (k + 0.5 * (c % 2) + 0.25) * by) for c in range(ncol) for k in range(cols)
    ]
    return np.array(left + right), (Lx, Ly)


def edge_dislocation_field(x: np.ndarray, y: np.ndarray, b: float, nu: float = 1.0 / 3.0) -> np.ndarray:
    """Displacement (.., 2) of an edge dislocation at the origin with Burgers vector (b, 0) (isotropic
    continuum; ν the 2D Poisson ratio; the cut of arctan2 along the negative x axis)."""
    r2 = x**2 + y**2
    th = np.arctan2(y, x)
    ux = b / (2 * np.pi) * (th + x * y / (2 * (1 - nu) * r2))
    uy = -b / (2 * np.pi) * ((1 - 2 * nu) / (4 * (1 - nu)) * np.log(r2) + (x**2 - y**2) / (4 * (1 - nu) * r2))
    return np.stack([ux, uy], axis=-1)


def dislocation_pair(n: int, separation: int) -> tuple[np.ndarray, tuple[float, float], np.ndarray]:
    """The paper's n × n lattice with a bound pair of edge dislocations of Burgers vectors ±(ℓ, 0).

    The cores sit between two rows at the box centre, ``separation`` spacings apart along x; the cut of
    each field runs to −x, so the two cuts cancel left of both cores and leave a slip of one spacing
    between them (invisible on the lattice).  Returns points, box and the two core positions."""
    p, box = lattice(n)
    ay = box[1] / n
    yc = (n // 2) * ay  # halfway between rows n/2 − 1 and n/2
    x1 = box[0] / 2 - separation * 8.0 + 4.0
    x2 = x1 + separation * 16.0
    u = edge_dislocation_field(p[:, 0] - x1, p[:, 1] - yc, 16.0) - edge_dislocation_field(
        p[:, 0] - x2, p[:, 1] - yc, 16.0
    )
    return p + u, box, np.array([[x1, yc], [x2, yc]])


def soft_disk_liquid(n_side: int, temperature: float, steps: int, rng: np.random.Generator):
    """A dense fluid of harmonic soft disks (diameter σ = spacing ℓ = 16, stiffness k: U = k/2 (σ − r)² for r < σ)
    at the lattice's density, by overdamped Brownian dynamics at k_B T = ``temperature`` k σ² from uniform
    random positions (no lattice to remember).  Returns points and box."""
    from scipy.spatial import cKDTree

    box = paper_box(n_side)
    L = np.array([box.Lx, box.Ly], float)
    N = n_side * n_side
    sigma = 16.0
    p = rng.uniform(0, 1, (N, 2)) * L
    dt = 0.02  # in units of 1/(k μ): the harmonic overlap relaxes in 1/(k μ)
    kick = np.sqrt(2 * temperature * sigma**2 * dt)
    for _ in range(steps):
        tree = cKDTree(np.mod(p, L), boxsize=L)
        pr = tree.query_pairs(sigma, output_type="ndarray")
        d = p[pr[:, 1]] - p[pr[:, 0]]
        d -= L * np.round(d / L)
        r = np.hypot(d[:, 0], d[:, 1])
        f = ((sigma - r) / np.maximum(r, 1e-12))[:, None] * d  # force on the second of each pair
        F = np.zeros_like(p)
        np.add.at(F, pr[:, 1], f)
        np.add.at(F, pr[:, 0], -f)
        p = p + dt * F + kick * rng.standard_normal(p.shape)
    return np.mod(p, L), (float(L[0]), float(L[1]))


def angle_field(points, box, power: float, c: float, rng: np.random.Generator) -> np.ndarray:
    """A Gaussian random angle θ(R) (N,) with ⟨|θ_q|²⟩ = c/q^power per mode (the modes of :func:`phonon_modes`):
    θ(R) = Σ_q √(c/q^power) (a cos q·R + b sin q·R)."""
    q = phonon_modes(box, len(points))
    s = np.sqrt(c / np.hypot(q[:, 0], q[:, 1]) ** power)
    ph = np.asarray(points) @ q.T
    return np.cos(ph) @ (rng.standard_normal(len(q)) * s) + np.sin(ph) @ (rng.standard_normal(len(q)) * s)


def angle_field_expected_g6(points, box, power: float, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ⟨exp(6i(θ_j − θ_k))⟩ = exp(−36 c Σ_half (1 − cos q·Δ)/q^power) per lattice separation, as
    :func:`phonon_expected_cg` (distances (N,), values (N,))."""
    p = np.asarray(points)
    q = phonon_modes(box, len(p))
    L = np.asarray(box)
    d = p - p[0]
    d -= L * np.round(d / L)
    s = (1 - np.cos(d @ q.T)) @ (1.0 / np.hypot(q[:, 0], q[:, 1]) ** power)
    return np.hypot(d[:, 0], d[:, 1]), np.exp(-36 * c * s)


def angle_amplitude(box, eta6: float | None = None, xi6: float | None = None) -> tuple[float, float]:
    """(power, c) of :func:`angle_field` for a bond-orientational correlation g6 = ⟨e^{6iΔθ}⟩ = exp(−18⟨Δθ²⟩)
    that decays algebraically, ∝ r^−η6 (power 2: ⟨Δθ²⟩ = (cA/2π) ln r, η6 = 9cA/π), or exponentially,
    ∝ exp(−r/ξ6) (power 3: ⟨Δθ²⟩ = (cA/2π) r ∫_0^∞ (1 − J0(x))/x² dx, the integral = 1, 1/ξ6 = 9cA/π);
    continuum limits, A = Lx Ly."""
    A = box[0] * box[1]
    if eta6 is not None:
        return 2.0, np.pi * eta6 / (9 * A)
    return 3.0, np.pi / (9 * A * xi6)


def oz_modes(box, n_points: int) -> np.ndarray:
    """All allowed wave vectors of the box with |q| ≤ q_D, q = 0 and both of each ±q pair included, (M, 2):
    with q = 0 the mode sum of the spectrum below is the periodic sum of exp(−|r + n L|/ξ) over images."""
    q = phonon_modes(box, n_points)
    return np.concatenate([np.zeros((1, 2)), q, -q])


def oz_field(points, box, xi: float, rng: np.random.Generator) -> np.ndarray:
    """A complex Gaussian order-parameter field ψ(R) (N,) with the Ornstein–Zernike spectrum of two dimensions,
    ⟨|ψ_q|²⟩ ∝ (q² + ξ⁻²)^(−3/2), the Fourier transform of exp(−r/ξ): ⟨ψ(R) ψ*(0)⟩ ≈ exp(−r/ξ), ⟨|ψ|²⟩ = 1.
    The disordered phase of a complex order parameter (its correlations are exponential by construction)."""
    q = oz_modes(box, len(points))
    w = (np.sum(q**2, axis=1) + xi**-2) ** -1.5
    s = np.sqrt(w / w.sum())
    z = (rng.standard_normal(len(q)) + 1j * rng.standard_normal(len(q))) / np.sqrt(2)
    return np.exp(1j * (np.asarray(points) @ q.T)) @ (s * z)


def oz_expected(points, box, xi: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ⟨Re ψ(R_k) ψ*(R_0)⟩ = Σ_q w_q cos(q·Δ)/Σ_q w_q of :func:`oz_field` per lattice separation."""
    p = np.asarray(points)
    q = oz_modes(box, len(p))
    w = (np.sum(q**2, axis=1) + xi**-2) ** -1.5
    L = np.asarray(box)
    d = p - p[0]
    d -= L * np.round(d / L)
    return np.hypot(d[:, 0], d[:, 1]), np.cos(d @ q.T) @ (w / w.sum())


# ---------------------------------------------------------------------- issue 36: phases with known labels
def phonon_rms_amplitude(box, n_points: int, rms: float) -> float:
    """The c of :func:`phonon_amplitude` whose displacements have ⟨|u|²⟩ = rms² (both components):
    ⟨u_α²⟩ = c Σ_modes 1/q² per component."""
    q = phonon_modes(box, n_points)
    return rms**2 / (2.0 * np.sum(1.0 / np.sum(q**2, axis=1)))


def harmonic_crystal(n: int, rms: float, rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, float], float]:
    """The paper's n × n lattice displaced by phonons with ⟨|u_q|²⟩ ∝ 1/q² and rms displacement ``rms`` [δx]
    (a harmonic crystal at the temperature that gives it).  Returns points, box and the continuum η_G = G²cA/(4π)
    of its first shell (the exact curve, :func:`phonon_expected_cg`, bends below it near L/2)."""
    p, box = lattice(n)
    G = 4 * np.pi / (np.sqrt(3) * 16.0)
    c = phonon_rms_amplitude(box, len(p), rms)
    eta = c * G**2 * box[0] * box[1] / (4 * np.pi)
    return p + phonon_displacements(p, box, eta, G, rng), box, eta


def gaussian_melt(n: int, sigma: float, rng: np.random.Generator, fraction: float = 1.0):
    """The paper's lattice with independent Gaussian displacements of ``sigma`` per component [δx] applied to the
    cells with x < fraction·Lx (all of them by default: at σ = 0.5 a a melt with no memory of the lattice's
    bonds; with fraction 1/2 a solid–liquid slab, two interfaces along y).  Returns points, box, melted mask."""
    p, box = lattice(n)
    melted = p[:, 0] < fraction * box[0]
    q = p.copy()
    q[melted] += rng.normal(0.0, sigma, (int(melted.sum()), 2))
    return np.mod(q, box), box, melted


def random_sequential_addition(n: int, diameter: float, rng: np.random.Generator) -> tuple[np.ndarray, tuple]:
    """n² disks of ``diameter`` [δx] added one by one at uniform random places where they overlap none placed
    (random sequential addition) in the paper's n × n box: a structureless fluid-like packing (coverage
    π d² n²/(4 Lx Ly), below RSA's jamming 0.547) whose bond order is short-ranged by construction.
    Candidates come in batches, each tested against the disks placed before the batch (a periodic k-d tree)
    and then, in order, against the batch's own accepted ones: the same sequential process, vectorised."""
    from scipy.spatial import cKDTree

    box = paper_box(n)
    L = np.array([box.Lx, box.Ly], float)
    N = n * n
    pts = np.empty((0, 2))
    while len(pts) < N:
        cand = rng.uniform(0, 1, (256, 2)) * L
        if len(pts):
            d, _ = cKDTree(pts, boxsize=L).query(cand, distance_upper_bound=diameter)
            cand = cand[~np.isfinite(d)]
        took: list[np.ndarray] = []
        for x in cand:
            if len(pts) + len(took) >= N:
                break
            if took:
                dd = np.asarray(took) - x
                dd -= L * np.round(dd / L)
                if np.min(np.einsum("ij,ij->i", dd, dd)) < diameter**2:
                    continue
            took.append(x)
        if took:
            pts = np.concatenate([pts, np.asarray(took)])
    return pts, (float(L[0]), float(L[1]))


def bicrystal(m: int, k: int, repeats: int, width: float, spacing: float = 16.0):
    """Two grains of the triangular lattice side by side along x, periodic along y, misoriented by
    60° − 2 θ(m, k), θ(m, k) = atan(k√3 / (2m + k)) the direction of the lattice vector v = m a1 + k a2.

    The left grain is turned so that v points along y, the right one so that its mirror k a1 + m a2 does: both
    are periodic with Ly = ``repeats`` |v| (a coincidence construction, no strain).  Each grain fills a strip of
    ``width`` [δx] (Lx = 2 width); the two boundaries (x = width and x = 0 ≡ Lx) are grain boundaries, and where
    two cells of the two grains come closer than 0.6 ℓ the right grain's one is left out.  (8, 5) gives 15.18°,
    (11, 4) 29.84° (both ≡ mod 60°, the nearer of ±).  Returns points, box and the misorientation [degrees]."""
    a1 = np.array([spacing, 0.0])
    a2 = spacing * np.array([0.5, np.sqrt(3) / 2])

    def theta(i, j):
        v = i * a1 + j * a2
        return np.arctan2(v[1], v[0]), np.hypot(v[0], v[1])

    th_l, vlen = theta(m, k)
    th_r, _ = theta(k, m)
    Ly = repeats * vlen
    Lx = 2 * width
    grains = []
    for rot, x0 in ((np.pi / 2 - th_l, 0.0), (np.pi / 2 - th_r, width)):
        R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        b1, b2 = R @ a1, R @ a2
        reach = int(np.ceil(2 * max(width, Ly) / spacing)) + 2
        i, j = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij")
        # offset by a third of a cell so no site sits exactly on a strip edge
        pts = (i.ravel()[:, None] * b1 + j.ravel()[:, None] * b2) + np.array([0.31, 0.27]) * spacing
        keep = (pts[:, 0] >= 0) & (pts[:, 0] < width) & (pts[:, 1] >= 0) & (pts[:, 1] < Ly - 1e-9)
        grains.append(pts[keep] + [x0, 0.0])
    from scipy.spatial import cKDTree

    L = np.array([Lx, Ly])
    left, right = np.mod(grains[0], L), np.mod(grains[1], L)
    d, _ = cKDTree(left, boxsize=L).query(right)
    right = right[d >= 0.6 * spacing]
    mis = np.degrees(th_r - th_l) % 60.0
    pts = np.concatenate([left, right])
    # the mirror-symmetric boundaries hold cocircular quadruples, which Qhull triangulates differently in
    # different periodic images: a jitter of 1e-4 ℓ breaks the tie
    pts = np.mod(pts + np.random.default_rng(0).normal(0.0, 1e-4 * spacing, pts.shape), L)
    return pts, (float(Lx), float(Ly)), float(min(mis, 60 - mis))


def _theta1(w: np.ndarray, q: float, terms: int = 12) -> np.ndarray:
    """The Jacobi theta function ϑ1(w, q) = 2 Σ_n (−1)^n q^{(n+½)²} sin((2n+1) w) of complex w."""
    s = np.zeros(np.shape(w), complex)
    for n in range(terms):
        s += (-1) ** n * q ** ((n + 0.5) ** 2) * np.sin((2 * n + 1) * w)
    return 2 * s


def dislocation_displacement(points, box, cores, separations, burgers) -> np.ndarray:
    """The displacement (N, 2) of pairs of edge dislocations in the periodic box: pair k has Burgers vector
    +b_k at ``cores[k]`` and −b_k at cores[k] + separations[k] (separations along b_k: the pair shares a glide
    line, so its cut, the segment between the cores, slips by b_k along itself and no row is inserted).

    Each pair is a conformal (shear-free) map in coordinates ζ = z − z_mid (minimum image about the pair's
    midpoint, z = x + iy, β = b_x + i b_y, ζ1,2 = ∓d/2):

        u(ζ) = −(iβ/2π) [log((ζ − ζ1)/(ζ − ζ2)) + log Q(ζ)] + β d Im ζ / (Lx Ly),
        Q(ζ) = [ϑ1(π(ζ − ζ1)/Lx)/(ζ − ζ1)] / [ϑ1(π(ζ − ζ2)/Lx)/(ζ − ζ2)],

    ϑ1 the Jacobi theta function of nome e^{−π Ly/Lx}.  The first log carries the pair's winding (its branch
    cut is the segment ζ1ζ2); Q has no zero in the box, so its log is continuous; the ratio of theta
    functions is periodic along x and quasi-periodic along y, which the linear term cancels: u is periodic.
    Around each core u winds by ±β (a Burgers circuit closes on ±b) and turns the lattice by the rotation of
    an edge dislocation, −b·x̂'/(2π r) (x̂' along b); a conformal map rotates and dilates but does not shear,
    so away from the cores the lattice stays locally undistorted and its bonds follow the rotation."""
    L = np.asarray(box, float)
    P = np.asarray(points, float)
    q = np.exp(-np.pi * L[1] / L[0])
    u = np.zeros(len(P), complex)
    for c, d, b in zip(
        np.asarray(cores, float), np.asarray(separations, float), np.asarray(burgers, float), strict=True
    ):
        rel = P - (c + d / 2)
        rel -= L * np.round(rel / L)
        zeta = rel[:, 0] + 1j * rel[:, 1]
        z1, z2 = -(d[0] + 1j * d[1]) / 2, (d[0] + 1j * d[1]) / 2
        beta = b[0] + 1j * b[1]
        Q = _theta1(np.pi * (zeta - z1) / L[0], q) / (zeta - z1) * (zeta - z2) / _theta1(np.pi * (zeta - z2) / L[0], q)
        # |arg Q| stays well below π in the box: its principal log is continuous there
        u += -1j * beta / (2 * np.pi) * (np.log((zeta - z1) / (zeta - z2)) + np.log(Q))
        u += beta * (z2 - z1) * zeta.imag / (L[0] * L[1])
    return np.stack([u.real, u.imag], axis=1)


def lattice_vectors(box, n: int) -> np.ndarray:
    """The six nearest-neighbour vectors (6, 2) of the paper's n × n lattice in ``box``."""
    a1 = np.array([box[0] / n, 0.0])
    a2 = np.array([box[0] / (2 * n), box[1] / n])
    return np.array([a1, a2, a2 - a1, -a1, -a2, a1 - a2])


def dislocation_gas(n: int, pairs: int, min_separation: float, rng: np.random.Generator, max_glide: int | None = None):
    """A hexatic construction: the paper's n × n lattice with ``pairs`` pairs of free edge dislocations.

    Each pair: a random nearest-neighbour Burgers vector b, +b at a random up-triangle centre, −b a random
    4 … ``max_glide`` (default n/2 − 1) spacings further along b (on its glide line); every core at least
    ``min_separation`` [δx] from every other (:func:`dislocation_displacement`).  With partners many
    spacings apart and no core near another, every dislocation is free.  Their rotation fields add up to a
    slowly turning orientation: ⟨Δθ²⟩ grows as (n_d b²/2π) ln r, so g6 ∝ r^−η6, η6 ≈ 9 n_d b²/π (n_d the
    dislocations per area), while the cut between each pair shifts the cells on either side by a random
    fraction of b, so C_G is short-ranged.  Returns points, box, cores (2·pairs, 2) and their Burgers vectors."""
    p, box = lattice(n)
    L = np.asarray(box)
    vec = lattice_vectors(box, n)
    centres = p + (vec[0] + vec[1]) / 3.0  # no core on a site (the log is singular there)
    hi = n // 2 - 1 if max_glide is None else max_glide
    cores, seps, bs = [], [], []

    def far(c):
        return all(np.hypot(*(c - o - L * np.round((c - o) / L))) >= min_separation for o in cores)

    for _ in range(1000 * pairs):
        if len(bs) == pairs:
            break
        c = centres[rng.integers(len(centres))]
        b = vec[rng.integers(6)]
        s = int(rng.integers(4, hi + 1))
        c2 = np.mod(c + s * b, L)
        if far(c) and far(c2) and np.hypot(*(s * b)) >= min_separation:
            cores += [c, c2]
            seps.append(s * b)
            bs.append(b)
    if len(bs) < pairs:
        raise ValueError(f"{pairs} pairs of dislocations {min_separation} apart do not fit")
    starts = np.array(cores[::2])
    u = dislocation_displacement(p, box, starts, np.array(seps), np.array(bs))
    burgers = np.repeat(np.array(bs), 2, axis=0) * np.tile([[1.0], [-1.0]], (pairs, 1))
    return np.mod(p + u, L), box, np.array(cores), burgers


def dislocation_dipole(n: int, separation: int) -> tuple[np.ndarray, tuple[float, float], np.ndarray, np.ndarray]:
    """Two edge dislocations of Burgers vectors ±a1, ``separation`` spacings apart on one glide line along x at
    the box centre (:func:`dislocation_displacement`): a bound pair in an otherwise perfect crystal.  Returns
    points, box, the two cores and their Burgers vectors."""
    p, box = lattice(n)
    vec = lattice_vectors(box, n)
    c0 = p[np.argmin(np.hypot(p[:, 0] - box[0] / 2, p[:, 1] - box[1] / 2))] + (vec[0] + vec[1]) / 3.0
    d = separation * vec[0]
    u = dislocation_displacement(p, box, c0[None], d[None], vec[:1])
    return np.mod(p + u, box), box, np.array([c0, c0 + d]), np.array([vec[0], -vec[0]])
