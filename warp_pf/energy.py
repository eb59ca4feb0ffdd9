"""Free energy F of a state, on the host (NumPy, float64).

The discrete F is the one whose gradient the kernels integrate: the gradient term
is written as −K/2 Σ φ ∇²_h φ with the same stencil, which equals K/2 Σ|∇φ|² by
summation by parts for φ = 0 on the subdomain border.  Forward Euler with a small
enough Δt is then a discrete gradient flow and must lower F at every step.
"""

from __future__ import annotations

import numpy as np

from .geometry import Box
from .params import ModelParams


def laplacian(phi: np.ndarray, kind: str = "9pt") -> np.ndarray:
    """Stencil Laplacian of (..., L, L) fields with φ = 0 outside."""
    p = np.pad(phi, [(0, 0)] * (phi.ndim - 2) + [(1, 1), (1, 1)])
    c = p[..., 1:-1, 1:-1]
    nsum = p[..., :-2, 1:-1] + p[..., 2:, 1:-1] + p[..., 1:-1, :-2] + p[..., 1:-1, 2:]
    if kind == "5pt":
        return nsum - 4.0 * c
    dsum = p[..., :-2, :-2] + p[..., :-2, 2:] + p[..., 2:, :-2] + p[..., 2:, 2:]
    return (4.0 * nsum + dsum - 20.0 * c) / 6.0


def global_h(phi: np.ndarray, offsets: np.ndarray, box: Box) -> np.ndarray:
    """h(r) = Σ_n φ_n² on the periodic box, (B, Ly, Lx), from (B, N, L, L) fields."""
    B, N, L, _ = phi.shape
    h = np.zeros((B, box.Ly, box.Lx))
    ar = np.arange(L)
    for b in range(B):
        for n in range(N):
            ys = (offsets[b, n, 1] + ar) % box.Ly
            xs = (offsets[b, n, 0] + ar) % box.Lx
            np.add.at(h[b], (ys[:, None], xs[None, :]), phi[b, n].astype(np.float64) ** 2)
    return h


def free_energy(
    phi: np.ndarray,
    offsets: np.ndarray,
    box: Box,
    d: np.ndarray,
    model: ModelParams | None = None,
    laplacian_kind: str = "9pt",
) -> np.ndarray:
    """F per replica (B,) for fields (B, N, L, L) whose frame starts at ``offsets`` (B, N, 2).

    F = Σ_i Σ_r [α/4 φ²(φ−φ0)² − K/2 φ∇²φ] + λ Σ_i δV_i² + ε Σ_r Σ_{i<j} φ_i² φ_j²
    """
    model = model or ModelParams()
    phi = np.asarray(phi, dtype=np.float64)
    d = np.broadcast_to(np.asarray(d, dtype=np.float64), (phi.shape[0],))
    alpha = model.eps / d
    K = alpha * model.xi**2 / 2.0
    bulk = (phi**2 * (phi - model.phi0) ** 2).sum(axis=(2, 3)) / 4.0  # (B, N)
    grad = -0.5 * (phi * laplacian(phi, laplacian_kind)).sum(axis=(2, 3))
    dV = 1.0 - (phi**2).sum(axis=(2, 3)) / model.area0
    h = global_h(phi, offsets, box)
    self_sq = (phi**4).sum(axis=(1, 2, 3))
    # Σ_{i<j} φ_i² φ_j² = (h² − Σ_i φ_i⁴)/2
    inter = 0.5 * ((h**2).sum(axis=(1, 2)) - self_sq)
    return alpha * bulk.sum(1) + K * grad.sum(1) + model.lam * (dV**2).sum(1) + model.eps * inter
