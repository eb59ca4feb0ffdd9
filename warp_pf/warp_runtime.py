"""Warp's start-up and the environment's say in it, in one place: Warp initialised once and quietly, the
``WARP_PF_CPU_BLOCKS`` switch (CPU launches with CUDA's block semantics), the threads per cell block a
launch uses, and which device ``"auto"`` means.

On a machine without the NVIDIA driver Warp's native start-up prints "Warp CUDA warning: Could not find
or load the NVIDIA CUDA driver" to the process's stderr (C ``fprintf``, past Python's logging), once per
process — three times in a CPU sweep of two worker processes.  Where the driver library cannot even be
loaded no GPU is expected, so that one line is dropped (every other line of Warp's start-up is passed
on) and the plan says once that the device is the CPU (:func:`device_note`).
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile

import warp as wp

from .params import ConfigError

_initialised = False

#: the driver libraries Warp's start-up tries (warp/native/cuda_util.cpp, Linux; nvcuda.dll on Windows)
CUDA_DRIVER_LIBS = ("libcuda.so", "libcuda.so.1") if sys.platform != "win32" else ("nvcuda.dll",)

#: the start of the one line of Warp's start-up that only says the driver is absent
NO_DRIVER_WARNING = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"


def cuda_driver_present() -> bool:
    """Whether the NVIDIA driver library loads here (what Warp's start-up tries first; no GPU is
    expected where it does not)."""
    for name in CUDA_DRIVER_LIBS:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def _init_without_driver_warning() -> None:
    """``wp.init()`` with the process's stderr (file descriptor 2) captured, then passed on without the
    driver warning: the warning is C output, so only the descriptor itself can catch it."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as cap:
        os.dup2(cap.fileno(), 2)
        try:
            wp.init()
        finally:  # whatever happened, stderr is restored and every other line of it passed on
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            cap.seek(0)
            text = cap.read().decode(errors="replace")
            rest = "".join(ln for ln in text.splitlines(True) if NO_DRIVER_WARNING not in ln)
            if rest:
                sys.stderr.write(rest)
                sys.stderr.flush()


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
        if cuda_driver_present():
            wp.init()  # a driver that loads but fails is worth Warp's own words
        else:
            _init_without_driver_warning()
        _initialised = True


def device_note(device: str) -> str:
    """One line for a plan that says where it runs when that is the CPU (empty for a GPU): the one place
    a run on a machine without the NVIDIA driver mentions CUDA."""
    if device != "cpu":
        return ""
    why = "" if cuda_driver_present() else " (no NVIDIA driver on this machine)"
    return f"device: the CPU{why}"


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
