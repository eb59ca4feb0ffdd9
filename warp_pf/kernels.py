"""Warp kernels of one time step, written once for float32 and float64.

Layout (B replicas, N cells, subdomains of L × L sites, box Ly × Lx):

* ``phi[b, n, PAD + i, PAD + j]``: cell n of replica b at subdomain row i (y),
  column j (x).  Each buffer is the L × L subdomain inside a margin of ``PAD``
  sites that is never written and so stays 0; the two outermost rings of the
  subdomain are never written either (φ = 0 held there).  The buffer is in the
  frame ``offset - shift``: a pending integer ``shift`` (re-centring, |shift| ≤
  PAD) is applied by the next update, which stages the subdomain from
  ``(PAD + shift_y, PAD + shift_x)`` — always inside the buffer, so no read needs
  a bounds check and translating while updating costs no extra pass.
* ``h[b, y, x] = Σ_n φ_n²``: one global field per replica.
* ``sums[b, n, :]``: per-cell reductions of the latest fields, made by one
  thread block per cell (no per-site atomics on a per-cell address); the first
  moments are taken about the subdomain centre.

The per-site work is specialised at compile time: :func:`step_kernels` builds,
for one (L, Laplacian, advection, precision), kernels that stage the cell's
subdomain in shared memory with one tile load and then evaluate the whole
linear part of the update (Laplacian and advection) as one 13-point stencil whose
weights are computed once per cell.  Each step is :func:`update` (or
``predict`` + ``correct``) → :func:`post_cells`; the clock advances inside the
update and ``post_cells`` clears the h buffer the next step scatters into, so a
step is two launches, all of it captured in one graph.
"""

import functools
from typing import Any

import warp as wp

from .params import ALPHA, AREA0, DR, DT, EPS, INV_GAMMA, KAPPA, LAMBDA, PHI0, V0

wp.set_module_options({"enable_backward": False})

# per-cell reductions (non-finite values show up in the area sum Σφ²)
S_AREA, S_MASS, S_MX, S_MY, S_BORDER = 0, 1, 2, 3, 4
N_SUMS = 5

# replica status codes (the highest code wins when several cells fail at once)
OK, AREA_RUNAWAY, LEFT_SUBDOMAIN, NON_FINITE = 0, 1, 2, 3

# Zero margin around each stored subdomain: the largest re-centring shift applied in one step.
PAD = 4

# Floats below this are flushed to zero: subnormals made CPU kernels ~24× slower.
FLUSH = 1.0e-30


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


@wp.kernel
def post_cells(
    sums: wp.array3d(dtype=Any),
    prm: wp.array2d(dtype=Any),
    cell_seed: wp.array2d(dtype=wp.int32),
    clock: wp.array(dtype=wp.int32),
    centre: float,
    recentre: float,
    border_tol: float,
    area_lo: float,
    area_hi: float,
    advance: int,
    offset: wp.array3d(dtype=wp.int32),
    shift: wp.array3d(dtype=wp.int32),
    com: wp.array3d(dtype=Any),
    theta: wp.array2d(dtype=Any),
    status: wp.array(dtype=wp.int32),
    fail_step: wp.array(dtype=wp.int32),
    border_max: wp.array(dtype=Any),
    h_clear: wp.array2d(dtype=Any),
):
    """Per cell, on the new fields: health check, centre of mass, re-centring, angle noise.

    Also clears ``h_clear`` (the h buffer the next step scatters into, flattened per
    replica), spread over the replica's cells.  ``advance`` = 1 after an update (which
    has already advanced the clock: the noise is keyed by the step it completes).
    """
    b, n = wp.tid()
    N = sums.shape[1]
    k = n
    while k < h_clear.shape[1]:
        h_clear[b, k] = h_clear.dtype(0.0)
        k += N
    if status[b] != 0:
        # frozen: no shift may stay pending, or the frozen copy would apply it again
        shift[b, n, 0] = 0
        shift[b, n, 1] = 0
        return
    zero = com.dtype(0.0)
    border = sums[b, n, S_BORDER]
    wp.atomic_max(border_max, b, border)
    area = sums[b, n, S_AREA]
    mass = sums[b, n, S_MASS]
    ratio = area / prm[b, AREA0]
    code = OK
    if not wp.isfinite(area) or not wp.isfinite(mass):
        code = NON_FINITE
    elif border > com.dtype(border_tol):
        code = LEFT_SUBDOMAIN
    elif ratio < com.dtype(area_lo) or ratio > com.dtype(area_hi):
        code = AREA_RUNAWAY
    step = clock[0] - advance
    if code != OK:
        wp.atomic_max(status, b, code)
        wp.atomic_min(fail_step, b, step)
        shift[b, n, 0] = 0
        shift[b, n, 1] = 0
        return
    # first moments are about the subdomain centre
    dx = sums[b, n, S_MX] / mass
    dy = sums[b, n, S_MY] / mass
    mid = com.dtype(centre)
    sx = 0
    sy = 0
    if wp.abs(dx) > com.dtype(recentre):
        sx = wp.clamp(int(wp.round(dx)), -PAD, PAD)
    if wp.abs(dy) > com.dtype(recentre):
        sy = wp.clamp(int(wp.round(dy)), -PAD, PAD)
    shift[b, n, 0] = sx
    shift[b, n, 1] = sy
    offset[b, n, 0] = offset[b, n, 0] + sx
    offset[b, n, 1] = offset[b, n, 1] + sy
    com[b, n, 0] = mid + dx - com.dtype(float(sx))
    com[b, n, 1] = mid + dy - com.dtype(float(sy))
    if advance != 0:
        noise = gauss(cell_seed[b, n], step, zero)
        theta[b, n] = theta[b, n] + wp.sqrt(com.dtype(2.0) * prm[b, DR] * prm[b, DT]) * noise


def _post_overload(scalar) -> None:
    a2 = wp.array2d(dtype=scalar)
    a3 = wp.array3d(dtype=scalar)
    wp.overload(
        post_cells,
        {"sums": a3, "prm": a2, "com": a3, "theta": a2, "border_max": wp.array(dtype=scalar), "h_clear": a2},
    )


_post_overload(wp.float32)
_post_overload(wp.float64)


@functools.cache
def step_kernels(L: int, laplacian: int, advection: int, precision: str) -> dict:
    """The per-cell kernels for one subdomain side, stencil pair and precision.

    Parameters
    ----------
    L : subdomain side [sites]
    laplacian : 9 (isotropic 9-point) or 5 (5-point)
    advection : 3 (third-order upwind) or 2 (central)
    precision : "float32" or "float64"

    Returns
    -------
    dict with the kernels ``update``, ``predict``, ``correct`` and ``measure``, each
    launched tiled over (B, N) with one thread block per cell.  They live in a module
    of their own (``warp_pf_step_L{L}_{laplacian}{advection}_{precision}``), compiled
    on first use.
    """
    T = wp.float32 if precision == "float32" else wp.float64
    M = L - 4  # evolving sites per row: the two outer rings are held at 0
    LP = L + 2 * PAD  # stored row length
    NI = M * M
    C = 0.5 * (L - 1)  # subdomain centre, moments are taken about it
    LAST = L - 3
    NINE = laplacian == 9
    UPWIND = advection == 3
    module = f"warp_pf_step_L{L}_{laplacian}{advection}_{precision}"
    a4 = wp.array4d(dtype=T)
    a3 = wp.array3d(dtype=T)
    a2 = wp.array2d(dtype=T)
    a1 = wp.array(dtype=T)
    i3 = wp.array3d(dtype=wp.int32)
    i1 = wp.array(dtype=wp.int32)
    vec5 = wp.types.vector(5, T)
    vec10 = wp.types.vector(10, T)

    @wp.func
    def weights(v: T, dt: T):
        """Advection weights (offsets −2..+2 along one axis) of −Δt v ∂φ, for velocity v."""
        zero = T(0.0)
        if wp.static(UPWIND):
            # third-order upwind-biased: (2φ₊₁ + 3φ − 6φ₋₁ + φ₋₂)/6 for v ≥ 0, mirrored for v < 0
            a = -dt * v / T(6.0)
            if v >= zero:
                return vec5(a, T(-6.0) * a, T(3.0) * a, T(2.0) * a, zero)
            return vec5(zero, T(-2.0) * a, T(-3.0) * a, T(6.0) * a, -a)
        c = T(0.5) * dt * v
        return vec5(zero, c, zero, -c, zero)

    @wp.func
    def stencil(t: Any, i: int, j: int, w: vec10):
        """Linear part Σ W φ of the update at subdomain site (i, j) of the staged tile."""
        # w: centre, x−1, x+1, y−1, y+1, x−2, x+2, y−2, y+2, diagonal.  wp.tile_extract, not t[i, j]:
        # subscripts wrap negative runtime indices, two instructions per read that cannot occur here
        s = (
            w[0] * wp.tile_extract(t, i, j)
            + w[1] * wp.tile_extract(t, i, j - 1)
            + w[2] * wp.tile_extract(t, i, j + 1)
            + w[3] * wp.tile_extract(t, i - 1, j)
            + w[4] * wp.tile_extract(t, i + 1, j)
        )
        if wp.static(UPWIND):
            s += (
                w[5] * wp.tile_extract(t, i, j - 2)
                + w[6] * wp.tile_extract(t, i, j + 2)
                + w[7] * wp.tile_extract(t, i - 2, j)
                + w[8] * wp.tile_extract(t, i + 2, j)
            )
        if wp.static(NINE):
            s += w[9] * (
                wp.tile_extract(t, i - 1, j - 1)
                + wp.tile_extract(t, i - 1, j + 1)
                + wp.tile_extract(t, i + 1, j - 1)
                + wp.tile_extract(t, i + 1, j + 1)
            )
        return s

    @wp.func
    def cell_weights(prm: a2, theta: a2, b: int, n: int, dt: T):
        """The 13-point weights of Δt(−v·∇ + (K/γ)∇²) for cell n (uniform over its block)."""
        v0 = prm[b, V0]
        vx = v0 * wp.cos(theta[b, n])
        vy = v0 * wp.sin(theta[b, n])
        k = dt * prm[b, INV_GAMMA] * prm[b, KAPPA]
        if wp.static(NINE):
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
    def local_rate(p: T, hh: T, ga: T, c1: T, c2: T, ge: T):
        """Δt/γ times the local part of μ without the area term: α φ(φ² − 3/2 φ0 φ + φ0²/2) + 2ε φ (h − φ²)."""
        return p * (ga * (p * (p - c1) + c2) + ge * (hh - p * p))

    @wp.func
    def site(k: int):
        """Interior site (i, j) of the k-th evolving site (row-major)."""
        r = k / M
        return 2 + r, 2 + k - r * M

    @wp.func
    def wrapped(x: int, n: int):
        # x in [0, 2n): one conditional subtraction instead of a modulo per site
        if x >= n:
            return x - n
        return x

    @wp.func
    def unsigned(x: int):
        # Warp wraps negative array indices NumPy-style (a compare and an add per index, then a
        # sign-extended 64-bit multiply); clearing the sign bit of an index that is never negative
        # lets the compiler drop both
        return x & 0x7FFFFFFF

    @wp.func
    def tally(
        h_out: a1,
        hk: int,
        i: int,
        j: int,
        v: T,
        area: T,
        mass: T,
        mx: T,
        my: T,
        border: T,
    ):
        """Scatter φ² of one site into h (flat index ``hk``) and add it to this thread's per-cell sums."""
        v2 = v * v
        wp.atomic_add(h_out, hk, v2)
        border_out = border
        if i == 2 or j == 2 or i == LAST or j == LAST:
            border_out = wp.max(border, wp.abs(v))
        return area + v2, mass + v, mx + T(float(j) - C) * v, my + T(float(i) - C) * v, border_out

    @wp.func
    def write_sums(sums: a3, b: int, n: int, lane: int, area: T, mass: T, mx: T, my: T, border: T):
        t_area = wp.tile_sum(wp.tile(area))
        t_mass = wp.tile_sum(wp.tile(mass))
        t_mx = wp.tile_sum(wp.tile(mx))
        t_my = wp.tile_sum(wp.tile(my))
        t_border = wp.tile_max(wp.tile(border))
        if lane == 0:
            sums[b, n, S_AREA] = t_area[0]
            sums[b, n, S_MASS] = t_mass[0]
            sums[b, n, S_MX] = t_mx[0]
            sums[b, n, S_MY] = t_my[0]
            sums[b, n, S_BORDER] = t_border[0]

    @wp.func
    def stage(phi: a4, shift: i3, b: int, n: int):
        """The cell's subdomain, translated by its pending shift, in shared memory."""
        return wp.tile_load(
            phi[b, n],
            shape=(L, L),
            offset=(PAD + shift[b, n, 1], PAD + shift[b, n, 0]),
            storage="shared",
            bounds_check=False,
        )

    @wp.kernel(enable_backward=False, module=module, name="update_cells")
    def update(
        phi: a4,
        h: a1,
        prm: a2,
        theta: a2,
        offset: i3,
        shift: i3,
        status: i1,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        h_out: a1,
        sums: a3,
    ):
        """One thread block per cell: forward-Euler update, scatter of φ² into ``h_out``, reductions.

        Every term uses the previous step's fields (``phi``, ``h``, the area in ``sums``).
        ``phi_out``, ``h`` and ``h_out`` are the flat views of the (B, N, L+2PAD, L+2PAD) and
        (B, Ly, Lx) buffers; ``box`` = (Lx, Ly).
        """
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        if b == 0 and n == 0 and lane == 0:
            clock[0] = clock[0] + 1
        t = stage(phi, shift, b, n)
        N = phi.shape[1]
        cell = ((b * N + n) * LP + PAD) * LP + PAD  # flat index of subdomain site (0, 0)
        if status[b] != 0:
            # frozen replica: keep its fields (translated by a shift set in its last step)
            k = lane
            while k < NI:
                i, j = site(k)
                phi_out[unsigned(cell + i * LP + j)] = wp.tile_extract(t, i, j)
                k += nb
            return
        Lx = box[0]
        Ly = box[1]
        ox = wrap(offset[b, n, 0], Lx)
        oy = wrap(offset[b, n, 1], Ly)
        hb = b * Ly * Lx
        dt = prm[b, DT]
        g = dt * prm[b, INV_GAMMA]
        w = cell_weights(prm, theta, b, n, dt)
        ga = g * prm[b, ALPHA]
        c1 = T(1.5) * prm[b, PHI0]
        c2 = T(0.5) * prm[b, PHI0] * prm[b, PHI0]
        ge = T(2.0) * g * prm[b, EPS]
        a0 = prm[b, AREA0]
        garea = g * T(4.0) * prm[b, LAMBDA] / a0 * (T(1.0) - sums[b, n, S_AREA] / a0)
        area = T(0.0)
        mass = T(0.0)
        mx = T(0.0)
        my = T(0.0)
        border = T(0.0)
        k = lane
        while k < NI:
            i, j = site(k)
            hk = unsigned(hb + wrapped(oy + i, Ly) * Lx + wrapped(ox + j, Lx))
            p = wp.tile_extract(t, i, j)
            v = p + stencil(t, i, j, w) - local_rate(p, h[hk], ga, c1, c2, ge) + garea * p
            if wp.abs(v) < T(FLUSH):
                v = T(0.0)
            phi_out[unsigned(cell + i * LP + j)] = v
            area, mass, mx, my, border = tally(h_out, hk, i, j, v, area, mass, mx, my, border)
            k += nb
        write_sums(sums, b, n, lane, area, mass, mx, my, border)

    @wp.kernel(enable_backward=False, module=module, name="predict_cells")
    def predict(
        phi: a4,
        h: a1,
        prm: a2,
        theta: a2,
        offset: i3,
        shift: i3,
        status: i1,
        box: wp.vec2i,
        phi_out: a1,
        quad: a3,
    ):
        """Area-implicit scheme, pass 1: every term but the area term, explicitly.

        Writes the predictor a = φ − Δt(v·∇φ + μ_rest/γ) and the per-cell sums
        Σa², Σab, Σb² with b = Δt (4λ/(γ A0)) φ, from which :func:`correct`
        solves for the new area deficit.
        """
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        t = stage(phi, shift, b, n)
        if status[b] != 0:
            return
        N = phi.shape[1]
        cell = ((b * N + n) * LP + PAD) * LP + PAD
        Lx = box[0]
        Ly = box[1]
        ox = wrap(offset[b, n, 0], Lx)
        oy = wrap(offset[b, n, 1], Ly)
        hb = b * Ly * Lx
        dt = prm[b, DT]
        g = dt * prm[b, INV_GAMMA]
        w = cell_weights(prm, theta, b, n, dt)
        ga = g * prm[b, ALPHA]
        c1 = T(1.5) * prm[b, PHI0]
        c2 = T(0.5) * prm[b, PHI0] * prm[b, PHI0]
        ge = T(2.0) * g * prm[b, EPS]
        coef = g * T(4.0) * prm[b, LAMBDA] / prm[b, AREA0]
        saa = T(0.0)
        sab = T(0.0)
        sbb = T(0.0)
        k = lane
        while k < NI:
            i, j = site(k)
            hk = unsigned(hb + wrapped(oy + i, Ly) * Lx + wrapped(ox + j, Lx))
            p = wp.tile_extract(t, i, j)
            a = p + stencil(t, i, j, w) - local_rate(p, h[hk], ga, c1, c2, ge)
            phi_out[unsigned(cell + i * LP + j)] = a
            bb = coef * p
            saa += a * a
            sab += a * bb
            sbb += bb * bb
            k += nb
        t_aa = wp.tile_sum(wp.tile(saa))
        t_ab = wp.tile_sum(wp.tile(sab))
        t_bb = wp.tile_sum(wp.tile(sbb))
        if lane == 0:
            quad[b, n, 0] = t_aa[0]
            quad[b, n, 1] = t_ab[0]
            quad[b, n, 2] = t_bb[0]

    @wp.kernel(enable_backward=False, module=module, name="correct_cells")
    def correct(
        phi: a1,
        prm: a2,
        offset: i3,
        shift: i3,
        status: i1,
        quad: a3,
        clock: i1,
        box: wp.vec2i,
        phi_out: a1,
        h_out: a1,
        sums: a3,
    ):
        """Area-implicit scheme, pass 2: φ_new = a + b δV_new, δV_new = 1 − Σφ_new²/A0 solved exactly.

        Σ(a + b x)² = A0 (1 − x) is a quadratic in x per cell; its root near the old
        deficit is taken in the cancellation-free form.  Then scatter and reductions
        as in :func:`update`.
        """
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        if b == 0 and n == 0 and lane == 0:
            clock[0] = clock[0] + 1
        N = sums.shape[1]
        cell = ((b * N + n) * LP + PAD) * LP + PAD
        src = cell + shift[b, n, 1] * LP + shift[b, n, 0]  # the old field, translated by the pending shift
        if status[b] != 0:
            k = lane
            while k < NI:
                i, j = site(k)
                phi_out[unsigned(cell + i * LP + j)] = phi[unsigned(src + i * LP + j)]
                k += nb
            return
        Lx = box[0]
        Ly = box[1]
        ox = wrap(offset[b, n, 0], Lx)
        oy = wrap(offset[b, n, 1], Ly)
        hb = b * Ly * Lx
        A0 = prm[b, AREA0]
        coef = prm[b, DT] * prm[b, INV_GAMMA] * T(4.0) * prm[b, LAMBDA] / A0
        qa = quad[b, n, 2] / A0
        qb = T(1.0) + T(2.0) * quad[b, n, 1] / A0
        qc = quad[b, n, 0] / A0 - T(1.0)
        disc = wp.max(qb * qb - T(4.0) * qa * qc, T(0.0))
        x = coef * (-T(2.0) * qc / (qb + wp.sqrt(disc)))
        area = T(0.0)
        mass = T(0.0)
        mx = T(0.0)
        my = T(0.0)
        border = T(0.0)
        k = lane
        while k < NI:
            i, j = site(k)
            o = unsigned(cell + i * LP + j)
            v = phi_out[o] + x * phi[unsigned(src + i * LP + j)]
            if wp.abs(v) < T(FLUSH):
                v = T(0.0)
            phi_out[o] = v
            hk = unsigned(hb + wrapped(oy + i, Ly) * Lx + wrapped(ox + j, Lx))
            area, mass, mx, my, border = tally(h_out, hk, i, j, v, area, mass, mx, my, border)
            k += nb
        write_sums(sums, b, n, lane, area, mass, mx, my, border)

    @wp.kernel(enable_backward=False, module=module, name="measure_cells")
    def measure(phi: a1, offset: i3, box: wp.vec2i, h_out: a1, sums: a3):
        """Reductions and ``h`` of a given state, without updating it (initialisation)."""
        b, n, lane = wp.tid()
        nb = wp.block_dim()
        N = sums.shape[1]
        cell = ((b * N + n) * LP + PAD) * LP + PAD
        Lx = box[0]
        Ly = box[1]
        ox = wrap(offset[b, n, 0], Lx)
        oy = wrap(offset[b, n, 1], Ly)
        hb = b * Ly * Lx
        area = T(0.0)
        mass = T(0.0)
        mx = T(0.0)
        my = T(0.0)
        border = T(0.0)
        k = lane
        while k < NI:
            i, j = site(k)
            v = phi[unsigned(cell + i * LP + j)]
            hk = unsigned(hb + wrapped(oy + i, Ly) * Lx + wrapped(ox + j, Lx))
            area, mass, mx, my, border = tally(h_out, hk, i, j, v, area, mass, mx, my, border)
            k += nb
        write_sums(sums, b, n, lane, area, mass, mx, my, border)

    return {"update": update, "predict": predict, "correct": correct, "measure": measure, "module": module}
