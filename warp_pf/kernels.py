"""Warp kernels of one time step, written once for float32 and float64.

Layout (B replicas, N cells, subdomains of L × L sites, box Ly × Lx):

* ``phi[b, n, PAD + i, PAD + j]``: cell n of replica b at subdomain row i (y),
  column j (x), stored flat.  Each buffer is the L × L subdomain inside a margin
  of ``PAD`` sites that is never written and so stays 0; the ``HELD`` = 2 outermost
  rings of the subdomain are never written either (φ = 0 held there).  The buffer is in
  the frame ``offset - shift``: a pending integer ``shift`` (re-centring, |shift|
  ≤ PAD) is applied by the next update, which stages rows ``PAD + shift_y …`` of
  the buffer and reads them from column ``PAD + shift_x`` — always inside the
  buffer, so no read needs a bounds check and translating while updating costs
  no extra pass.
* ``h[b, y, x] = Σ_n φ_n²``: one global field per replica, three buffers in
  rotation: a step reads one, scatters φ² into the next and clears the third
  (read by the step before, scattered into by the step after).  With
  ``h_sum = "fixed"`` the buffers are int64 counts of ``H_QUANTUM`` (see below).
* ``sums[b, n, S_AREA]``: Σφ² of each cell's latest fields, reduced by one thread
  block per cell (no per-site atomics on a per-cell address).  The same reduction
  gives Σφ and the first moments (about the subdomain centre), which the block
  turns into the centre of mass at once and does not store.
* ``clock``: two one-element buffers in rotation with φ: a step reads the step
  count from one and writes it + 1 into the other.

:func:`step_kernels` builds, for one (L, Laplacian, advection, precision), kernels
that stage a cell's rows in shared memory with one tile load, evaluate the whole
linear part of the update (Laplacian and advection) as one 13-point stencil whose
weights are computed once per cell, and finish the cell in the same block: health
check, centre of mass, re-centring and the angle noise.  A forward-Euler step is
one launch (``update``); the area-implicit step is two (``predict``, ``correct``).
The helpers all schemes share (a cell's frame and sites, staging, the rate, the h
scatter, the finish) are built once by ``_shared``; each scheme by a builder of its
own (``_euler``, ``_area_implicit``, ``_measure``).

Fixed-point h (``h_sum = "fixed"``, for bitwise reproducible GPU runs).  Float atomics
on CUDA add in whatever order the blocks arrive, so h — and through it every field —
differs at round-off from run to run.  Integer addition is associative, so the fixed
variant scatters each site's φ² as ``round(min(φ², H_CAP) / H_QUANTUM)`` into int64
buffers with 64-bit integer atomics and reads h back as ``count · H_QUANTUM``: the sum,
and the whole run, no longer depend on the order in which cells add.

* Resolution ``H_QUANTUM = 2⁻⁴⁰`` ≈ 9.1e-13 (rounding ≤ 2⁻⁴¹ ≈ 4.5e-13 per cell and
  site).  In float32, h ≈ φ0² = 4 in a cell's bulk has a half-ulp of 2⁻²² ≈ 2.4e-7, half
  a million times coarser; every float32 φ² ≥ 2⁻¹⁷ is a multiple of 2⁻⁴⁰ already, so the
  fixed sum is the exact sum of the float32 squares, rounded once when read (at least
  as accurate as the float atomics).  In float64 the quantum is the error (h to ~1e-12,
  against 4e-16 from float64 atomics): reproducible, not the last digits.
* Range: one cell's contribution is capped at ``H_CAP = 2⁸`` (|φ| < 16 = 8 φ0).  The
  largest |φ| measured is the transient of the initial disks growing to their area,
  3.6 ≈ 1.8 φ0 at any d (0.1 … 1000), a healthy confluent cell stays near φ0; a cell that
  reaches the cap is far past any state the health checks let run.  A site sums at most
  N cells, so N · 2⁸ · 2⁴⁰ < 2⁶³ holds for N ≤ ``H_MAX_CELLS = 2¹⁵ − 1``: the int64 sum
  cannot overflow (the simulator refuses larger N and φ0 > 4, which would put the
  transient within a factor 2 of the cap).
"""

import functools
from types import SimpleNamespace
from typing import Any

import warp as wp

from . import layout
from .params import ALPHA, AREA0, DR, DT, EPS, INV_GAMMA, KAPPA, LAMBDA, PHI0, V0

# Per-cell reductions kept between steps: only the area Σφ² (the next Euler step's area term, the
# host's samples).  Checkpoints written before issue 20 hold four more columns after it, which a
# resumed run drops; non-finite values show up in the area sum.
S_AREA = 0
N_SUMS = 1

HELD = layout.HELD_RINGS  # the outermost rings of each subdomain, never written (φ = 0, the fixed boundary)

# replica status codes (the highest code wins when several cells fail at once)
OK, AREA_RUNAWAY, LEFT_SUBDOMAIN, NON_FINITE = 0, 1, 2, 3
NO_FAIL = 2**31 - 1  # fail_step of a healthy replica
# what a cell's step left for the CPU kernels' ``gather`` (Cells.code), besides the finish's code (OK or a
# failure): a frozen cell (its replica stopped earlier) adds nothing to h nor to its replica's health; an
# unfinished one (``measure`` on a stopped replica) adds its φ² to h only
CELL_FROZEN, CELL_UNFINISHED = -1, -2

# Zero margin around each stored subdomain (the largest re-centring shift applied in one step), and the
# padded row length: warp_pf.layout, which the planner shares.
PAD = layout.PAD

# Floats below this are flushed to zero: subnormals made CPU kernels ~24× slower.
FLUSH = 1.0e-30

# Fixed-point h (h_sum = "fixed"): resolution, cap of one cell's φ², most cells per replica
H_FRAC_BITS = 40
H_QUANTUM = 2.0**-H_FRAC_BITS
H_SCALE = 2.0**H_FRAC_BITS  # counts per unit of φ²
H_CAP_BITS = 8
H_CAP = 2.0**H_CAP_BITS
H_MAX_CELLS = 2 ** (63 - H_FRAC_BITS - H_CAP_BITS) - 1  # N · H_CAP · H_SCALE < 2⁶³
H_PHI0_MAX = 4.0  # largest φ0 the cap is checked for (transient 1.8 φ0 stays 2× below √H_CAP)
PHI_CAP = 2.0 ** (H_CAP_BITS // 2)  # |φ| cap of the fixed-point block sums: √H_CAP = 16
# The per-cell block sums of fixed-point h: Σφ² in counts of H_QUANTUM (the same counts h holds), Σφ and
# the first moments in counts of M_QUANTUM = 2⁻²⁴ (≈ 6e-8, a float32 ulp at φ ≈ 1; a site's moment weight 2(j − C) ≤ L),
# exact int64 sums over at most H_MAX_CELLS evolving sites a cell (the int64 bound N · 2⁴⁸ < 2⁶³ of h again)
M_FRAC_BITS = 24
M_QUANTUM = 2.0**-M_FRAC_BITS
M_SCALE = 2.0**M_FRAC_BITS
M_HALF = 0.5 * M_QUANTUM  # the moments' unit (their weights are 2(j − C))


@wp.func
def wrap(x: int, n: int):
    r = x % n
    if r < 0:
        r += n
    return r


@wp.func
def gauss(seed: wp.int32, step: wp.int32, like: Any):
    """Standard normal keyed by (cell seed, step): Box-Muller on two PCG uniforms.

    Written out (not ``wp.randn``) so that the two uniforms are drawn in a fixed
    order on every device and a NumPy mirror can reproduce it.
    """
    state = wp.rand_init(seed, step)
    u1 = wp.randf(state)
    u2 = wp.randf(state)
    r = wp.sqrt(type(like)(-2.0) * wp.log(type(like)(1.0) - type(like)(u1)))
    two_pi = type(like)(2.0) * wp.acos(type(like)(-1.0))  # a float literal would be float32
    return r * wp.cos(two_pi * type(like)(u2))


#: The threads' meeting in native code (:data:`MEET_SNIPPET`): spin this many rounds (≈ 30 ns each on
#: the 2-core AMD EPYC VM this was measured on, so ≈ 0.12 ms) before sleeping on a futex.  A thread woken
#: from a futex there takes ≈ 0.2 ms, a spinning one ≈ 0.1 µs, and the threads of one step arrive within
#: a few tens of µs of each other; a thread that spins past this is waiting for one the system put off,
#: and gives its core up
MEET_SPIN = 4096
#: int32 slots of a meeting's state: arrivals, generation, sleepers, stop
MEET_SLOTS = 4

MEET_SNIPPET = r"""
int* c = (int*)meeting.data;  // arrivals, generation, sleepers, stop
if (parties <= 1) return __atomic_load_n(c + 3, __ATOMIC_ACQUIRE) ? -1 : 0;
typedef long (*syscall_fn)(long, ...);
const int g = __atomic_load_n(c + 1, __ATOMIC_ACQUIRE);  // cannot move on before this thread arrives
if (__atomic_add_fetch(c, 1, __ATOMIC_ACQ_REL) == parties) {
    __atomic_store_n(c, 0, __ATOMIC_RELAXED);  // before the new generation lets anyone arrive again
    __atomic_store_n(c + 1, (int)((unsigned)g + 1u), __ATOMIC_SEQ_CST);  // wraps, defined
    if (__atomic_load_n(c + 2, __ATOMIC_SEQ_CST) > 0)
        ((syscall_fn)sysfn)((long)futex, c + 1, 129L /* FUTEX_WAKE_PRIVATE */, 0x7fffffffL, 0L, 0L, 0L);
    return __atomic_load_n(c + 3, __ATOMIC_ACQUIRE) ? -1 : 0;
}
for (int i = 0; i < spin; ++i) {
    if (__atomic_load_n(c + 1, __ATOMIC_ACQUIRE) != g) return __atomic_load_n(c + 3, __ATOMIC_ACQUIRE) ? -1 : 0;
    if (__atomic_load_n(c + 3, __ATOMIC_ACQUIRE)) return -1;
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __builtin_arm_yield();
#endif
}
struct { long sec; long nsec; } limit = {0, 10000000L};  // a lost wake costs 10 ms, not a hang
__atomic_add_fetch(c + 2, 1, __ATOMIC_SEQ_CST);
while (__atomic_load_n(c + 1, __ATOMIC_SEQ_CST) == g && !__atomic_load_n(c + 3, __ATOMIC_ACQUIRE))
    ((syscall_fn)sysfn)((long)futex, c + 1, 128L /* FUTEX_WAIT_PRIVATE */, (long)g, &limit, 0L, 0L);
__atomic_sub_fetch(c + 2, 1, __ATOMIC_SEQ_CST);
return __atomic_load_n(c + 3, __ATOMIC_ACQUIRE) ? -1 : 0;
"""


@wp.func_native(MEET_SNIPPET)
def meet(meeting: wp.array(dtype=wp.int32), parties: int, spin: int, sysfn: wp.int64, futex: int) -> int:
    """Wait until ``parties`` threads have arrived at this meeting (a barrier of atomics: spin ``spin``
    rounds, then sleep on a futex through ``sysfn``, the C library's ``syscall``, with the futex call's
    number ``futex``).  Returns 0, or −1 once a thread has set the stop slot (``meeting[3]``)."""
    ...


CLAIM_SNIPPET = r"""
long long* c = (long long*)claims.data + slot;
long long v = __atomic_load_n(c, __ATOMIC_RELAXED);
while (v < base + n) {
    if (__atomic_compare_exchange_n(c, &v, v + 1, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) return (int)(v - base);
}
return -1;
"""


@wp.func_native(CLAIM_SNIPPET)
def claim(claims: wp.array(dtype=wp.int64), slot: int, base: wp.int64, n: wp.int64) -> int:
    """The next of ``n`` items of counter ``claims[slot]`` in the round that began at count ``base``
    (0 … n − 1), or −1 when all n are taken: the count goes up by one a claim and never past
    ``base + n``, so round g of a counter whose rounds all hold n items begins at g · n."""
    ...


def step_kernels(
    L: int, laplacian: int, advection: int, precision: str, h_sum: str = "float", cpu: bool = False
) -> dict:
    """The per-cell kernels for one subdomain side, stencil pair, precision and h accumulation.

    Parameters
    ----------
    L : subdomain side [sites]
    laplacian : 9 (isotropic 9-point) or 5 (5-point)
    advection : 3 (third-order upwind) or 2 (central)
    precision : "float32" or "float64"
    h_sum : "float" (h in the working precision, float atomics) or "fixed" (int64 counts of
        ``H_QUANTUM``, integer atomics: order-independent)
    cpu : the CPU kernels (:func:`_cpu_kernels`: one thread per cell, row loops the compiler
        vectorises, h gathered by box rows) instead of the CUDA path's thread blocks; for CPU
        launches of one lane per block (cooperative CPU blocks run the CUDA kernels)

    Returns
    -------
    dict with the kernels ``update``, ``predict``, ``correct`` and ``measure``, each
    launched tiled over (B, N) with one thread block per cell, and ``LP``, the side of
    the stored (padded) subdomain buffer; with ``cpu`` the kernels ``update``, ``area_step``
    (both passes of the area-implicit step), ``measure`` and ``gather`` of :func:`_cpu_kernels`
    instead.  They live in a module of their own (``warp_pf_step_L{L}_{laplacian}{advection}_{precision}``,
    ``…_hfixed`` for fixed-point h, ``…_cpu`` for the CPU kernels), compiled on first use.
    """
    return _step_kernels(int(L), int(laplacian), int(advection), str(precision), str(h_sum), cpu=bool(cpu))


@functools.cache
def _step_kernels(
    L: int, laplacian: int, advection: int, precision: str, h_sum: str, fault: str | None = None, cpu: bool = False
) -> dict:
    """:func:`step_kernels`, and with ``fault`` the same kernels with one of the planted lane bugs the
    cooperative-block tests build (tests/lane_faults.py, a module of its own each; never the simulator's);
    the faults are planted in the CUDA kernels' lanes, which the CPU kernels (``cpu``) do not have."""
    if h_sum not in ("float", "fixed"):
        raise ValueError(f"h_sum = {h_sum!r}: allowed 'float' or 'fixed'")
    if cpu and fault is not None:
        raise ValueError("the planted lane faults are in the CUDA kernels' lanes: cpu = True has none")
    s = _shared(L, laplacian, advection, precision, h_sum == "fixed", fault, cpu)
    if cpu:
        return {**_cpu_kernels(s), "Cells": s.Cells, "module": s.module, "LP": s.LP, "h_dtype": s.h_dtype, "cpu": True}
    predict, correct = _area_implicit(s)
    return {
        "update": _euler(s),
        "predict": predict,
        "correct": correct,
        "measure": _measure(s),
        "Cells": s.Cells,
        "module": s.module,
        "LP": s.LP,
        "h_dtype": s.h_dtype,
        "cpu": False,
    }


def _shared(
    L: int, laplacian: int, advection: int, precision: str, fixed: bool, fault=None, cpu: bool = False
) -> SimpleNamespace:
    """Compile-time constants, array types, the ``Cells`` struct and the helpers every scheme uses.

    The scheme builders unpack what they use into local names: Warp hashes a kernel by the
    functions and constants its closure holds, not by attributes of a Python object.
    """
    T = wp.float32 if precision == "float32" else wp.float64
    module = f"warp_pf_step_L{L}_{laplacian}{advection}_{precision}" + ("_hfixed" if fixed else "")
    module += f"_fault_{fault}" if fault else ""
    module += "_cpu" if cpu else ""
    s = SimpleNamespace(
        fault=fault,
        fixed=fixed,
        cpu=cpu,
        L=L,
        T=T,
        module=module,
        LP=layout.padded_side(L),  # stored row length: a multiple of 4 keeps rows 16-byte aligned
        NI=(L - 2 * HELD) ** 2,  # evolving sites
        MAXREG=64 if precision == "float32" else 96,  # 4 (float32) or 2 (float64) blocks of 256 threads per SM
        a1=wp.array(dtype=T),
        a2=wp.array2d(dtype=T),
        a3=wp.array3d(dtype=T),
        ha=wp.array(dtype=wp.int64) if fixed else wp.array(dtype=T),  # flat h buffers
        i1=wp.array(dtype=wp.int32),
        i2=wp.array2d(dtype=wp.int32),
        i3=wp.array3d(dtype=wp.int32),
        vec3=wp.types.vector(3, T),
        vec4=wp.types.vector(4, T),
        h_dtype=wp.int64 if fixed else T,
    )
    s.Cells = _cells_struct(s)
    vars(s).update(_rate_funcs(s, laplacian == 9, advection == 3))
    vars(s).update(_cell_funcs(s, L, fixed))
    vars(s).update(_quad_funcs(s))
    NI, stride_fault = s.NI, fault == "stride"

    @wp.func
    def sites_end(nb: int):
        """Where a lane's walk over the evolving sites ends (NI; a planted fault ends it early)."""
        if wp.static(stride_fault):
            return NI - nb + 1
        return NI

    s.sites_end = sites_end
    return s


def _cells_struct(s: SimpleNamespace):
    a1, a2, a3, i1, i3 = s.a1, s.a2, s.a3, s.i1, s.i3

    class Cells:
        """Per-cell state (B, N, …) that a step reads and a cell's finish writes, and the health limits."""

        offset: i3  # global (x, y) of each stored subdomain's site (0, 0), unwrapped
        shift: i3  # pending re-centring shift (x, y)
        com: a3  # centre of mass in the subdomain [sites]
        theta: a2  # propulsion angle [rad]
        sums: a3  # N_SUMS per-cell reductions of the latest fields (S_AREA)
        status: i1  # per replica: OK or the failure code
        fail_step: i1  # per replica: the step it failed at (NO_FAIL)
        border_max: a1  # per replica: largest |φ| seen on a last evolving ring
        recentre: float  # re-centre beyond this drift [sites]
        border_tol: float  # stop past this |φ| on the last evolving ring
        area_lo: float  # stop when ∫φ²/A0 leaves [area_lo, area_hi]
        area_hi: float
        if s.cpu:
            # the CPU kernels' per-cell results of a step, read by ``gather``: what the cell adds to h
            # and to its replica's health (CELL_FROZEN, CELL_UNFINISHED or the finish's code), and its
            # border maximum
            code: s.i2
            border: a2

    return wp.struct(Cells, module=s.module)


def _rate_funcs(s: SimpleNamespace, nine: bool, upwind: bool) -> dict:
    """The right-hand side of the update: stencil weights, local rate, the area coefficient."""
    T, a2, vec4, LP = s.T, s.a2, s.vec4, s.LP
    vec5 = wp.types.vector(5, T)
    vec10 = wp.types.vector(10, T)

    if s.cpu:
        a1 = s.a1

        @wp.func
        def read(t: a1, i: int, c: int):
            """φ at row i, column c of a flat field buffer (rows of LP sites, read in place)."""
            return t[(i * LP + c) & 0x7FFFFFFF]  # never negative: the sign bit cleared drops Warp's wrap

    else:

        @wp.func
        def read(t: Any, i: int, c: int):
            """φ at staged row i, column c of a shared-memory tile."""
            # wp.tile_extract, not t[i]: subscripts wrap negative runtime indices, instructions per
            # read that cannot matter here
            return wp.tile_extract(t, i, c)

    @wp.func
    def weights(v: T, dt: T):
        """Advection weights (offsets −2..+2 along one axis) of −Δt v ∂φ, for velocity v."""
        zero = T(0.0)
        if wp.static(upwind):
            # third-order upwind-biased: (2φ₊₁ + 3φ − 6φ₋₁ + φ₋₂)/6 for v ≥ 0, mirrored for v < 0
            a = -dt * v / T(6.0)
            if v >= zero:
                return vec5(a, T(-6.0) * a, T(3.0) * a, T(2.0) * a, zero)
            return vec5(zero, T(-2.0) * a, T(-3.0) * a, T(6.0) * a, -a)
        c = T(0.5) * dt * v
        return vec5(zero, c, zero, -c, zero)

    @wp.func
    def stencil(t: Any, i: int, c: int, w: vec10):
        """Linear part Σ W φ of the update at staged row i, column c = j + PAD + shift_x."""
        # w: centre, x−1, x+1, y−1, y+1, x−2, x+2, y−2, y+2, diagonal
        total = (
            w[0] * read(t, i, c)
            + w[1] * read(t, i, c - 1)
            + w[2] * read(t, i, c + 1)
            + w[3] * read(t, i - 1, c)
            + w[4] * read(t, i + 1, c)
        )
        if wp.static(upwind):
            total += (
                w[5] * read(t, i, c - 2)
                + w[6] * read(t, i, c + 2)
                + w[7] * read(t, i - 2, c)
                + w[8] * read(t, i + 2, c)
            )
        if wp.static(nine):
            total += w[9] * (
                read(t, i - 1, c - 1) + read(t, i - 1, c + 1) + read(t, i + 1, c - 1) + read(t, i + 1, c + 1)
            )
        return total

    @wp.func
    def cell_weights(prm: a2, theta: a2, b: int, n: int):
        """The 13-point weights of Δt(−v·∇ + (K/γ)∇²) for cell n (uniform over its block)."""
        dt = prm[b, DT]
        v0 = prm[b, V0]
        vx = v0 * wp.cos(theta[b, n])
        vy = v0 * wp.sin(theta[b, n])
        k = dt * prm[b, INV_GAMMA] * prm[b, KAPPA]
        if wp.static(nine):
            # literals are float32 in Warp: divide by 6 rather than multiply by a rounded 1/6
            w_nn = T(4.0) * k / T(6.0)
            w_dg = k / T(6.0)
            w_c = T(-20.0) * k / T(6.0)
        else:
            w_nn = k
            w_dg = T(0.0)
            w_c = T(-4.0) * k
        ax = weights(vx, dt)
        ay = weights(vy, dt)
        return vec10(
            w_c + ax[2] + ay[2],
            w_nn + ax[1],
            w_nn + ax[3],
            w_nn + ay[1],
            w_nn + ay[3],
            ax[0],
            ax[4],
            ay[0],
            ay[4],
            w_dg,
        )

    @wp.func
    def local_coefficients(prm: a2, b: int):
        """The per-site coefficients of :func:`explicit`'s local rate (uniform over a replica)."""
        g = prm[b, DT] * prm[b, INV_GAMMA]
        phi0 = prm[b, PHI0]
        return vec4(g * prm[b, ALPHA], T(1.5) * phi0, T(0.5) * phi0 * phi0, T(2.0) * g * prm[b, EPS])

    @wp.func
    def explicit(t: Any, i: int, c: int, w: vec10, hh: T, lc: vec4):
        """φ at staged row i, column c, and φ − Δt(v·∇φ + μ/γ) without the area term.

        The local part of Δt μ/γ is α φ(φ² − 3/2 φ0 φ + φ0²/2) + 2ε φ (h − φ²), with
        ``lc`` = (Δt α/γ, 3/2 φ0, φ0²/2, 2 Δt ε/γ).
        """
        p = read(t, i, c)
        return p, p + stencil(t, i, c, w) - p * (lc[0] * (p * (p - lc[1]) + lc[2]) + lc[3] * (hh - p * p))

    @wp.func
    def area_coefficient(prm: a2, b: int):
        """Δt 4λ/(γ A0): the area term of Δt μ/γ is this times −φ (1 − ∫φ²/A0)."""
        return prm[b, DT] * prm[b, INV_GAMMA] * T(4.0) * prm[b, LAMBDA] / prm[b, AREA0]

    return {
        "cell_weights": cell_weights,
        "local_coefficients": local_coefficients,
        "explicit": explicit,
        "area_coefficient": area_coefficient,
    }


def _cell_funcs(s: SimpleNamespace, L: int, fixed: bool) -> dict:
    """A cell's frame and sites, staging, the h scatter and clearing, and the finish of a step."""
    T, LP, a2, a3, ha, i1, i2, i3, vec4 = s.T, s.LP, s.a2, s.a3, s.ha, s.i1, s.i2, s.i3, s.vec4
    Cells = s.Cells
    M = L - 2 * HELD  # evolving sites per row
    LAST = L - 1 - HELD  # the last evolving row and column
    C = 0.5 * (L - 1)  # subdomain centre, moments are taken about it

    @wp.func
    def unsigned(x: int):
        # Warp wraps negative array indices NumPy-style (a compare and an add per index, then a
        # sign-extended 64-bit multiply); clearing the sign bit of an index that is never negative
        # lets the compiler drop both
        return x & 0x7FFFFFFF

    @wp.func
    def wrapped(x: int, n: int):
        # x in [0, 2n): one conditional subtraction instead of a modulo per site
        if x >= n:
            return x - n
        return x

    @wp.func
    def site(k: int):
        """Subdomain site (i, j) of the k-th evolving site (row-major)."""
        r = k / M
        return HELD + r, HELD + k - r * M

    @wp.func
    def phi_origin(b: int, n: int, N: int):
        """Flat index, in the φ buffers, of subdomain site (0, 0) of cell n of replica b."""
        return (b * N + n) * LP * LP + PAD * LP + PAD

    @wp.func
    def h_base(box: wp.vec2i, b: int):
        """Flat index, in the h buffers, of site (0, 0) of replica b."""
        return b * box[1] * box[0]

    @wp.func
    def h_origin(offset: i3, box: wp.vec2i, b: int, n: int):
        """Where cell n of replica b lies in h: :func:`h_base` and the cell's offset (x, y)
        wrapped into the box."""
        return h_base(box, b), wrap(offset[b, n, 0], box[0]), wrap(offset[b, n, 1], box[1])

    @wp.func
    def h_index(box: wp.vec2i, hb: int, ox: int, oy: int, i: int, j: int):
        """Flat h index of subdomain site (i, j) of a cell at :func:`h_origin` (hb, ox, oy)."""
        return unsigned(hb + wrapped(oy + i, box[1]) * box[0] + wrapped(ox + j, box[0]))

    @wp.func
    def stage(rows: a2, b: int, n: int, N: int, si: int):
        """Rows PAD + si … PAD + si + L − 1 of the cell's stored buffer, in shared memory.

        ``rows`` is the (B·N·LP, LP) view of the buffer: whole, 16-byte aligned rows, so the
        copy is done in 128-bit loads.
        """
        return wp.tile_load(
            rows,
            shape=(L, LP),
            offset=((b * N + n) * LP + PAD + si, 0),
            storage="shared",
            bounds_check=False,
            aligned=True,
        )

    @wp.func
    def h_at(h: ha, hk: int):
        """h at flat index ``hk``, in the working precision."""
        if wp.static(fixed):
            return T(h[hk]) * T(H_QUANTUM)
        else:
            return h[hk]

    @wp.func
    def clear(h_zero: ha, hb: int, hn: int, n: int, N: int, lane: int, nb: int):
        """Block n's share of zeroing the replica's h buffer that the next step scatters into."""
        chunk = (hn + N - 1) / N
        k = lane
        while k < chunk:
            q = n * chunk + k
            if q < hn:
                if wp.static(fixed):
                    h_zero[unsigned(hb + q)] = wp.int64(0)
                else:
                    h_zero[unsigned(hb + q)] = T(0.0)
            k += nb

    @wp.func
    def begin(clock: i1, clock_out: i1, h_zero: ha, box: wp.vec2i, b: int, n: int, N: int, lane: int, nb: int):
        """Start of a step: the step count (advanced in the next clock buffer) and the h clearing."""
        step = clock[0]
        if b == 0 and n == 0 and lane == 0:
            clock_out[0] = step + 1
        clear(h_zero, h_base(box, b), box[1] * box[0], n, N, lane, nb)
        return step

    @wp.func
    def frozen(status: i1, fail_step: i1, b: int, step: int):
        # stopped in an earlier step; a failure found during this step takes effect from the next
        return status[b] != 0 and fail_step[b] < step

    @wp.func
    def drop_shift(shift: i3, b: int, n: int):
        shift[b, n, 0] = 0
        shift[b, n, 1] = 0

    @wp.func
    def flushed(v: T):
        if wp.abs(v) < T(FLUSH):
            return T(0.0)
        return v

    ivec4 = wp.types.vector(4, wp.int64)
    Acc = ivec4 if fixed else vec4  # a lane's running (Σφ², Σφ, Σ(j − C)φ, Σ(i − C)φ)

    @wp.func
    def acc_zero():
        if wp.static(fixed):
            return ivec4(wp.int64(0), wp.int64(0), wp.int64(0), wp.int64(0))
        else:
            return vec4(T(0.0), T(0.0), T(0.0), T(0.0))

    HT = s.h_dtype  # what a site adds to h: φ² (float h) or its count of H_QUANTUM (fixed-point h)

    @wp.func
    def h_term(v: T):
        """What a site of field value v adds to h: v², or with fixed-point h its int64 count of H_QUANTUM."""
        if wp.static(fixed):
            # non-negative, and at most H_CAP / H_QUANTUM = 2⁴⁸ (a NaN becomes H_CAP: fmin)
            return wp.int64(wp.round(wp.min(v * v, T(H_CAP)) * T(H_SCALE)))
        else:
            return v * v

    @wp.func
    def fixed_terms(i: int, j: int, v: T, v2: HT):
        """Site (i, j)'s (φ², φ, (j − C)φ, (i − C)φ) in counts, with fixed-point h: φ² of H_QUANTUM (``v2``),
        φ of M_QUANTUM, the moments of M_QUANTUM / 2."""
        # |φ| capped at √H_CAP = 16: at most 2²⁸ counts, an int32; times the integer weights 2(j − C)
        # as one widening 32 × 32 → 64-bit multiply each
        cv = int(wp.round(wp.clamp(v, T(-PHI_CAP), T(PHI_CAP)) * T(M_SCALE)))
        wv = wp.int64(cv)
        return ivec4(v2, wv, wv * wp.int64(2 * j - (L - 1)), wv * wp.int64(2 * i - (L - 1)))

    @wp.func
    def add_sums(i: int, j: int, v: T, v2: HT, acc: Acc, border: T):
        """Add site (i, j) of value v (h term ``v2``, :func:`h_term`) to a thread's
        (Σφ², Σφ, Σ(j − C)φ, Σ(i − C)φ) and border maximum.

        With fixed-point h the four sums are int64 counts too (φ² of H_QUANTUM, φ of
        M_QUANTUM, the moments of M_QUANTUM / 2), so a block's totals do not depend on how
        its sites are split over lanes: the same bits at every block size."""
        border_out = border
        if i == HELD or j == HELD or i == LAST or j == LAST:
            border_out = wp.max(border, wp.abs(v))
        if wp.static(fixed):
            return acc + fixed_terms(i, j, v, v2), border_out
        else:
            return acc + vec4(v2, v, T(float(j) - C) * v, T(float(i) - C) * v), border_out

    @wp.func
    def tally(h_out: ha, hk: int, i: int, j: int, v: T, acc: Acc, border: T):
        """Scatter φ² of site (i, j) into h (flat index ``hk``); add it to this thread's sums
        (:func:`add_sums`)."""
        v2 = h_term(v)
        wp.atomic_add(h_out, hk, v2)
        return add_sums(i, j, v, v2, acc, border)

    @wp.func
    def totals(acc: Acc):
        """A block's sums in the working precision (fixed point: converted once, after the exact sum)."""
        if wp.static(fixed):
            return vec4(
                T(acc[0]) * T(H_QUANTUM), T(acc[1]) * T(M_QUANTUM), T(acc[2]) * T(M_HALF), T(acc[3]) * T(M_HALF)
            )
        else:
            return acc

    fault, cpu = s.fault, s.cpu

    @wp.func
    def block_sums(acc: Acc, border: T, sums: a3, b: int, n: int, lane: int):
        """The block's totals of the lanes' :func:`tally` values (what ``finish`` reads on lane 0)."""
        if wp.static(fault == "reduction"):
            return totals(acc), border
        if wp.static(fault == "barrier"):
            for c in range(4):
                wp.atomic_add(sums, b, n, 1 + c, acc[c])
            wp.atomic_max(sums, b, n, 5, border)
            tot = vec4(sums[b, n, 1], sums[b, n, 2], sums[b, n, 3], sums[b, n, 4])
            bmax = sums[b, n, 5]
            if lane == 0:
                for c in range(5):
                    sums[b, n, 1 + c] = T(0.0)
            return tot, bmax
        # one reduction for the four sums, one for the border maximum
        return totals(wp.tile_sum(wp.tile(acc, preserve_type=True))[0]), wp.tile_max(wp.tile(border))[0]

    @wp.func
    def finish(b: int, n: int, step: int, acc: vec4, border: T, advance: bool, prm: a2, cell_seed: i2, cells: Cells):
        """On the cell's new fields: area, health check, centre of mass, re-centring, angle noise.

        ``acc`` and ``border`` are the block's :func:`tally` totals; ``step`` is the step just
        completed (the noise key and the failure step).
        """
        offset = cells.offset
        shift = cells.shift
        com = cells.com
        theta = cells.theta
        sums = cells.sums
        status = cells.status
        fail_step = cells.fail_step
        border_max = cells.border_max
        recentre, border_tol, area_lo, area_hi = cells.recentre, cells.border_tol, cells.area_lo, cells.area_hi
        area = acc[0]
        mass = acc[1]
        # the noise is drawn before the checks (wasted on a failing cell): in this order ptxas keeps
        # update_cells at 40 B of stack, 104–112 B in float32 otherwise (python -m warp_pf.kernel_stats)
        noise = T(0.0)
        if advance:
            noise = gauss(cell_seed[b, n], step, T(0.0))
        sums[b, n, S_AREA] = area
        if wp.static(cpu):
            # the replica's border maximum and health are gathered after the step (``gather``): the
            # cells of one replica may be finished by several CPU threads at once
            cells.border[b, n] = border
        else:
            wp.atomic_max(border_max, b, border)
        ratio = area / prm[b, AREA0]
        code = OK
        if not wp.isfinite(area) or not wp.isfinite(mass):
            code = NON_FINITE
        elif border > T(border_tol):
            code = LEFT_SUBDOMAIN
        elif ratio < T(area_lo) or ratio > T(area_hi):
            code = AREA_RUNAWAY
        if wp.static(cpu):
            cells.code[b, n] = code
        if code != OK:
            if wp.static(not cpu):
                # fail_step first: a block that sees the status also sees a step ≤ this one
                wp.atomic_min(fail_step, b, step)
                wp.atomic_max(status, b, code)
            drop_shift(shift, b, n)
            return
        if advance:
            theta[b, n] = theta[b, n] + wp.sqrt(T(2.0) * prm[b, DR] * prm[b, DT]) * noise
        # first moments are about the subdomain centre
        dx = acc[2] / mass
        dy = acc[3] / mass
        sx = 0
        sy = 0
        if wp.abs(dx) > T(recentre):
            sx = wp.clamp(int(wp.round(dx)), -PAD, PAD)
        if wp.abs(dy) > T(recentre):
            sy = wp.clamp(int(wp.round(dy)), -PAD, PAD)
        shift[b, n, 0] = sx
        shift[b, n, 1] = sy
        offset[b, n, 0] = offset[b, n, 0] + sx
        offset[b, n, 1] = offset[b, n, 1] + sy
        com[b, n, 0] = T(C) + dx - T(float(sx))
        com[b, n, 1] = T(C) + dy - T(float(sy))

    return {
        "unsigned": unsigned,
        "site": site,
        "phi_origin": phi_origin,
        "h_origin": h_origin,
        "h_index": h_index,
        "stage": stage,
        "h_at": h_at,
        "begin": begin,
        "frozen": frozen,
        "drop_shift": drop_shift,
        "flushed": flushed,
        "acc_zero": acc_zero,
        "tally": tally,
        "h_term": h_term,
        "add_sums": add_sums,
        "fixed_terms": fixed_terms,
        "totals": totals,
        "wrapped": wrapped,
        "h_base": h_base,
        "block_sums": block_sums,
        "finish": finish,
    }


def _euler(s: SimpleNamespace):
    """``update``: one forward-Euler step, one launch."""
    T, LP, NI, MAXREG, module = s.T, s.LP, s.NI, s.MAXREG, s.module
    a1, a2, ha, i1, i2, Cells = s.a1, s.a2, s.ha, s.i1, s.i2, s.Cells
    begin, phi_origin, h_origin, stage, frozen, site, unsigned, drop_shift = (
        s.begin, s.phi_origin, s.h_origin, s.stage, s.frozen, s.site, s.unsigned, s.drop_shift
    )  # fmt: skip
    local_coefficients, cell_weights, area_coefficient = s.local_coefficients, s.cell_weights, s.area_coefficient
    h_index, h_at, explicit, flushed, tally, block_sums, finish = (
        s.h_index, s.h_at, s.explicit, s.flushed, s.tally, s.block_sums, s.finish
    )  # fmt: skip
    sites_end, acc_zero = s.sites_end, s.acc_zero

    @wp.kernel(enable_backward=False, cuda_max_registers=MAXREG, module=module, name="update_cells")
    def update(
        rows: a2,
        h: ha,
        prm: a2,
        cell_seed: i2,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        h_out: ha,
        h_zero: ha,
        clock_out: i1,
        cells: Cells,
    ):
        """One forward-Euler step of one cell per thread block, and everything that follows from it.

        Every term uses the previous step's fields (``phi``, ``h``, the area in ``sums``);
        φ² is scattered into ``h_out``, ``h_zero`` is cleared for the next step.  ``phi*`` and
        ``h*`` are the flat views of the (B, N, LP, LP) and (B, Ly, Lx) buffers (LP ≥ L + 2 PAD);
        ``box`` = (Lx, Ly).
        """
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        shift = cells.shift
        sums = cells.sums
        N = sums.shape[1]
        step = begin(clock, clock_out, h_zero, box, b, n, N, lane, nb)
        out0 = phi_origin(b, n, N)
        t = stage(rows, b, n, N, shift[b, n, 1])
        cs = PAD + shift[b, n, 0]
        if frozen(cells.status, cells.fail_step, b, step):
            # keep the fields, translated by a shift set in the failing step, and drop the shift
            k = lane
            while k < NI:
                i, j = site(k)
                phi_out[unsigned(out0 + i * LP + j)] = wp.tile_extract(t, i, j + cs)
                k += nb
            if lane == 0:
                drop_shift(shift, b, n)
            return
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        lc = local_coefficients(prm, b)
        w = cell_weights(prm, cells.theta, b, n)
        garea = area_coefficient(prm, b) * (T(1.0) - sums[b, n, S_AREA] / prm[b, AREA0])
        acc = acc_zero()
        border = T(0.0)
        k = lane
        end = sites_end(nb)
        while k < end:
            i, j = site(k)
            hk = h_index(box, hb, ox, oy, i, j)
            p, a = explicit(t, i, j + cs, w, h_at(h, hk), lc)
            v = flushed(a + garea * p)
            phi_out[unsigned(out0 + i * LP + j)] = v
            acc, border = tally(h_out, hk, i, j, v, acc, border)
            k += nb
        tot, bmax = block_sums(acc, border, cells.sums, b, n, lane)
        if lane == 0:
            finish(b, n, step, tot, bmax, True, prm, cell_seed, cells)

    return update


def _quad_funcs(s: SimpleNamespace) -> dict:
    """The area-implicit step's per-cell quadratic sums and the new area deficit they give."""
    T, a3, vec3, fixed = s.T, s.a3, s.vec3, s.fixed
    ivec3 = wp.types.vector(3, wp.int64)
    Sq = ivec3 if fixed else vec3

    @wp.func
    def quad_zero():
        if wp.static(fixed):
            return ivec3(wp.int64(0), wp.int64(0), wp.int64(0))
        else:
            return vec3(T(0.0), T(0.0), T(0.0))

    @wp.func
    def quad_terms(a: T, p: T, coef: T):
        """A site's (a², ab, b²) with b = coef φ; with fixed-point h the int64 counts of H_QUANTUM
        of (a², aφ, φ²) (a and φ capped at ±16), which :func:`quad_totals` scales by coef."""
        if wp.static(fixed):
            qa = wp.clamp(a, T(-PHI_CAP), T(PHI_CAP))
            qp = wp.clamp(p, T(-PHI_CAP), T(PHI_CAP))
            return ivec3(
                wp.int64(wp.round(qa * qa * T(H_SCALE))),
                wp.int64(wp.round(qa * qp * T(H_SCALE))),
                wp.int64(wp.round(qp * qp * T(H_SCALE))),
            )
        else:
            bb = coef * p
            return vec3(a * a, a * bb, bb * bb)

    @wp.func
    def quad_totals(sq: Sq, coef: T):
        if wp.static(fixed):
            q = T(H_QUANTUM)
            return vec3(T(sq[0]) * q, coef * (T(sq[1]) * q), coef * coef * (T(sq[2]) * q))
        else:
            return sq

    @wp.func
    def deficit(quad: a3, b: int, n: int, A0: T):
        """The new area deficit x = 1 − Σφ_new²/A0 with φ_new = a + b x: the root of
        Σ(a + b x)² = A0 (1 − x) near the old deficit, in the cancellation-free form."""
        qa = quad[b, n, 2] / A0
        qb = T(1.0) + T(2.0) * quad[b, n, 1] / A0
        qc = quad[b, n, 0] / A0 - T(1.0)
        disc = wp.max(qb * qb - T(4.0) * qa * qc, T(0.0))
        return -T(2.0) * qc / (qb + wp.sqrt(disc))

    return {"quad_zero": quad_zero, "quad_terms": quad_terms, "quad_totals": quad_totals, "deficit": deficit}


def _area_implicit(s: SimpleNamespace):
    """``predict`` and ``correct``: the area-implicit step, two launches."""
    T, LP, NI, MAXREG, module = s.T, s.LP, s.NI, s.MAXREG, s.module
    a1, a2, a3, ha, i1, i2, Cells = s.a1, s.a2, s.a3, s.ha, s.i1, s.i2, s.Cells
    begin, phi_origin, h_origin, stage, frozen, site, unsigned, drop_shift = (
        s.begin, s.phi_origin, s.h_origin, s.stage, s.frozen, s.site, s.unsigned, s.drop_shift
    )  # fmt: skip
    local_coefficients, cell_weights, area_coefficient = s.local_coefficients, s.cell_weights, s.area_coefficient
    h_index, h_at, explicit, flushed, tally, block_sums, finish = (
        s.h_index, s.h_at, s.explicit, s.flushed, s.tally, s.block_sums, s.finish
    )  # fmt: skip
    acc_zero = s.acc_zero
    quad_zero, quad_terms, quad_totals, deficit = s.quad_zero, s.quad_terms, s.quad_totals, s.deficit

    @wp.kernel(enable_backward=False, cuda_max_registers=MAXREG, module=module, name="predict_cells")
    def predict(rows: a2, h: ha, prm: a2, clock: i1, box: wp.vec2i, cells: Cells, phi_out: a1, quad: a3):
        """Pass 1: every term but the area term, explicitly.

        Writes the predictor a = φ − Δt(v·∇φ + μ_rest/γ) and the per-cell sums
        Σa², Σab, Σb² with b = Δt (4λ/(γ A0)) φ, from which :func:`correct`
        solves for the new area deficit.
        """
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        shift = cells.shift
        N = quad.shape[1]
        t = stage(rows, b, n, N, shift[b, n, 1])
        if frozen(cells.status, cells.fail_step, b, clock[0]):
            return
        out0 = phi_origin(b, n, N)
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        cs = PAD + shift[b, n, 0]
        lc = local_coefficients(prm, b)
        w = cell_weights(prm, cells.theta, b, n)
        coef = area_coefficient(prm, b)
        sq = quad_zero()
        k = lane
        while k < NI:
            i, j = site(k)
            p, a = explicit(t, i, j + cs, w, h_at(h, h_index(box, hb, ox, oy, i, j)), lc)
            phi_out[unsigned(out0 + i * LP + j)] = a
            sq = sq + quad_terms(a, p, coef)
            k += nb
        tq = quad_totals(wp.tile_sum(wp.tile(sq, preserve_type=True))[0], coef)
        if lane == 0:
            quad[b, n, 0] = tq[0]
            quad[b, n, 1] = tq[1]
            quad[b, n, 2] = tq[2]

    @wp.kernel(enable_backward=False, cuda_max_registers=MAXREG, module=module, name="correct_cells")
    def correct(
        phi: a1,
        prm: a2,
        cell_seed: i2,
        quad: a3,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        h_out: ha,
        h_zero: ha,
        clock_out: i1,
        cells: Cells,
    ):
        """Pass 2: φ_new = a + b x with the new deficit x, then scatter, reductions and the
        cell's finish as in ``update``."""
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        shift = cells.shift
        N = quad.shape[1]
        step = begin(clock, clock_out, h_zero, box, b, n, N, lane, nb)
        out0 = phi_origin(b, n, N)
        src0 = out0 + shift[b, n, 1] * LP + shift[b, n, 0]  # the old field, translated by the pending shift
        if frozen(cells.status, cells.fail_step, b, step):
            k = lane
            while k < NI:
                i, j = site(k)
                phi_out[unsigned(out0 + i * LP + j)] = phi[unsigned(src0 + i * LP + j)]
                k += nb
            if lane == 0:
                drop_shift(shift, b, n)
            return
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        acc = acc_zero()
        border = T(0.0)
        x = area_coefficient(prm, b) * deficit(quad, b, n, prm[b, AREA0])
        k = lane
        while k < NI:
            i, j = site(k)
            q = i * LP + j
            o = unsigned(out0 + q)
            old = phi[unsigned(src0 + q)]  # loaded first: a shorter site loop (kernel_stats)
            v = flushed(phi_out[o] + x * old)
            phi_out[o] = v
            acc, border = tally(h_out, h_index(box, hb, ox, oy, i, j), i, j, v, acc, border)
            k += nb
        tot, bmax = block_sums(acc, border, cells.sums, b, n, lane)
        if lane == 0:
            finish(b, n, step, tot, bmax, True, prm, cell_seed, cells)

    return predict, correct


def _measure(s: SimpleNamespace):
    """``measure``: reductions, h and the finish of a given state, no step."""
    T, LP, NI, MAXREG, module = s.T, s.LP, s.NI, s.MAXREG, s.module
    a1, a2, ha, i1, i2, Cells = s.a1, s.a2, s.ha, s.i1, s.i2, s.Cells
    phi_origin, h_origin, site, unsigned, h_index, tally, block_sums, finish = (
        s.phi_origin, s.h_origin, s.site, s.unsigned, s.h_index, s.tally, s.block_sums, s.finish
    )  # fmt: skip
    acc_zero = s.acc_zero

    @wp.kernel(enable_backward=False, cuda_max_registers=MAXREG, module=module, name="measure_cells")
    def measure(phi: a1, prm: a2, cell_seed: i2, clock: i1, box: wp.vec2i, h_out: ha, cells: Cells):
        """Reductions, ``h`` and the cells' finish (no noise) of a given state (initialisation)."""
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        N = cells.sums.shape[1]
        out0 = phi_origin(b, n, N)
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        acc = acc_zero()
        border = T(0.0)
        k = lane
        while k < NI:
            i, j = site(k)
            v = phi[unsigned(out0 + i * LP + j)]
            acc, border = tally(h_out, h_index(box, hb, ox, oy, i, j), i, j, v, acc, border)
            k += nb
        tot, bmax = block_sums(acc, border, cells.sums, b, n, lane)
        if lane == 0 and cells.status[b] == 0:
            finish(b, n, clock[0], tot, bmax, False, prm, cell_seed, cells)

    return measure


def _cpu_kernels(s: SimpleNamespace) -> dict:
    """The step on the CPU: one thread per cell, the site loop as row loops the compiler vectorises.

    The CUDA kernels' shape costs a CPU thread more than their arithmetic: a shared-memory copy of
    the cell's rows, a division and two conditional wraps per site to find (i, j) and the h index,
    and the h scatter, whose read-modify-write of an address only known at run time keeps the loop
    scalar.  Here a cell's evolving sites are walked row by row, reading φ in place through the
    pending shift.  A row is updated in one loop without reductions, which LLVM vectorises (Warp
    compiles CPU kernels with ``-march=native``: 4 float64 or 8 float32 sites an instruction on
    AVX2), in whole vectors (see RUN below), reading h from a contiguous run (in place, or the
    row's two runs copied where the box edge splits it); then summed in a second, scalar loop over
    the row just written (the float sums in site order, as one CUDA lane adds them).

    h is not scattered by the cells: ``gather`` sums the cells' new φ² into the next h by box rows,
    in cell order, after all cells are done — the same additions in the same order at every site as
    the one-lane scatter, bit for bit, and split over rows (and replicas) instead of over cells, so
    several threads can run one replica at once with no two writing one site.  It also folds each
    cell's border maximum and health code (``Cells.code``, ``Cells.border``) into its replica's.

    Kernels, launched 1-D with ``wp.launch`` (block_dim 1): ``update`` (forward Euler), ``area_step``
    (both passes of the area-implicit step, per cell) and ``measure``, each over cells ``k0 …`` of the
    flat (B·N) order, then ``gather`` over tasks ``t0 …`` of the flat (B, bands) order, a task being
    rows ``band · Ly / bands …`` of one replica.  A step is a cell kernel over every cell, then
    ``gather`` over every task; the ranges let several threads split either launch.
    """
    T, L, LP, module, fixed = s.T, s.L, s.LP, s.module, s.fixed
    a1, a2, a3, ha, i1, i2, vec4, Cells = s.a1, s.a2, s.a3, s.ha, s.i1, s.i2, s.vec4, s.Cells
    phi_origin, h_origin, h_base, frozen, unsigned, drop_shift, wrapped = (
        s.phi_origin, s.h_origin, s.h_base, s.frozen, s.unsigned, s.drop_shift, s.wrapped
    )  # fmt: skip
    local_coefficients, cell_weights, area_coefficient = s.local_coefficients, s.cell_weights, s.area_coefficient
    h_at, explicit, flushed, h_term, fixed_terms, totals, finish, acc_zero = (
        s.h_at, s.explicit, s.flushed, s.h_term, s.fixed_terms, s.totals, s.finish, s.acc_zero
    )  # fmt: skip
    quad_zero, quad_terms, quad_totals, deficit = s.quad_zero, s.quad_terms, s.quad_totals, s.deficit
    LAST = L - 1 - HELD
    C = 0.5 * (L - 1)  # subdomain centre, moments are taken about it
    # A whole row in whole vectors: the evolving sites rounded up to 8 (AVX2 vectors of float32, two of
    # float64), so that the row loop has a constant trip count and no scalar remainder (5 float32 sites
    # of 37 otherwise, as long as the 32 in vectors).  The sites past the last evolving column (held
    # ring and margin, which stay 0) are computed, discarded and zeroed again; possible where every
    # read and write of the longer row stays inside the stored row (the input read 2 + PAD columns
    # right of the site).  h is read in place where the whole row's h columns do not wrap (ox + FIT ≤
    # Lx), else from a copy of the row's two runs in the spare h buffer (the one no kernel of this step
    # reads: the last step's, which the next step's gather overwrites), at RUN_END sites a cell.
    RUN = -(-(L - 2 * HELD) // 8) * 8
    ROWS = 2 * PAD + HELD + RUN + 2 <= LP  # whole rows possible
    FIT = HELD + RUN if ROWS else 2**30  # ox + FIT ≤ Lx: whole rows reading h in place (2**30: never)
    # END: a name, not an expression, in range(): a constant loop, which Warp leaves rolled (37 > max_unroll),
    # makes a kernel a candidate for Warp's CPU specialisation of contiguous 1-D arrays (unit strides known)
    END = LAST + 1
    RUN_END = HELD + RUN
    HT = s.h_dtype
    vec10 = wp.types.vector(10, T)
    ivec3 = wp.types.vector(3, wp.int64)
    ivec4 = wp.types.vector(4, wp.int64)
    Sq = ivec3 if fixed else s.vec3
    Acc = ivec4 if fixed else vec4

    @wp.func
    def split(ox: int, Lx: int):
        """The first subdomain column j whose box column ox + j wraps past Lx (LAST + 1: none does)."""
        return wp.clamp(Lx - ox, HELD, LAST + 1)

    @wp.func
    def unit(a: a1):
        """``a`` viewed with its unit stride known to the compiler.  Warp's CPU launch knows it only for a
        kernel's own 1-D arguments, and only in code inlined into the kernel: the cell and task functions
        below, called from a kernel and from a thread's drive (:func:`_drive`), view their buffers so
        themselves, which keeps their row loops in vectors wherever they are compiled."""
        return wp.array(ptr=a.ptr, shape=(a.shape[0],), dtype=T)

    @wp.func
    def unit_h(a: ha):
        """An h buffer viewed as :func:`unit` views φ."""
        return wp.array(ptr=a.ptr, shape=(a.shape[0],), dtype=HT)

    # the row helpers walk j in while loops: Warp's range() in a function is an iterator object whose
    # loops LLVM does not vectorise

    @wp.func
    def copy_row(phi: a1, src: int, phi_out: a1, o: int):
        j = int(HELD)
        while j < END:
            phi_out[unsigned(o + j)] = phi[unsigned(src + j)]
            j += 1

    @wp.func
    def explicit_run(
        phi: a1, h: ha, phi_out: a1, r: int, cs: int, o: int, hq: int, j0: int, j1: int, w: vec10, lc: vec4, garea: T
    ):
        """Sites j0 … j1 − 1 of staged row r (input columns j + cs) after the forward-Euler step: φ_out at
        o + j, h read at hq + j."""
        # LLVM vectorises this loop (4 float64 or 8 float32 sites at a time) and ends it with the sites past
        # the last whole vector one by one (hence RUN); doing the run's last vector's sites again instead is
        # slower: LLVM keeps a loop of a constant 4 iterations scalar
        j = int(j0)
        while j < j1:
            p, a = explicit(phi, r, j + cs, w, h_at(h, unsigned(hq + j)), lc)
            phi_out[unsigned(o + j)] = flushed(a + garea * p)
            j += 1

    @wp.func
    def predict_run(
        phi: a1, h: ha, phi_out: a1, r: int, cs: int, o: int, hq: int, j0: int, j1: int, w: vec10, lc: vec4
    ):
        """As :func:`explicit_run` without the area term: the area-implicit predictor a, unflushed."""
        j = int(j0)
        while j < j1:
            p, a = explicit(phi, r, j + cs, w, h_at(h, unsigned(hq + j)), lc)
            phi_out[unsigned(o + j)] = a
            j += 1

    @wp.func
    def copy_h(h: ha, hq: int, j0: int, j1: int, spare: ha, sq: int):
        """h at hq + j into spare at sq + j, for j0 ≤ j < j1."""
        j = int(j0)
        while j < j1:
            spare[unsigned(sq + j)] = h[unsigned(hq + j)]
            j += 1

    @wp.func
    def zero_tail(phi_out: a1, o: int):
        """The columns a whole-vector row wrote past the last evolving one, zero again."""
        for j in range(END, RUN_END):
            phi_out[unsigned(o + j)] = T(0.0)

    @wp.func
    def row_sums(phi_out: a1, o: int, i: int, acc: Acc, border: T):
        """Row i's sites (at o + j) added to the cell's sums and border maximum, each in site order:
        the CUDA :func:`add_sums` of one lane, in two loops (the border only on the ring's sites)."""
        tot = acc
        j = int(HELD)
        if wp.static(fixed):
            while j < END:
                v = phi_out[unsigned(o + j)]
                tot = tot + fixed_terms(i, j, v, h_term(v))
                j += 1
        else:
            ci = T(float(i) - C)
            cj = T(float(HELD) - C)  # j − C, stepped by 1: exact, the weights add_sums converts
            while j < END:
                v = phi_out[unsigned(o + j)]
                tot = tot + vec4(v * v, v, cj * v, ci * v)
                cj = cj + T(1.0)
                j += 1
        # the ring's sites in row-major order, as add_sums meets them: the same maxima in the same order
        bmax = border
        if i == HELD or i == LAST:
            j = int(HELD)
            while j < END:
                bmax = wp.max(bmax, wp.abs(phi_out[unsigned(o + j)]))
                j += 1
        else:
            bmax = wp.max(bmax, wp.abs(phi_out[unsigned(o + HELD)]))
            bmax = wp.max(bmax, wp.abs(phi_out[unsigned(o + LAST)]))
        return tot, bmax

    @wp.func
    def row_quad(phi: a1, src: int, phi_out: a1, o: int, coef: T, sq: Sq):
        """Row sums of the area-implicit predictor (a at o + j, φ at src + j), in site order."""
        tot = sq
        j = int(HELD)
        while j < END:
            tot = tot + quad_terms(phi_out[unsigned(o + j)], phi[unsigned(src + j)], coef)
            j += 1
        return tot

    @wp.func
    def correct_row(phi: a1, src: int, phi_out: a1, o: int, x: T):
        """φ_new = a + x φ over a row (a at o + j, overwritten; φ at src + j)."""
        j = int(HELD)
        while j < END:
            q = unsigned(o + j)
            old = phi[unsigned(src + j)]
            phi_out[q] = flushed(phi_out[q] + x * old)
            j += 1

    @wp.func
    def start(k: int, N: int, clock: i1, clock_out: i1):
        """Cell k of the flat order as (b, n), and the step count (advanced in the next clock buffer)."""
        b = k / N
        n = k - b * N
        step = clock[0]
        if k == 0:
            clock_out[0] = step + 1
        return b, n, step

    @wp.func
    def freeze(phi: a1, row0: int, cs: int, phi_out: a1, out0: int, cells: Cells, b: int, n: int):
        """A stopped replica's cell: its fields kept, translated by a shift set in the failing step,
        the shift dropped; nothing for h nor for the replica's health."""
        for i in range(HELD, END):
            copy_row(phi, (row0 + i) * LP + cs, phi_out, out0 + i * LP)
        drop_shift(cells.shift, b, n)
        cells.code[b, n] = CELL_FROZEN

    @wp.func
    def euler_cell(
        k: int,
        phi: a1,
        h: ha,
        prm: a2,
        cell_seed: i2,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        clock_out: i1,
        cells: Cells,
        spare: ha,
    ):
        """One forward-Euler step of cell k of the flat order, and its finish (the CUDA ``update_cells``
        less the h scatter, which ``gather`` does); ``spare``: the h buffer no kernel of the step reads."""
        phi, h, phi_out, spare = unit(phi), unit_h(h), unit(phi_out), unit_h(spare)
        shift = cells.shift
        N = cells.sums.shape[1]
        b, n, step = start(k, N, clock, clock_out)
        out0 = phi_origin(b, n, N)
        row0 = (b * N + n) * LP + PAD + shift[b, n, 1]  # the buffer row of staged row 0 (pending shift)
        cs = PAD + shift[b, n, 0]
        if frozen(cells.status, cells.fail_step, b, step):
            freeze(phi, row0, cs, phi_out, out0, cells, b, n)
            return
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        Lx = box[0]
        js = split(ox, Lx)
        lc = local_coefficients(prm, b)
        w = cell_weights(prm, cells.theta, b, n)
        garea = area_coefficient(prm, b) * (T(1.0) - cells.sums[b, n, S_AREA] / prm[b, AREA0])
        acc = acc_zero()
        border = T(0.0)
        whole = ox + FIT <= Lx
        copied = wp.static(ROWS) and N * RUN_END <= Lx * box[1]
        sq = (b * N + n) * RUN_END  # this cell's row in the spare h buffer
        for i in range(HELD, END):
            o = out0 + i * LP
            hq = hb + wrapped(oy + i, box[1]) * Lx + ox
            if whole:
                explicit_run(phi, h, phi_out, row0 + i, cs, o, hq, HELD, RUN_END, w, lc, garea)
                zero_tail(phi_out, o)
            elif copied:
                copy_h(h, hq, HELD, js, spare, sq)
                copy_h(h, hq - Lx, js, END, spare, sq)
                explicit_run(phi, spare, phi_out, row0 + i, cs, o, sq, HELD, RUN_END, w, lc, garea)
                zero_tail(phi_out, o)
            else:
                explicit_run(phi, h, phi_out, row0 + i, cs, o, hq, HELD, js, w, lc, garea)
                explicit_run(phi, h, phi_out, row0 + i, cs, o, hq - Lx, js, END, w, lc, garea)
            acc, border = row_sums(phi_out, o, i, acc, border)
        finish(b, n, step, totals(acc), border, True, prm, cell_seed, cells)

    @wp.func
    def area_cell(
        k: int,
        phi: a1,
        h: ha,
        prm: a2,
        cell_seed: i2,
        quad: a3,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        clock_out: i1,
        cells: Cells,
        spare: ha,
    ):
        """Both passes of the area-implicit step of cell k (the CUDA ``predict_cells`` and
        ``correct_cells`` of one cell: the second reads only the cell's own first), and its finish."""
        phi, h, phi_out, spare = unit(phi), unit_h(h), unit(phi_out), unit_h(spare)
        shift = cells.shift
        N = cells.sums.shape[1]
        b, n, step = start(k, N, clock, clock_out)
        out0 = phi_origin(b, n, N)
        row0 = (b * N + n) * LP + PAD + shift[b, n, 1]
        cs = PAD + shift[b, n, 0]
        if frozen(cells.status, cells.fail_step, b, step):
            freeze(phi, row0, cs, phi_out, out0, cells, b, n)
            return
        hb, ox, oy = h_origin(cells.offset, box, b, n)
        Lx = box[0]
        js = split(ox, Lx)
        lc = local_coefficients(prm, b)
        w = cell_weights(prm, cells.theta, b, n)
        coef = area_coefficient(prm, b)
        sq = quad_zero()
        whole = ox + FIT <= Lx
        copied = wp.static(ROWS) and N * RUN_END <= Lx * box[1]
        hs = (b * N + n) * RUN_END  # this cell's row in the spare h buffer
        for i in range(HELD, END):
            o = out0 + i * LP
            hq = hb + wrapped(oy + i, box[1]) * Lx + ox
            if whole:
                predict_run(phi, h, phi_out, row0 + i, cs, o, hq, HELD, RUN_END, w, lc)
                zero_tail(phi_out, o)
            elif copied:
                copy_h(h, hq, HELD, js, spare, hs)
                copy_h(h, hq - Lx, js, END, spare, hs)
                predict_run(phi, spare, phi_out, row0 + i, cs, o, hs, HELD, RUN_END, w, lc)
                zero_tail(phi_out, o)
            else:
                predict_run(phi, h, phi_out, row0 + i, cs, o, hq, HELD, js, w, lc)
                predict_run(phi, h, phi_out, row0 + i, cs, o, hq - Lx, js, END, w, lc)
            sq = row_quad(phi, (row0 + i) * LP + cs, phi_out, o, coef, sq)
        tq = quad_totals(sq, coef)
        quad[b, n, 0] = tq[0]
        quad[b, n, 1] = tq[1]
        quad[b, n, 2] = tq[2]
        x = coef * deficit(quad, b, n, prm[b, AREA0])
        acc = acc_zero()
        border = T(0.0)
        for i in range(HELD, END):
            o = out0 + i * LP
            correct_row(phi, (row0 + i) * LP + cs, phi_out, o, x)
            acc, border = row_sums(phi_out, o, i, acc, border)
        finish(b, n, step, totals(acc), border, True, prm, cell_seed, cells)

    @wp.kernel(enable_backward=False, module=module, name="measure_cells")
    def measure(phi: a1, prm: a2, cell_seed: i2, clock: i1, cells: Cells, k0: int):
        """Reductions and the finish (no noise) of cell k0 + tid of a given state (initialisation);
        ``gather`` then builds h."""
        N = cells.sums.shape[1]
        k = wp.tid() + k0
        b = k / N
        n = k - b * N
        out0 = phi_origin(b, n, N)
        acc = acc_zero()
        border = T(0.0)
        for i in range(HELD, END):
            acc, border = row_sums(phi, out0 + i * LP, i, acc, border)
        if cells.status[b] == 0:
            finish(b, n, clock[0], totals(acc), border, False, prm, cell_seed, cells)
        else:
            cells.code[b, n] = CELL_UNFINISHED

    @wp.func
    def add_run(phi_out: a1, o: int, h_out: ha, hq: int, j0: int, j1: int):
        """h at hq + j += the h term of φ at o + j, for j0 ≤ j < j1."""
        j = int(j0)
        while j < j1:
            q = unsigned(hq + j)
            h_out[q] = h_out[q] + h_term(phi_out[unsigned(o + j)])
            j += 1

    @wp.func
    def replica_health(cells: Cells, b: int, N: int, step: int):
        """The replica's border maximum, status and failure step with its cells' results of the step
        (in cell order: the CUDA finish's atomics, one cell after another)."""
        bmax = cells.border_max[b]
        status = cells.status[b]
        fail = cells.fail_step[b]
        for n in range(N):
            code = cells.code[b, n]
            if code >= 0:
                bmax = wp.max(bmax, cells.border[b, n])
                if code != OK:
                    fail = wp.min(fail, step)
                    status = wp.max(status, code)
        cells.border_max[b] = bmax
        cells.fail_step[b] = fail
        cells.status[b] = status

    @wp.func
    def gather_task(task: int, phi_out: a1, h_out: ha, clock: i1, box: wp.vec2i, bands: int, cells: Cells):
        """h of rows band · Ly / bands … of replica b, for task = b · bands + band: zero, then every
        cell's φ² there in cell order; band 0 also folds the cells' health into the replica's.

        Reads the cells' new fields ``phi_out``, in the frame offset − shift of their finished state
        (the frame they were updated in), and ``clock`` (the step just done)."""
        phi_out, h_out = unit(phi_out), unit_h(h_out)
        b = task / bands
        band = task - b * bands
        Lx = box[0]
        Ly = box[1]
        y0 = band * Ly / bands
        y1 = (band + 1) * Ly / bands
        hb = h_base(box, b)
        q = hb + y0 * Lx
        while q < hb + y1 * Lx:
            h_out[unsigned(q)] = HT(0)
            q += 1
        offset = cells.offset
        shift = cells.shift
        N = cells.sums.shape[1]
        for n in range(N):
            if cells.code[b, n] != CELL_FROZEN:
                ox = wrap(offset[b, n, 0] - shift[b, n, 0], Lx)
                oy = wrap(offset[b, n, 1] - shift[b, n, 1], Ly)
                js = split(ox, Lx)
                # whole rows (see RUN) add the zeros past the last evolving column too: x + 0 is x, bit for
                # bit (h ≥ +0), at sites of the same box row, so of this task
                whole = ox + FIT <= Lx
                out0 = phi_origin(b, n, N)
                for i in range(HELD, END):
                    y = wrapped(oy + i, Ly)
                    if y >= y0 and y < y1:
                        o = out0 + i * LP
                        hq = hb + y * Lx + ox
                        if whole:
                            add_run(phi_out, o, h_out, hq, HELD, RUN_END)
                        else:
                            add_run(phi_out, o, h_out, hq, HELD, js)
                            add_run(phi_out, o, h_out, hq - Lx, js, END)
        if band == 0:
            replica_health(cells, b, N, clock[0])

    # The kernels a thread launches from Python, one cell (or h task) a tid; :func:`_drive` runs a thread's
    # share of many steps in one launch instead

    @wp.kernel(enable_backward=False, module=module, name="update_cells")
    def update(
        phi: a1,
        h: ha,
        prm: a2,
        cell_seed: i2,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        clock_out: i1,
        cells: Cells,
        k0: int,
        spare: ha,
    ):
        """:func:`euler_cell` of cell k0 + tid."""
        euler_cell(wp.tid() + k0, phi, h, prm, cell_seed, clock, box, phi_out, clock_out, cells, spare)

    @wp.kernel(enable_backward=False, module=module, name="area_step_cells")
    def area_step(
        phi: a1,
        h: ha,
        prm: a2,
        cell_seed: i2,
        quad: a3,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        clock_out: i1,
        cells: Cells,
        k0: int,
        spare: ha,
    ):
        """:func:`area_cell` of cell k0 + tid."""
        area_cell(wp.tid() + k0, phi, h, prm, cell_seed, quad, clock, box, phi_out, clock_out, cells, spare)

    @wp.kernel(enable_backward=False, module=module, name="gather_h")
    def gather(phi_out: a1, h_out: ha, clock: i1, box: wp.vec2i, bands: int, t0: int, cells: Cells):
        """:func:`gather_task` of task t0 + tid."""
        gather_task(wp.tid() + t0, phi_out, h_out, clock, box, bands, cells)

    def drive_kernel(implicit: bool):
        """The drive of one scheme: the area-implicit step's cells (``implicit``) or forward Euler's."""

        @wp.kernel(enable_backward=False, module=module, name="drive_area" if implicit else "drive_euler")
        def drive_steps(
            phi0: a1,
            phi1: a1,
            h0: ha,
            h1: ha,
            h2: ha,
            clock0: i1,
            clock1: i1,
            prm: a2,
            cell_seed: i2,
            quad: a3,
            box: wp.vec2i,
            cells: Cells,
            n_cells: int,
            n_tasks: int,
            bands: int,
            cur: int,
            hq: int,
            first: int,
            steps: int,
            part: int,
            claims: wp.array(dtype=wp.int64),
            meeting: i1,
            parties: int,
            spin: int,
            sysfn: wp.int64,
            futex: int,
        ):
            """Steps ``first`` … ``first + steps − 1`` of a run of ``parties`` threads (``part`` is this one),
            from φ buffer ``cur`` and h buffer ``hq`` (the buffers rotate as :meth:`Simulator._step`'s): in
            each, cells, a meeting, h tasks, a meeting.  Stops at the first meeting after another thread gave
            up (:func:`meet` < 0).

            The cells (tasks) are split in ``parties`` contiguous shares with a counter each (``claims``:
            cells' then tasks'); a thread takes its own share's first, keeping its cells in its core's
            caches, then what is left of the others', so that one the system slows does not
            hold the step.  Every cell and task is computed once a step, whoever takes it: the same bits."""
            for s in range(steps):
                phi = phi0
                phi_out = phi1
                clock = clock0
                clock_out = clock1
                if (cur + s) % 2 == 1:
                    phi = phi1
                    phi_out = phi0
                    clock = clock1
                    clock_out = clock0
                r = (hq + s) % 3
                h = h0
                h_out = h1
                spare = h2
                if r == 1:
                    h = h1
                    h_out = h2
                    spare = h0
                if r == 2:
                    h = h2
                    h_out = h0
                    spare = h1
                g = wp.int64(first + s)
                for j in range(parties):
                    o = (part + j) % parties
                    lo = o * n_cells / parties
                    n = (o + 1) * n_cells / parties - lo
                    k = claim(claims, o, g * wp.int64(n), wp.int64(n))
                    while k >= 0:
                        if wp.static(implicit):
                            area_cell(
                                lo + k, phi, h, prm, cell_seed, quad, clock, box, phi_out, clock_out, cells, spare
                            )
                        else:
                            euler_cell(lo + k, phi, h, prm, cell_seed, clock, box, phi_out, clock_out, cells, spare)
                        k = claim(claims, o, g * wp.int64(n), wp.int64(n))
                if meet(meeting, parties, spin, sysfn, futex) < 0:
                    break
                for j in range(parties):
                    o = (part + j) % parties
                    lo = o * n_tasks / parties
                    n = (o + 1) * n_tasks / parties - lo
                    t = claim(claims, parties + o, g * wp.int64(n), wp.int64(n))
                    while t >= 0:
                        gather_task(lo + t, phi_out, h_out, clock, box, bands, cells)
                        t = claim(claims, parties + o, g * wp.int64(n), wp.int64(n))
                if meet(meeting, parties, spin, sysfn, futex) < 0:
                    break

        return drive_steps

    return {
        "update": update,
        "area_step": area_step,
        "measure": measure,
        "gather": gather,
        "drive": drive_kernel(False),
        "drive_area": drive_kernel(True),
    }
