"""Warp kernels of one time step, written once for float32 and float64.

Layout (B replicas, N cells, subdomains of L × L sites, box Ly × Lx):

* ``phi[b, n, i, j]``: cell n of replica b at subdomain row i (y), column j (x);
  the buffer is in the frame ``offset - shift``: a pending integer ``shift``
  (re-centring) is applied by the next update, which reads ``phi`` at
  ``(i + shift_y, j + shift_x)``.  Translating while updating costs no extra pass.
* ``h[b, y, x] = Σ_n φ_n²``: one global field per replica.
* ``sums[b, n, :]``: per-cell reductions of the latest fields, made by one
  thread block per cell (no per-site atomics on a per-cell address).

Each step is ``zero(h_next)`` → :func:`update_cells` → :func:`post_cells` →
:func:`advance_clock`; all of it is captured in one graph.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .params import ALPHA, AREA0, DR, DT, EPS, INV_GAMMA, KAPPA, LAMBDA, PHI0, V0

# per-cell reductions
S_AREA, S_MASS, S_MX, S_MY, S_BORDER, S_BAD = 0, 1, 2, 3, 4, 5
N_SUMS = 6

# replica status codes (the highest code wins when several cells fail at once)
OK, AREA_RUNAWAY, LEFT_SUBDOMAIN, NON_FINITE = 0, 1, 2, 3

# Floats below this are flushed to zero: subnormals made CPU kernels ~24× slower.
FLUSH = 1.0e-30


@wp.func
def load(phi: wp.array4d(dtype=Any), b: int, n: int, i: int, j: int, L: int):
    # Sites outside the subdomain read as 0 (Dirichlet border, and the zero fill of a shift).
    if i < 0 or j < 0 or i >= L or j >= L:
        return phi.dtype(0.0)
    return phi[b, n, i, j]


@wp.func
def is_interior(i: int, j: int, L: int):
    # The two outermost rings are held at φ = 0.
    return i >= 2 and j >= 2 and i < L - 2 and j < L - 2


@wp.func
def is_last_ring(i: int, j: int, L: int):
    return is_interior(i, j, L) and (i == 2 or j == 2 or i == L - 3 or j == L - 3)


@wp.func
def wrap(x: int, n: int):
    r = x % n
    if r < 0:
        r += n
    return r


@wp.func
def upwind_x(phi: wp.array4d(dtype=Any), b: int, n: int, i: int, j: int, L: int, v: Any):
    # Third-order upwind-biased derivative ∂φ/∂x, biased against the flow direction.
    p = load(phi, b, n, i, j, L)
    six = phi.dtype(6.0)
    if v >= phi.dtype(0.0):
        return (
            phi.dtype(2.0) * load(phi, b, n, i, j + 1, L)
            + phi.dtype(3.0) * p
            - phi.dtype(6.0) * load(phi, b, n, i, j - 1, L)
            + load(phi, b, n, i, j - 2, L)
        ) / six
    return (
        -(
            phi.dtype(2.0) * load(phi, b, n, i, j - 1, L)
            + phi.dtype(3.0) * p
            - phi.dtype(6.0) * load(phi, b, n, i, j + 1, L)
            + load(phi, b, n, i, j + 2, L)
        )
        / six
    )


@wp.func
def upwind_y(phi: wp.array4d(dtype=Any), b: int, n: int, i: int, j: int, L: int, v: Any):
    p = load(phi, b, n, i, j, L)
    six = phi.dtype(6.0)
    if v >= phi.dtype(0.0):
        return (
            phi.dtype(2.0) * load(phi, b, n, i + 1, j, L)
            + phi.dtype(3.0) * p
            - phi.dtype(6.0) * load(phi, b, n, i - 1, j, L)
            + load(phi, b, n, i - 2, j, L)
        ) / six
    return (
        -(
            phi.dtype(2.0) * load(phi, b, n, i - 1, j, L)
            + phi.dtype(3.0) * p
            - phi.dtype(6.0) * load(phi, b, n, i + 1, j, L)
            + load(phi, b, n, i + 2, j, L)
        )
        / six
    )


@wp.func
def site_update(
    phi: wp.array4d(dtype=Any),
    h: wp.array3d(dtype=Any),
    prm: wp.array2d(dtype=Any),
    b: int,
    n: int,
    i: int,
    j: int,
    si: int,
    sj: int,
    L: int,
    gy: int,
    gx: int,
    dV: Any,
    vx: Any,
    vy: Any,
    lap_kind: int,
    adv_kind: int,
):
    """φ at new-frame site (i, j) after one forward-Euler step."""
    ii = i + si
    jj = j + sj
    p = load(phi, b, n, ii, jj, L)
    nsum = (
        load(phi, b, n, ii - 1, jj, L)
        + load(phi, b, n, ii + 1, jj, L)
        + load(phi, b, n, ii, jj - 1, L)
        + load(phi, b, n, ii, jj + 1, L)
    )
    if lap_kind == 9:
        dsum = (
            load(phi, b, n, ii - 1, jj - 1, L)
            + load(phi, b, n, ii - 1, jj + 1, L)
            + load(phi, b, n, ii + 1, jj - 1, L)
            + load(phi, b, n, ii + 1, jj + 1, L)
        )
        # literals are float32 in Warp: divide by 6 rather than multiply by a rounded 1/6
        lap = (phi.dtype(4.0) * nsum + dsum - phi.dtype(20.0) * p) / phi.dtype(6.0)
    else:
        lap = nsum - phi.dtype(4.0) * p
    if adv_kind == 3:
        gxv = upwind_x(phi, b, n, ii, jj, L, vx)
        gyv = upwind_y(phi, b, n, ii, jj, L, vy)
    else:
        gxv = phi.dtype(0.5) * (load(phi, b, n, ii, jj + 1, L) - load(phi, b, n, ii, jj - 1, L))
        gyv = phi.dtype(0.5) * (load(phi, b, n, ii + 1, jj, L) - load(phi, b, n, ii - 1, jj, L))
    alpha = prm[b, ALPHA]
    phi0 = prm[b, PHI0]
    hh = h[b, gy, gx]
    mu = (
        alpha * p * (p * p - phi.dtype(1.5) * phi0 * p + phi.dtype(0.5) * phi0 * phi0)
        - prm[b, KAPPA] * lap
        - phi.dtype(4.0) * prm[b, LAMBDA] / prm[b, AREA0] * p * dV
        + phi.dtype(2.0) * prm[b, EPS] * p * (hh - p * p)
    )
    out = p - prm[b, DT] * (vx * gxv + vy * gyv + prm[b, INV_GAMMA] * mu)
    if wp.abs(out) < phi.dtype(FLUSH):
        out = phi.dtype(0.0)
    return out


@wp.func
def tally(
    h_out: wp.array3d(dtype=Any),
    b: int,
    gy: int,
    gx: int,
    i: int,
    j: int,
    L: int,
    v: Any,
    area: Any,
    mass: Any,
    mx: Any,
    my: Any,
    border: Any,
    bad: Any,
):
    """Scatter φ² of one site into h and add it to this thread's per-cell partial sums."""
    v2 = v * v
    wp.atomic_add(h_out, b, gy, gx, v2)
    bad_out = bad
    if not wp.isfinite(v):
        bad_out = bad + type(v)(1.0)
    border_out = border
    if is_last_ring(i, j, L):
        border_out = wp.max(border, wp.abs(v))
    return area + v2, mass + v, mx + type(v)(float(j)) * v, my + type(v)(float(i)) * v, border_out, bad_out


@wp.func
def write_sums(
    sums: wp.array3d(dtype=Any),
    b: int,
    n: int,
    lane: int,
    frozen: bool,
    area: Any,
    mass: Any,
    mx: Any,
    my: Any,
    border: Any,
    bad: Any,
):
    t_area = wp.tile_sum(wp.tile(area))
    t_mass = wp.tile_sum(wp.tile(mass))
    t_mx = wp.tile_sum(wp.tile(mx))
    t_my = wp.tile_sum(wp.tile(my))
    t_border = wp.tile_max(wp.tile(border))
    t_bad = wp.tile_sum(wp.tile(bad))
    if lane == 0 and not frozen:
        sums[b, n, S_AREA] = t_area[0]
        sums[b, n, S_MASS] = t_mass[0]
        sums[b, n, S_MX] = t_mx[0]
        sums[b, n, S_MY] = t_my[0]
        sums[b, n, S_BORDER] = t_border[0]
        sums[b, n, S_BAD] = t_bad[0]


@wp.kernel
def update_cells(
    phi: wp.array4d(dtype=Any),
    h: wp.array3d(dtype=Any),
    prm: wp.array2d(dtype=Any),
    theta: wp.array2d(dtype=Any),
    offset: wp.array3d(dtype=wp.int32),
    shift: wp.array3d(dtype=wp.int32),
    status: wp.array(dtype=wp.int32),
    lap_kind: int,
    adv_kind: int,
    phi_out: wp.array4d(dtype=Any),
    h_out: wp.array3d(dtype=Any),
    sums: wp.array3d(dtype=Any),
):
    """One thread block per cell: Euler update, scatter of φ² into ``h_out``, reductions.

    Every term uses the previous step's fields (``phi``, ``h``, the area in ``sums``).
    """
    b, n, lane = wp.tid()
    L = phi.shape[2]
    nb = wp.block_dim()
    Ly = h.shape[1]
    Lx = h.shape[2]
    frozen = status[b] != 0
    si = shift[b, n, 1]
    sj = shift[b, n, 0]
    ox = offset[b, n, 0]
    oy = offset[b, n, 1]
    dV = phi.dtype(1.0) - sums[b, n, S_AREA] / prm[b, AREA0]
    v0 = prm[b, V0]
    vx = v0 * wp.cos(theta[b, n])
    vy = v0 * wp.sin(theta[b, n])

    area = phi.dtype(0.0)
    mass = phi.dtype(0.0)
    mx = phi.dtype(0.0)
    my = phi.dtype(0.0)
    border = phi.dtype(0.0)
    bad = phi.dtype(0.0)
    k = lane
    while k < L * L:
        i = k / L
        j = k - i * L
        if frozen:
            phi_out[b, n, i, j] = phi[b, n, i, j]
        elif is_interior(i, j, L):
            gy = wrap(oy + i, Ly)
            gx = wrap(ox + j, Lx)
            v = site_update(phi, h, prm, b, n, i, j, si, sj, L, gy, gx, dV, vx, vy, lap_kind, adv_kind)
            phi_out[b, n, i, j] = v
            area, mass, mx, my, border, bad = tally(h_out, b, gy, gx, i, j, L, v, area, mass, mx, my, border, bad)
        else:
            phi_out[b, n, i, j] = phi.dtype(0.0)
        k += nb
    write_sums(sums, b, n, lane, frozen, area, mass, mx, my, border, bad)


@wp.kernel
def predict_cells(
    phi: wp.array4d(dtype=Any),
    h: wp.array3d(dtype=Any),
    prm: wp.array2d(dtype=Any),
    theta: wp.array2d(dtype=Any),
    offset: wp.array3d(dtype=wp.int32),
    shift: wp.array3d(dtype=wp.int32),
    status: wp.array(dtype=wp.int32),
    lap_kind: int,
    adv_kind: int,
    phi_out: wp.array4d(dtype=Any),
    quad: wp.array3d(dtype=Any),
):
    """Area-implicit scheme, pass 1: every term but the area term, explicitly.

    Writes the predictor a = φ − Δt(v·∇φ + μ_rest/γ) and the per-cell sums
    Σa², Σab, Σb² with b = Δt (4λ/(γ A0)) φ, from which :func:`correct_cells`
    solves for the new area deficit.
    """
    b, n, lane = wp.tid()
    if status[b] != 0:
        return
    L = phi.shape[2]
    nb = wp.block_dim()
    Ly = h.shape[1]
    Lx = h.shape[2]
    si = shift[b, n, 1]
    sj = shift[b, n, 0]
    ox = offset[b, n, 0]
    oy = offset[b, n, 1]
    v0 = prm[b, V0]
    vx = v0 * wp.cos(theta[b, n])
    vy = v0 * wp.sin(theta[b, n])
    zero = phi.dtype(0.0)
    coef = prm[b, DT] * prm[b, INV_GAMMA] * phi.dtype(4.0) * prm[b, LAMBDA] / prm[b, AREA0]
    saa = zero
    sab = zero
    sbb = zero
    k = lane
    while k < L * L:
        i = k / L
        j = k - i * L
        if is_interior(i, j, L):
            gy = wrap(oy + i, Ly)
            gx = wrap(ox + j, Lx)
            a = site_update(phi, h, prm, b, n, i, j, si, sj, L, gy, gx, zero, vx, vy, lap_kind, adv_kind)
            phi_out[b, n, i, j] = a
            bb = coef * load(phi, b, n, i + si, j + sj, L)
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


@wp.kernel
def correct_cells(
    phi: wp.array4d(dtype=Any),
    prm: wp.array2d(dtype=Any),
    offset: wp.array3d(dtype=wp.int32),
    shift: wp.array3d(dtype=wp.int32),
    status: wp.array(dtype=wp.int32),
    quad: wp.array3d(dtype=Any),
    phi_out: wp.array4d(dtype=Any),
    h_out: wp.array3d(dtype=Any),
    sums: wp.array3d(dtype=Any),
):
    """Area-implicit scheme, pass 2: φ_new = a + b δV_new, δV_new = 1 − Σφ_new²/A0 solved exactly.

    Σ(a + b x)² = A0 (1 − x) is a quadratic in x per cell; its root near the old
    deficit is taken in the cancellation-free form.  Then scatter and reductions
    as in :func:`update_cells`.
    """
    b, n, lane = wp.tid()
    L = phi.shape[2]
    nb = wp.block_dim()
    Ly = h_out.shape[1]
    Lx = h_out.shape[2]
    frozen = status[b] != 0
    si = shift[b, n, 1]
    sj = shift[b, n, 0]
    ox = offset[b, n, 0]
    oy = offset[b, n, 1]
    A0 = prm[b, AREA0]
    coef = prm[b, DT] * prm[b, INV_GAMMA] * phi.dtype(4.0) * prm[b, LAMBDA] / A0
    qa = quad[b, n, 2] / A0
    qb = phi.dtype(1.0) + phi.dtype(2.0) * quad[b, n, 1] / A0
    qc = quad[b, n, 0] / A0 - phi.dtype(1.0)
    disc = wp.max(qb * qb - phi.dtype(4.0) * qa * qc, phi.dtype(0.0))
    x = -phi.dtype(2.0) * qc / (qb + wp.sqrt(disc))
    area = phi.dtype(0.0)
    mass = phi.dtype(0.0)
    mx = phi.dtype(0.0)
    my = phi.dtype(0.0)
    border = phi.dtype(0.0)
    bad = phi.dtype(0.0)
    k = lane
    while k < L * L:
        i = k / L
        j = k - i * L
        if frozen:
            phi_out[b, n, i, j] = phi[b, n, i, j]
        elif is_interior(i, j, L):
            v = phi_out[b, n, i, j] + coef * load(phi, b, n, i + si, j + sj, L) * x
            if wp.abs(v) < phi.dtype(FLUSH):
                v = phi.dtype(0.0)
            phi_out[b, n, i, j] = v
            gy = wrap(oy + i, Ly)
            gx = wrap(ox + j, Lx)
            area, mass, mx, my, border, bad = tally(h_out, b, gy, gx, i, j, L, v, area, mass, mx, my, border, bad)
        else:
            phi_out[b, n, i, j] = phi.dtype(0.0)
        k += nb
    write_sums(sums, b, n, lane, frozen, area, mass, mx, my, border, bad)


@wp.kernel
def measure_cells(
    phi: wp.array4d(dtype=Any),
    offset: wp.array3d(dtype=wp.int32),
    h_out: wp.array3d(dtype=Any),
    sums: wp.array3d(dtype=Any),
):
    """Reductions and ``h`` of a given state, without updating it (initialisation)."""
    b, n, lane = wp.tid()
    L = phi.shape[2]
    nb = wp.block_dim()
    Ly = h_out.shape[1]
    Lx = h_out.shape[2]
    ox = offset[b, n, 0]
    oy = offset[b, n, 1]
    area = phi.dtype(0.0)
    mass = phi.dtype(0.0)
    mx = phi.dtype(0.0)
    my = phi.dtype(0.0)
    border = phi.dtype(0.0)
    bad = phi.dtype(0.0)
    k = lane
    while k < L * L:
        i = k / L
        j = k - i * L
        if is_interior(i, j, L):
            v = phi[b, n, i, j]
            gy = wrap(oy + i, Ly)
            gx = wrap(ox + j, Lx)
            area, mass, mx, my, border, bad = tally(h_out, b, gy, gx, i, j, L, v, area, mass, mx, my, border, bad)
        k += nb
    write_sums(sums, b, n, lane, False, area, mass, mx, my, border, bad)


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
):
    """Per cell, on the new fields: health check, centre of mass, re-centring, angle noise."""
    b, n = wp.tid()
    if status[b] != 0:
        return
    wp.atomic_max(border_max, b, sums[b, n, S_BORDER])
    zero = com.dtype(0.0)
    area = sums[b, n, S_AREA]
    mass = sums[b, n, S_MASS]
    ratio = area / prm[b, AREA0]
    code = OK
    if sums[b, n, S_BAD] > zero or not wp.isfinite(mass) or not wp.isfinite(area):
        code = NON_FINITE
    elif sums[b, n, S_BORDER] > com.dtype(border_tol):
        code = LEFT_SUBDOMAIN
    elif ratio < com.dtype(area_lo) or ratio > com.dtype(area_hi):
        code = AREA_RUNAWAY
    step = clock[0]
    if code != OK:
        wp.atomic_max(status, b, code)
        wp.atomic_min(fail_step, b, step)
        shift[b, n, 0] = 0
        shift[b, n, 1] = 0
        return
    cx = sums[b, n, S_MX] / mass
    cy = sums[b, n, S_MY] / mass
    mid = com.dtype(centre)
    sx = 0
    sy = 0
    dx = cx - mid
    dy = cy - mid
    if wp.abs(dx) > com.dtype(recentre):
        sx = int(wp.round(dx))
    if wp.abs(dy) > com.dtype(recentre):
        sy = int(wp.round(dy))
    shift[b, n, 0] = sx
    shift[b, n, 1] = sy
    offset[b, n, 0] = offset[b, n, 0] + sx
    offset[b, n, 1] = offset[b, n, 1] + sy
    com[b, n, 0] = cx - com.dtype(float(sx))
    com[b, n, 1] = cy - com.dtype(float(sy))
    if advance != 0:
        noise = gauss(cell_seed[b, n], step, com.dtype(0.0))
        theta[b, n] = theta[b, n] + wp.sqrt(com.dtype(2.0) * prm[b, DR] * prm[b, DT]) * noise


@wp.kernel
def advance_clock(clock: wp.array(dtype=wp.int32)):
    clock[0] = clock[0] + 1


def dtype_overloads(scalar) -> None:
    """Register the float32 or float64 overloads of every generic kernel."""
    a2 = wp.array2d(dtype=scalar)
    a3 = wp.array3d(dtype=scalar)
    a4 = wp.array4d(dtype=scalar)
    i3 = wp.array3d(dtype=wp.int32)
    wp.overload(
        update_cells,
        {"phi": a4, "h": a3, "prm": a2, "theta": a2, "phi_out": a4, "h_out": a3, "sums": a3},
    )
    wp.overload(measure_cells, {"phi": a4, "offset": i3, "h_out": a3, "sums": a3})
    wp.overload(predict_cells, {"phi": a4, "h": a3, "prm": a2, "theta": a2, "phi_out": a4, "quad": a3})
    wp.overload(correct_cells, {"phi": a4, "prm": a2, "quad": a3, "phi_out": a4, "h_out": a3, "sums": a3})
    wp.overload(post_cells, {"sums": a3, "prm": a2, "com": a3, "theta": a2, "border_max": wp.array(dtype=scalar)})


dtype_overloads(wp.float32)
dtype_overloads(wp.float64)
