"""Shared fixtures: every simulator test runs on the CPU, and on CUDA when present."""

from __future__ import annotations

import os

import pytest

from warp_pf.warp_runtime import init_warp


def _devices() -> list[str]:
    init_warp()
    import warp as wp

    devs = ["cpu"]
    if wp.is_cuda_available() and os.environ.get("WARP_PF_TEST_CUDA", "1") != "0":
        devs.append("cuda:0")
    only = os.environ.get("WARP_PF_TEST_DEVICE")
    return [only] if only else devs


DEVICES = _devices()

# pytest-xdist's workers share the machine's cores: each takes one, so a sweep's in-process batches (which
# take every core, ``executors.every_core``) do not run two threads a worker; tests of the threads set them
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("WARP_PF_CPU_THREADS", "1")


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    return request.param


@pytest.fixture
def cuda_device() -> str:
    if "cuda:0" not in DEVICES:
        pytest.skip("no CUDA device")
    return "cuda:0"


#: a sweep small enough for a test (≈ 10 s on one core): N = 9 at a stiff and a soft point, one
#: replica each, 400 production steps with 4 field snapshots (every 100 steps)
TINY_SWEEP = """
[system]
n = 3
[grid]
points = [[0.1, 3.0], [2.0, 3.0]]
replicas = 1
seed = 4
[protocol]
relax_steps = 200
equilibrate_steps = 100
production_steps = 400
sample_every = 50
checkpoint_every = 400
fields_every = 100
[numerics]
L = 41
[run]
device = "cpu"
output = "{out}"
keep = "{keep}"
"""


@pytest.fixture(scope="session")
def tiny_results(tmp_path_factory):
    """``tiny_results(keep)``: the RESULTS_DIR of :data:`TINY_SWEEP` run with run.keep = ``keep``
    ("full": positions and field snapshots; "series": observables only), run once per session."""
    from warp_pf.sweep import main

    made: dict = {}

    def make(keep: str = "full"):
        if keep not in made:
            root = tmp_path_factory.mktemp(f"tiny_{keep}")
            cfg = root / "grid.toml"
            cfg.write_text(TINY_SWEEP.format(out=root / "res", keep=keep))
            assert main([str(cfg)]) == 0
            made[keep] = root / "res"
        return made[keep]

    return make
