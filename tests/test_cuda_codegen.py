"""The CUDA path compiles even where no GPU is present (NVRTC ships inside warp-lang)."""

from __future__ import annotations

import pytest
import warp as wp

from warp_pf import kernels
from warp_pf.warp_runtime import init_warp


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("laplacian,advection", [(9, 3), (5, 2)])
def test_step_kernels_compile_to_ptx_for_hopper(tmp_path, precision, laplacian, advection):
    init_warp()
    kern = kernels.step_kernels(41, laplacian, advection, precision)
    m = wp.get_module(kern["module"])
    # every step kernel, for sm_90 (H100/H200), to PTX: a codegen or NVRTC error fails here
    assert m._compile(output_dir=str(tmp_path), output_arch=90, use_ptx=True)
    (ptx,) = tmp_path.glob("*.sm90.ptx")
    text = ptx.read_text()
    for name in ("update_cells", "predict_cells", "correct_cells", "measure_cells"):
        assert name in text
    # double-precision arithmetic only in the float64 module (register names like %f64 do not count)
    assert ("fma.rn.f64" in text) == (precision == "float64")
