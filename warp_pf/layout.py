"""The storage layout of a batch on the device, shared by the simulator (which allocates it) and the
planner (which estimates it): one place, so a memory check cannot pass a plan that does not fit.

Per replica: φ in two buffers of N padded subdomains (side ``padded_side(L)``: L plus a zero margin of
``PAD`` sites on each side, rounded up to a multiple of 4 so rows stay 16-byte aligned); h = Σφ² in
three buffers of the box (read, scatter into, clear; int64 counts with ``h_sum = "fixed"``); a few
per-cell arrays.  No warp import here: the planner runs on machines without a GPU.
"""

from __future__ import annotations

# the outermost rings of each subdomain are never written: φ = 0 there, the fixed boundary; the stencils
# reach two sites, so an evolving site reads held zeros, never past its subdomain
HELD_RINGS = 2
PAD = 4  # zero margin around each stored subdomain: the largest re-centring shift applied in one step
H_BUFFERS = 3  # h rotates through three buffers (a step reads one, scatters into the next, clears the third)
PHI_BUFFERS = 2
# per cell: offset, shift (2 int32 each), seed, the CPU kernels' health code; com (2), the area sum, theta,
# area-implicit quad (3), the CPU kernels' border maximum, and a share of the per-replica parameters, counted
# at 8 B each (float64 at most)
CELL_BYTES = 4 * 6 + 8 * 9


def padded_side(L: int) -> int:
    """The stored row length (and number of rows) of a cell's subdomain of side L."""
    return 4 * ((L + 2 * PAD + 3) // 4)


def itemsize(precision: str) -> int:
    return 4 if precision == "float32" else 8


def replica_device_bytes(N: int, L: int, box: tuple[int, int], precision: str, h_sum: str = "float") -> int:
    """Device memory of one replica of N cells with subdomain side L in a box (Lx, Ly) [bytes]."""
    isz = itemsize(precision)
    hsz = 8 if h_sum == "fixed" else isz
    LP = padded_side(L)
    return PHI_BUFFERS * N * LP * LP * isz + H_BUFFERS * box[0] * box[1] * hsz + N * CELL_BYTES


def replica_build_bytes(N: int, L: int, precision: str) -> int:
    """Host memory a replica needs while its device state is built: the initial fields (float64) and
    the padded copy uploaded from [bytes]."""
    LP = padded_side(L)
    return N * (L * L * 8 + LP * LP * itemsize(precision))
