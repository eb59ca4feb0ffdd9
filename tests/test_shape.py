"""Asphericity P²/(4πA) (warp_pf.analysis.shape) of a circle and of ellipses with known perimeters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ellipe

from warp_pf.analysis.shape import asphericity, smoothed_shape
from warp_pf.analysis.structure import shape_index


def ellipse_field(L: int, a: float, b: float, angle: float = 0.0, width: float = 1.0) -> np.ndarray:
    """A cell's field with φ0 = 2 whose φ = 1 contour is the ellipse of semi-axes a, b [δx] (a tanh
    profile of ``width`` across it), centred off the grid by 0.3 δx so no symmetry of the lattice helps."""
    y, x = np.mgrid[0:L, 0:L] - (L - 1) / 2 + 0.3
    c, s = math.cos(angle), math.sin(angle)
    u, v = c * x + s * y, -s * x + c * y
    rho = np.sqrt((u / a) ** 2 + (v / b) ** 2)
    return 1.0 - np.tanh((rho - 1.0) * min(a, b) / width)


def exact_asphericity(a: float, b: float) -> float:
    """P²/(4πA) of an ellipse: P = 4a E(1 − b²/a²) (complete elliptic integral, a ≥ b), A = πab."""
    a, b = max(a, b), min(a, b)
    P = 4 * a * ellipe(1 - (b / a) ** 2)
    return float(P**2 / (4 * math.pi * math.pi * a * b))


def test_asphericity_of_closed_forms():
    assert asphericity(2 * math.pi * 5, math.pi * 25) == pytest.approx(1.0, rel=1e-15)  # circle
    side = 3.0
    hexagon = asphericity(6 * side, 1.5 * math.sqrt(3) * side**2)
    assert hexagon == pytest.approx(2 * math.sqrt(3) / math.pi, rel=1e-14)  # 1.1027
    # the shape index of the same contour: q = P/√A = √(4π · asphericity)
    assert math.sqrt(4 * math.pi * hexagon) == pytest.approx(2**1.5 * 3**0.25, rel=1e-14)
    assert math.isnan(asphericity(1.0, 0.0)) and math.isnan(asphericity(np.nan, 1.0))


@pytest.mark.parametrize("a, b, angle", [(12.0, 12.0, 0.0), (15.0, 7.5, 0.0), (15.0, 7.5, 0.4), (13.0, 9.0, 1.2)])
def test_the_raw_contour_reads_the_exact_asphericity(a, b, angle):
    # marching squares on the φ = 1 contour: the polygon's perimeter converges as (δx/R)², ≈ 1e-3 at R ≈ 10
    sh = shape_index(ellipse_field(61, a, b, angle))
    assert asphericity(sh.perimeter, sh.area) == pytest.approx(exact_asphericity(a, b), rel=2e-3)


def test_the_authors_smoothing_reads_a_circle_as_one_and_an_ellipse_too_elongated():
    circle = smoothed_shape(ellipse_field(61, 12.0, 12.0))
    assert circle.closed and circle.asphericity == pytest.approx(1.0, abs=1e-3)
    # the blur pulls the contour in by ≈ 0.15 δx (a radius 12 circle reads A ≈ 441 for 452) and keeps its shape
    assert circle.area == pytest.approx(math.pi * 144, rel=0.04)
    # an ellipse of aspect 2 (exact 1.189): r(θ) of the traced pixel boundary, Savitzky–Golay smoothed,
    # still steps with the pixels in θ, and dr/dθ across those steps adds perimeter: 1.21 on the grid's
    # diagonal, 1.34 along its axes, as measured; aspect 13:9 (exact 1.061) reads 1.055–1.075
    for angle, lo, hi in [(0.0, 1.30, 1.38), (0.785, 1.19, 1.23), (0.4, 1.24, 1.31)]:
        e = smoothed_shape(ellipse_field(61, 15.0, 7.5, angle))
        assert exact_asphericity(15.0, 7.5) < lo < e.asphericity < hi
    e = smoothed_shape(ellipse_field(61, 13.0, 9.0, 1.2))
    assert e.asphericity == pytest.approx(exact_asphericity(13.0, 9.0), abs=0.02)


def test_a_cell_touching_its_border_is_not_measured():
    sh = smoothed_shape(ellipse_field(29, 15.0, 7.5))  # its long axis reaches past the 29-site subdomain
    assert not sh.closed and math.isnan(sh.asphericity)
