"""Planted lane bugs for the cooperative-block tier (tests/test_lanes.py): the kernels built with one of
them prove that the tier fails when the kernels' lanes are wrong.

Each is a no-op at one lane per block, so only a launch with several lanes (CUDA, or cooperative CPU
blocks) can see it, and each is compiled into a module of its own (``…_fault_<name>``), never the
simulator's: ``"stride"`` — ``update``'s site loop stops ``nb − 1`` sites early (the lanes' partition off
by one); ``"reduction"`` — the block sums keep each lane's own value; ``"barrier"`` — the block sums go
through per-cell global atomics (columns 1…5 of a ``sums`` of :data:`FAULT_SUMS` columns) that lane 0
reads, and the cell's new state it writes, with no barrier after the other lanes' contributions and reads.
The hooks they switch on are the kernels' ``wp.static(fault == …)`` branches (warp_pf/kernels.py).
"""

from __future__ import annotations

from collections.abc import Callable

from warp_pf import kernels

LANE_FAULTS = ("stride", "reduction", "barrier")
#: per-cell scratch columns the "barrier" fault accumulates into (after S_AREA; its tests allocate them)
FAULT_SUMS = 6


def faulty_step_kernels(name: str) -> Callable[..., dict]:
    """A builder with :func:`warp_pf.kernels.step_kernels`' signature whose kernels carry the fault ``name``."""
    if name not in LANE_FAULTS:
        raise ValueError(f"lane fault {name!r}: allowed one of {LANE_FAULTS}")

    def build(L: int, laplacian: int, advection: int, precision: str, h_sum: str = "float", cpu: bool = False) -> dict:
        if cpu:  # the CPU kernels have no lanes to plant a fault in: the correct ones
            return kernels.step_kernels(L, laplacian, advection, precision, h_sum, cpu=True)
        if name == "barrier" and h_sum == "fixed":
            raise ValueError("lane fault 'barrier' is planted in the float block sums: use h_sum = 'float'")
        return kernels._step_kernels(int(L), int(laplacian), int(advection), str(precision), str(h_sum), name)

    return build
