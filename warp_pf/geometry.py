"""Periodic box, triangular lattice and the initial disks (docs/model.md §3)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import ConfigError, check_range

BOX_SIDE = (8, 1 << 14)  # [sites]; a subdomain must fit too, which the simulator and the sweep check


@dataclass(frozen=True)
class Box:
    """Periodic box of ``Lx × Ly`` lattice sites [δx]."""

    Lx: int
    Ly: int

    def __post_init__(self):
        for name, v in (("system.Lx", self.Lx), ("system.Ly", self.Ly)):
            if int(v) != v:
                raise ConfigError(f"{name} = {v!r}: must be an integer")
            check_range(name, v, *BOX_SIDE)

    @property
    def shape(self) -> tuple[int, int]:
        """(Ly, Lx): row-major layout of the global fields."""
        return (self.Ly, self.Lx)

    @property
    def lengths(self) -> np.ndarray:
        return np.array([self.Lx, self.Ly], dtype=np.float64)


def paper_box(n: int, spacing: float = 16.0) -> Box:
    """Box holding ``n × n`` cells on a triangular lattice: Lx = ℓ n, Ly = floor(ℓ n √3/2)."""
    check_range("system.n", n, 1, 1000)
    return Box(*paper_sides(n, spacing))


def paper_sides(n: int, spacing: float = 16.0) -> tuple[int, int]:
    """(Lx, Ly) of :func:`paper_box`, unchecked (a sweep words its own refusals)."""
    return int(round(spacing * n)), int(math.floor(spacing * n * math.sqrt(3.0) / 2.0))


def triangular_lattice(n: int, box: Box, rows: int | None = None) -> np.ndarray:
    """Centres (N, 2) of an ``n``-per-row triangular lattice filling ``box``.

    Rows are ``Ly/rows`` apart and odd rows are shifted by half a spacing, so a
    paper box (Lx = 16 n, Ly ≈ 16 n √3/2) gives spacing 16 in both directions.
    """
    rows = n if rows is None else rows
    ax = box.Lx / n
    ay = box.Ly / rows
    pts = [((k + 0.5 * (r % 2) + 0.25) * ax, (r + 0.5) * ay) for r in range(rows) for k in range(n)]
    return np.array(pts, dtype=np.float64)


def initial_disks(
    centres: np.ndarray,
    L: int,
    radius: float = 7.0,
    phi0: float = 2.0,
    jitter: float = 0.5,
    rng: np.random.Generator | None = None,
    dtype=np.float32,
) -> tuple[np.ndarray, np.ndarray]:
    """Sharp disks ``φ = φ0`` of ``radius`` in per-cell subdomains.

    Parameters
    ----------
    centres : (N, 2) target centres (x, y) [δx]
    L : subdomain side [sites]
    radius : disk radius [δx]; must fit inside the subdomain's evolving region
    jitter : each centre is displaced by a uniform random vector in [-jitter, jitter]² [δx]
    rng : seeded generator for the jitter

    Returns
    -------
    phi : (N, L, L) fields, row index = y, column index = x
    offsets : (N, 2) int32 global (x, y) of the subdomain's site (0, 0)
    """
    if radius + 2 >= L / 2 - 2:
        raise ConfigError(f"initial radius {radius} does not fit in a subdomain of L = {L}")
    centres = np.asarray(centres, dtype=np.float64)
    if jitter > 0:
        if rng is None:
            raise ValueError("jitter > 0 needs a seeded rng")
        centres = centres + rng.uniform(-jitter, jitter, size=centres.shape)
    c = L // 2
    offsets = np.floor(centres).astype(np.int64) - c
    local = centres - offsets
    yy, xx = np.mgrid[0:L, 0:L].astype(np.float64)
    r2 = (xx[None] - local[:, 0, None, None]) ** 2 + (yy[None] - local[:, 1, None, None]) ** 2
    phi = np.where(r2 <= radius**2, phi0, 0.0).astype(dtype)
    return phi, offsets.astype(np.int32)
