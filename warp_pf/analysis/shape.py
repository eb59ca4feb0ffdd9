"""Asphericity of a cell, P²/(4πA), beside the shape index q = P/√A (docs/model.md §5).

The paper's text gives the shape index q = ⟨P/√A⟩ (2√π ≈ 3.54 for a circle); the authors' analysis code
computes the asphericity P²/(4πA) instead (1 for a circle, q²/(4π) of the same contour), on a contour
smoothed before it is measured.  Both are kept:

* :func:`asphericity` of any perimeter and area, e.g. of the raw φ = 1 marching-squares contour that
  :func:`warp_pf.analysis.structure.shape_index` measures;
* :func:`smoothed_shape`, the authors' contour smoothing as an option: the cell's field upscaled ×4 by
  repeating each site, blurred with a normalised Gaussian (25 pixels, σ = 4 pixels, zero padding), its
  boundary at φ = φ0/2 = 1 traced pixel by pixel (Moore neighbours), the radius r(θ) about the blurred
  field's centre of mass smoothed by a Savitzky–Golay filter (degree 5, 31 points, periodic), and
  A = ½∮r² dθ, P = ∮√(r² + r'²) dθ.  Where the authors replace points with |dr/dθ| > 100 by a 4-point
  Lagrange interpolant, this interpolates them linearly (periodic); such points occur only at cusps.

Pure NumPy/SciPy on one cell's (L, L) field; the sweep measures a snapshot's cells at the field cadence
``protocol.fields_every`` (the authors: every 10³ steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d
from scipy.signal import savgol_filter

#: the authors' shape settings (their ``dump_shape 4 25 4.0 5 31``): upscale factor, Gaussian kernel length
#: and width [upscaled pixels], Savitzky–Golay degree and window [boundary points]
AUTHORS_SMOOTHING = {"scale": 4, "kernel": 25, "sigma": 4.0, "sg_degree": 5, "sg_length": 31}
#: |dr/dθ| [upscaled pixels per radian] above which a boundary point is taken as numerically unstable
UNSTABLE_SLOPE = 100.0

# the eight Moore directions, counter-clockwise from +axis-1, in (axis 0, axis 1) steps
_DIRS = np.array([(0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1)])


def asphericity(perimeter: float, area: float) -> float:
    """P²/(4πA): 1 for a circle, larger for any other shape (≈ 1.103 for a regular hexagon); NaN where
    the area is not positive or either value is not finite."""
    if not (np.isfinite(perimeter) and np.isfinite(area)) or area <= 0:
        return float("nan")
    return float(perimeter**2 / (4.0 * math.pi * area))


@dataclass(frozen=True)
class SmoothedShape:
    """The authors' smoothed contour of one cell: perimeter P and area A [δx, δx²], P²/(4πA).
    ``closed`` is False (and the numbers NaN) where the cell touches its subdomain's border."""

    perimeter: float
    area: float
    asphericity: float
    closed: bool


def _moore_boundary(mask: np.ndarray) -> np.ndarray:
    """(n, 2) the boundary pixels of the first region of ``mask`` in raster order, traced by Moore
    neighbours (counter-clockwise search from the back-tracked direction) until the start recurs."""
    first = np.argwhere(mask)
    if not first.size:
        return np.empty((0, 2), dtype=np.int64)
    start = tuple(first[0])
    nx, ny = mask.shape
    pts = [start]
    pt, idir = start, 0
    limit = 4 * mask.size  # a boundary visits each pixel a few times at most: never loop for ever
    while len(pts) < limit:
        idir = (idir - 4) % 8
        for _ in range(8):
            idir = (idir + 1) % 8
            x, y = pt[0] + _DIRS[idir, 0], pt[1] + _DIRS[idir, 1]
            if 0 <= x < nx and 0 <= y < ny and mask[x, y]:
                pt = (int(x), int(y))
                break
        else:  # a single isolated pixel
            break
        if pt == start:
            break
        pts.append(pt)
    return np.asarray(pts, dtype=np.int64)


def _periodic_derivative(theta: np.ndarray, r: np.ndarray) -> np.ndarray:
    """dr/dθ on a closed, non-uniform θ grid (θ sorted in [0, 2π)): the three-point second-order
    difference of unequal intervals, wrapping around."""
    dx = np.diff(np.append(theta, theta[0] + 2 * math.pi))  # dx[i] = θ[i+1] − θ[i]
    dprev = np.roll(dx, 1)
    ratio = dx / dprev
    up, down = np.roll(r, -1), np.roll(r, 1)
    out = (up - ratio**2 * down - (1 - ratio**2) * r) / (dx * (1 + ratio))
    return out


def smoothed_shape(
    phi: np.ndarray,
    level: float = 1.0,
    scale: int = 4,
    kernel: int = 25,
    sigma: float = 4.0,
    sg_degree: int = 5,
    sg_length: int = 31,
) -> SmoothedShape:
    """Perimeter, area and asphericity of one cell from the authors' smoothed contour (module docstring).

    Parameters
    ----------
    phi : (L, L) the cell's subdomain field
    level : the contour level (φ0/2 = 1 at the paper's φ0 = 2)
    scale, kernel, sigma, sg_degree, sg_length : :data:`AUTHORS_SMOOTHING`
    """
    f = np.asarray(phi, dtype=np.float64)
    big = np.kron(f, np.ones((scale, scale)))
    g = np.exp(-((np.arange(kernel) - kernel // 2) ** 2) / (2.0 * sigma**2))
    g /= g.sum()
    blur = convolve1d(convolve1d(big, g, axis=0, mode="constant"), g, axis=1, mode="constant")
    mask = blur > level
    nan = SmoothedShape(np.nan, np.nan, np.nan, False)
    # the raw field decides whether the cell reaches its border, as for the raw contour (the zero padding
    # of the blur would pull a cell that touches it back inside)
    edge = np.concatenate([f[0], f[-1], f[:, 0], f[:, -1]])
    if not mask.any() or (edge > level).any():
        return nan
    bnd = _moore_boundary(mask)
    if len(bnd) < max(sg_degree + 2, 8):
        return nan
    ii, jj = np.indices(blur.shape)
    w = blur.sum()
    cm = np.array([((ii + 0.5) * blur).sum() / w, ((jj + 0.5) * blur).sum() / w])
    d = bnd + 0.5 - cm
    rad = np.hypot(d[:, 0], d[:, 1])
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    theta -= theta[0]
    if theta[-1] < 0:  # traced the other way round: the mirror image has the same P and A
        theta = -theta
    theta = np.mod(theta, 2 * math.pi)
    order = np.argsort(theta, kind="stable")
    theta, rad = theta[order], rad[order]
    # boundary pixels at the same angle would make an interval of zero: keep their mean radius
    theta, inv = np.unique(theta, return_inverse=True)
    rad = np.bincount(inv, weights=rad) / np.bincount(inv)
    n = theta.size
    length = min(sg_length, n - 1 if n % 2 == 0 else n)
    if length <= sg_degree:
        return nan
    rad = savgol_filter(rad, length, sg_degree, mode="wrap")
    drad = _periodic_derivative(theta, rad)
    bad = np.abs(drad) > UNSTABLE_SLOPE
    if bad.any() and (~bad).sum() >= 2:
        rad = rad.copy()
        rad[bad] = np.interp(theta[bad], theta[~bad], rad[~bad], period=2 * math.pi)
        drad = _periodic_derivative(theta, rad)
    th = np.append(theta, 2 * math.pi)
    r, dr = np.append(rad, rad[0]), np.append(drad, drad[0])
    area = 0.5 * np.trapezoid(r**2, th) / scale**2
    perim = np.trapezoid(np.sqrt(r**2 + dr**2), th) / scale
    return SmoothedShape(float(perim), float(area), asphericity(perim, area), True)
