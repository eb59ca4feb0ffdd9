"""The update kernels as the GPU runs them must not grow: a guard that needs no GPU.

The step kernels are compiled to sm_90 (H100/H200) machine code with Warp's NVRTC and
read back with cuobjdump (``warp_pf.kernel_stats``).  The budgets are what the
rewrite of issue 11 reached, with a small margin: the kernels are built with a register
cap (64 in float32: 4 blocks of 256 threads per SM, 50 % occupancy; 96 in float64), so
the guard is on spills and on the site loop, the number of instructions each evolving
site costs (1337 in float32 before the rewrite, 99 after).  A change that
spills, adds registers past a budget or lengthens a site loop fails here, long
before anyone profiles it on a GPU.
"""

from __future__ import annotations

import pytest

from warp_pf.kernel_stats import kernel_stats, tool

# kernel: (registers, site-loop instructions) for float32 / float64, 9-point Laplacian + upwind
BUDGET = {
    "float32": {"update_cells": (64, 104), "predict_cells": (64, 106), "correct_cells": (64, 90)},
    "float64": {"update_cells": (96, 140), "predict_cells": (96, 106), "correct_cells": (96, 140)},
}


@pytest.fixture(scope="module")
def stats():
    if tool("cuobjdump") is None:
        pytest.fail("cuobjdump not found: pip install -e '.[test]' (nvidia-cuda-cuobjdump, nvidia-cuda-nvdisasm)")
    return {prec: kernel_stats(41, "9pt", "upwind3", prec) for prec in BUDGET}


@pytest.mark.parametrize("precision", list(BUDGET))
def test_update_kernels_stay_within_their_register_and_instruction_budget(stats, precision):
    got = stats[precision]
    for name, (regs, loop) in BUDGET[precision].items():
        s = got[name]
        assert s.local_bytes == 0, f"{name} ({precision}) spills {s.local_bytes} B to local memory"
        assert s.registers <= regs, f"{name} ({precision}): {s.registers} registers > budget {regs}"
        assert 0 < s.site_loop <= loop, f"{name} ({precision}): site loop {s.site_loop} instructions > {loop}"


def test_float32_update_keeps_four_blocks_of_256_per_sm(stats):
    assert stats["float32"]["update_cells"].blocks_per_sm(256) >= 4
