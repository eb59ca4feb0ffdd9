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
