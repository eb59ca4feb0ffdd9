"""The CUDA path compiles even where no GPU is present (NVRTC ships inside warp-lang)."""

from __future__ import annotations

import warp as wp

from warp_pf import kernels  # noqa: F401  (registers the module's kernels and overloads)
from warp_pf.simulator import init_warp


def test_kernels_compile_to_ptx_for_hopper(tmp_path):
    init_warp()
    m = wp.get_module("warp_pf.kernels")
    # every kernel and both precisions, for sm_90 (H100/H200), to PTX: a codegen or NVRTC error fails here
    assert m._compile(output_dir=str(tmp_path), output_arch=90, use_ptx=True)
    ptx = list(tmp_path.glob("*.sm90.ptx"))
    assert len(ptx) == 1
    text = ptx[0].read_text()
    for name in ("update_cells", "measure_cells", "post_cells", "advance_clock"):
        assert name in text
    assert "f64" in text and "f32" in text  # both overloads are in the module
