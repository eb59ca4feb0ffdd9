"""The fused Warp step against an independent NumPy reference (float64)."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import Numerics

from .numpy_reference import assert_steps_match_reference, gauss

SCHEMES = [
    ("9pt", "upwind3", "euler"),
    ("5pt", "central", "euler"),
    ("9pt", "central", "euler"),
    ("9pt", "upwind3", "area_implicit"),
]


@pytest.mark.parametrize("laplacian,advection,integrator", SCHEMES)
def test_kernel_step_matches_numpy_reference(device, laplacian, advection, integrator):
    nm = Numerics(precision="float64", laplacian=laplacian, advection=advection, integrator=integrator)
    assert_steps_match_reference(device, nm)


def test_noise_is_standard_normal_and_keyed_by_seed_and_step():
    z = np.concatenate([gauss(np.arange(2000), step) for step in range(50)])
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert z.var() == pytest.approx(1.0, rel=5 * np.sqrt(2 / z.size))
    assert not np.array_equal(gauss(np.arange(10), 1), gauss(np.arange(10), 2))
