"""The update kernels as the GPU runs them must not grow: a guard that needs no GPU.

The step kernels are compiled to sm_90 (H100/H200) machine code with Warp's NVRTC and
read back with cuobjdump (``warp_pf.kernel_stats``).  The budgets are what the
rewrite of issue 11 reached, with a small margin: the kernels are built with a register
cap (64 in float32: 4 blocks of 256 threads per SM, 50 % occupancy; 96 in float64), so
the guard is on spills and on the site loop, the number of instructions each evolving
site costs (1337 in float32 before the rewrite, 99 after; the loop that reads and writes
global memory, not the longer shared-memory reduction of predict and correct).  A change
that spills, adds registers past a budget or lengthens a site loop fails here, long
before anyone profiles it on a GPU.  Both h accumulations are guarded: float atomics
(default) and the int64 fixed point of ``numerics.h_sum = "fixed"``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from warp_pf.describe import with_generated
from warp_pf.kernel_stats import DOC_PAGE, DOC_VARIANTS, kernel_stats, markdown, tool

# (precision, h_sum) → kernel: (registers, site-loop instructions), 9-point Laplacian + upwind.
# Measured (site loop, update / predict / correct): float32 97 / 75 / 62, float64 138 / 75 / 106
# (its generic-address float atomic brings a shared-memory spin path); fixed h: float32
# 116 / 99 / 74, float64 149 / 123 / 99.  correct was 65 / 108 / 71 / 90 before issue 20 (its
# old φ is now loaded first); its budgets moved down with it, the margins kept.  Fixed h grew in
# issue 25 (float32 106 / 77 / 69, float64 128 / 77 / 87 before): its per-cell block sums are int64
# counts too, so a run's bits no longer depend on the block size (tests/test_lanes.py).
BUDGET = {
    ("float32", "float"): {"update_cells": (64, 104), "predict_cells": (64, 80), "correct_cells": (64, 67)},
    ("float64", "float"): {"update_cells": (96, 146), "predict_cells": (96, 80), "correct_cells": (96, 114)},
    ("float32", "fixed"): {"update_cells": (64, 122), "predict_cells": (64, 104), "correct_cells": (64, 79)},
    ("float64", "fixed"): {"update_cells": (96, 156), "predict_cells": (96, 129), "correct_cells": (96, 105)},
}


@pytest.fixture(scope="module")
def stats():
    if tool("cuobjdump") is None:
        pytest.fail("cuobjdump not found: pip install -e '.[test]' (nvidia-cuda-cuobjdump, nvidia-cuda-nvdisasm)")
    assert set(DOC_VARIANTS) == set(BUDGET)  # the docs' table is of the kernels guarded here
    return {key: kernel_stats(41, "9pt", "upwind3", *key) for key in BUDGET}


@pytest.mark.parametrize("key", list(BUDGET), ids=lambda k: "-".join(k))
def test_update_kernels_stay_within_their_register_and_instruction_budget(stats, key):
    got = stats[key]
    for name, (regs, loop) in BUDGET[key].items():
        s, what = got[name], f"{name} ({', '.join(key)})"
        assert s.local_bytes == 0, f"{what} spills {s.local_bytes} B to local memory"
        assert s.site_local == 0, f"{what}: {s.site_local} local-memory loads/stores per site (spilled to the stack)"
        assert s.registers <= regs, f"{what}: {s.registers} registers > budget {regs}"
        assert 0 < s.site_loop <= loop, f"{what}: site loop {s.site_loop} instructions > {loop}"


@pytest.mark.parametrize("h_sum", ["float", "fixed"])
def test_float32_update_keeps_four_blocks_of_256_per_sm(stats, h_sum):
    assert stats["float32", h_sum]["update_cells"].blocks_per_sm(256) >= 4


def test_the_docs_table_of_the_machine_code_is_what_the_kernels_compile_to(stats):
    """docs/performance.md's table is generated (its fixed-h rows said 106 / 77 / 69 while the kernels
    compiled to 116 / 99 / 74): after a kernel change, python -m warp_pf.kernel_stats --write-docs."""
    page = (Path(__file__).resolve().parents[1] / DOC_PAGE).read_text()
    assert with_generated(page, markdown(stats)) == page, (
        f"{DOC_PAGE} is stale: run python -m warp_pf.kernel_stats --write-docs"
    )
