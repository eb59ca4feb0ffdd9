"""Warp's start-up and the environment's say in it, in one place: Warp initialised once and quietly, the
``WARP_PF_CPU_BLOCKS`` switch (CPU launches with CUDA's block semantics), the threads per cell block a
launch uses, and which device ``"auto"`` means.
"""

from __future__ import annotations

import os

import warp as wp

from .params import ConfigError

_initialised = False


#: CUDA's threads per cell block (the kernels' lanes); also the CPU's with cooperative blocks on
CUDA_BLOCK_DIM = 128


#: environment switch: ``WARP_PF_CPU_BLOCKS=1`` runs CPU launches with CUDA's block size as cooperative
#: fibers (``wp.config.enable_cpu_blocks``), so the lane split, barriers and block reductions of the
#: CUDA path run on the CPU too (about 4× slower than one lane per block; docs/performance.md)
CPU_BLOCKS_ENV = "WARP_PF_CPU_BLOCKS"


def init_warp() -> None:
    """Initialise Warp once, quietly; with ``WARP_PF_CPU_BLOCKS=1`` CPU blocks become cooperative."""
    global _initialised
    if not _initialised:
        wp.config.log_level = wp.LOG_WARNING
        flag = os.environ.get(CPU_BLOCKS_ENV, "0").strip()
        if flag not in ("", "0", "1"):
            raise ConfigError(f"{CPU_BLOCKS_ENV} = {flag!r}: allowed 0 or 1")
        if flag == "1":
            wp.config.enable_cpu_blocks = True
        wp.init()
        _initialised = True


def cpu_blocks() -> bool:
    """Whether CPU launches run CUDA's block semantics (cooperative fibers, Warp ≥ 1.18)."""
    return bool(wp.config.enable_cpu_blocks)


def resolve_block_dim(device: str, block_dim: int | None = None) -> int:
    """Threads per cell block a launch on ``device`` uses.

    CUDA: ``block_dim`` (default :data:`CUDA_BLOCK_DIM`).  CPU: one lane per block (Warp's
    historical CPU model, the fastest there) unless cooperative blocks are on
    (:func:`cpu_blocks`), when the CPU runs the same block size as CUDA would.
    """
    bd = CUDA_BLOCK_DIM if block_dim is None else int(block_dim)
    if not 1 <= bd <= 1024:
        raise ConfigError(f"block_dim = {bd}: allowed 1 … 1024")
    if device == "cpu" and not cpu_blocks():
        return 1
    return bd


def resolve_device(device: str = "auto") -> str:
    """``"auto"`` picks the first CUDA device when one is present, else the CPU."""
    init_warp()
    if device == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise ConfigError(f"device = {device!r}: no CUDA device is available; use 'cpu' or 'auto'")
    if device != "cpu" and not device.startswith("cuda"):
        raise ConfigError(f"device = {device!r}: allowed 'auto', 'cpu', 'cuda' or 'cuda:N'")
    return device
