"""Shared fixtures: every simulator test runs on the CPU, and on CUDA when present."""

from __future__ import annotations

import os

import pytest

from warp_pf.simulator import init_warp


def _devices() -> list[str]:
    init_warp()
    import warp as wp

    devs = ["cpu"]
    if wp.is_cuda_available() and os.environ.get("WARP_PF_TEST_CUDA", "1") != "0":
        devs.append("cuda:0")
    only = os.environ.get("WARP_PF_TEST_DEVICE")
    return [only] if only else devs


DEVICES = _devices()


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    return request.param


@pytest.fixture
def cuda_device() -> str:
    if "cuda:0" not in DEVICES:
        pytest.skip("no CUDA device")
    return "cuda:0"
