"""A NumPy reference of one full time step, written for the tests only.

It follows docs/model.md §1 and §4 directly (float64, whole arrays, no fusion) so that the
fused Warp kernels can be checked against an independent reading of the model.
"""

from __future__ import annotations

import numpy as np

M32 = np.uint64(0xFFFFFFFF)


def _pcg(x):
    x = np.asarray(x, dtype=np.uint64) & M32
    b = (x * np.uint64(747796405) + np.uint64(2891336453)) & M32
    c = (((b >> ((b >> np.uint64(28)) + np.uint64(4))) ^ b) * np.uint64(277803737)) & M32
    return ((c >> np.uint64(22)) ^ c) & M32


def gauss(seed, step):
    """Mirror of ``kernels.gauss``: Box-Muller on two PCG uniforms keyed by (seed, step)."""
    seed = np.asarray(seed, dtype=np.int64).astype(np.uint64) & M32
    state = (seed + _pcg(np.uint64(step))) & M32
    state = _pcg(state)
    s1 = _pcg(state)
    s2 = _pcg(s1)
    u1 = (s1 >> np.uint64(8)).astype(np.float64) / 16777216.0
    u2 = (s2 >> np.uint64(8)).astype(np.float64) / 16777216.0
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * np.pi * u2)


def _shifted(f, dy, dx):
    """g[i, j] = f[i + dy, j + dx], zero outside (last two axes)."""
    L = f.shape[-1]
    g = np.zeros_like(f)
    ys = slice(max(0, -dy), min(L, L - dy))
    xs = slice(max(0, -dx), min(L, L - dx))
    ys_src = slice(ys.start + dy, ys.stop + dy)
    xs_src = slice(xs.start + dx, xs.stop + dx)
    g[..., ys, xs] = f[..., ys_src, xs_src]
    return g


def reference_step(st: dict, table: np.ndarray, cell_seed: np.ndarray, box, numerics) -> dict:
    """One forward-Euler step of every replica.

    ``st`` holds: phi (B,N,L,L) in frame offsets − shift, h (B,Ly,Lx), area (B,N)
    of the previous step, offsets (B,N,2), shift (B,N,2), theta (B,N), step (int).
    ``table`` is the per-replica parameter table of ``params.param_table``.
    """
    from warp_pf import params as P

    phi0 = st["phi"].astype(np.float64)
    B, N, L, _ = phi0.shape
    new = np.zeros_like(phi0)
    h_new = np.zeros((B, box.Ly, box.Lx))
    interior = np.zeros((L, L), bool)
    interior[2 : L - 2, 2 : L - 2] = True
    for b in range(B):
        t = table[b]
        for n in range(N):
            sx, sy = st["shift"][b, n]
            f = _shifted(phi0[b, n], sy, sx)
            S = lambda dy, dx, f=f: _shifted(f, dy, dx)  # noqa: E731
            if numerics.laplacian == "9pt":
                edges = S(-1, 0) + S(1, 0) + S(0, -1) + S(0, 1)
                corners = S(-1, -1) + S(-1, 1) + S(1, -1) + S(1, 1)
                lap = (4 * edges + corners - 20 * f) / 6
            else:
                lap = S(-1, 0) + S(1, 0) + S(0, -1) + S(0, 1) - 4 * f
            v0 = t[P.V0]
            vx, vy = v0 * np.cos(st["theta"][b, n]), v0 * np.sin(st["theta"][b, n])
            if numerics.advection == "upwind3":
                if vx >= 0:
                    gx = (2 * S(0, 1) + 3 * f - 6 * S(0, -1) + S(0, -2)) / 6
                else:
                    gx = -(2 * S(0, -1) + 3 * f - 6 * S(0, 1) + S(0, 2)) / 6
                if vy >= 0:
                    gy = (2 * S(1, 0) + 3 * f - 6 * S(-1, 0) + S(-2, 0)) / 6
                else:
                    gy = -(2 * S(-1, 0) + 3 * f - 6 * S(1, 0) + S(2, 0)) / 6
            else:
                gx = (S(0, 1) - S(0, -1)) / 2
                gy = (S(1, 0) - S(-1, 0)) / 2
            ox, oy = st["offsets"][b, n]
            ys = (oy + np.arange(L)) % box.Ly
            xs = (ox + np.arange(L)) % box.Lx
            hloc = st["h"][b][np.ix_(ys, xs)]
            implicit = getattr(numerics, "integrator", "euler") == "area_implicit"
            dV = 0.0 if implicit else 1 - st["area"][b, n] / t[P.AREA0]
            a, p0 = t[P.ALPHA], t[P.PHI0]
            mu = (
                a * (f**3 - 1.5 * p0 * f**2 + 0.5 * p0**2 * f)
                - t[P.KAPPA] * lap
                - 4 * t[P.LAMBDA] / t[P.AREA0] * f * dV
                + 2 * t[P.EPS] * f * (hloc - f**2)
            )
            g = f - t[P.DT] * (vx * gx + vy * gy + t[P.INV_GAMMA] * mu)
            g = np.where(interior, g, 0.0)
            if implicit:
                # area term at the new time: Σ(g + c f x)² = A0 (1 − x), solved for x
                c = np.where(interior, t[P.DT] * t[P.INV_GAMMA] * 4 * t[P.LAMBDA] / t[P.AREA0] * f, 0.0)
                A0 = t[P.AREA0]
                x = np.roots([(c**2).sum() / A0, 1 + 2 * (g * c).sum() / A0, (g**2).sum() / A0 - 1])
                x = x[np.argmin(np.abs(x - (1 - st["area"][b, n] / A0)))].real
                g = g + c * x
            new[b, n] = g
            np.add.at(h_new[b], (ys[:, None], xs[None, :]), g**2)

    area = (new**2).sum(axis=(2, 3))
    mass = new.sum(axis=(2, 3))
    jj, ii = np.meshgrid(np.arange(L), np.arange(L))
    cx = (new * jj).sum(axis=(2, 3)) / mass
    cy = (new * ii).sum(axis=(2, 3)) / mass
    mid = (L - 1) / 2

    def rnd(x):
        return (np.sign(x) * np.floor(np.abs(x) + 0.5)).astype(np.int64)

    sx = np.where(np.abs(cx - mid) > numerics.recentre, rnd(cx - mid), 0)
    sy = np.where(np.abs(cy - mid) > numerics.recentre, rnd(cy - mid), 0)
    shift = np.stack([sx, sy], axis=-1)
    offsets = st["offsets"] + shift
    com = np.stack([cx - sx, cy - sy], axis=-1)
    noise = np.stack([gauss(cell_seed[b], st["step"]) for b in range(B)])
    theta = st["theta"] + np.sqrt(2 * table[:, P.DR] * table[:, P.DT])[:, None] * noise
    return {
        "phi": new,
        "h": h_new,
        "area": area,
        "offsets": offsets,
        "shift": shift,
        "com": com,
        "theta": theta,
        "step": st["step"] + 1,
    }


def _state(sim) -> dict:
    s = sim.state_dict()
    return {
        "phi": s["phi"],
        "h": s["h"],
        "area": s["sums"][:, :, 0],  # kernels.S_AREA
        "offsets": s["offsets"].astype(np.int64),
        "shift": s["shift"].astype(np.int64),
        "theta": s["theta"],
        "step": int(s["step"]),
    }


def assert_steps_match_reference(device: str, nm, block_dim: int | None = None, steps: int = 3) -> None:
    """Three kernel steps of two float64 replicas against :func:`reference_step`, to 1e-12.

    The state is made to exercise every branch: fast cells (Pe = 20 → v0 = 0.024) so advection
    matters, overlapping after 150 steps, and cell 0 of replica 0 pushed three sites off-centre
    so the next step must re-centre it.  ``block_dim``: the kernels' lanes per cell block
    (tests/test_lanes.py runs it with cooperative CPU blocks).
    """
    from warp_pf import Simulator
    from warp_pf.params import param_table

    # fast cells (Pe = 20 → v0 = 0.024) so advection matters; overlapping after 150 steps
    base = Simulator.lattice(
        [(0.3, 20.0), (2.0, 15.0)], n=3, seeds=[8, 9], numerics=nm, device=device, block_dim=block_dim
    )
    base.advance(150)
    s = base.state_dict()
    # push cell 0 of replica 0 three sites off-centre so the next step must re-centre it
    phi, off = s["phi"].copy(), s["offsets"].copy()
    phi[0, 0] = np.roll(phi[0, 0], 3, axis=1)
    off[0, 0, 0] -= 3
    sim = Simulator.from_state(
        phi, off, s["theta"], base.d, base.Pe, base.seeds, base.box, numerics=nm, device=device,
        step=int(s["step"]), block_dim=block_dim,
    )  # fmt: skip
    st = _state(sim)
    assert st["shift"][0, 0, 0] == 3
    table = param_table(sim.model, nm, sim.d, sim.Pe)
    seeds = sim.cell_seed.numpy()
    for _ in range(steps):
        ref = reference_step(st, table, seeds, sim.box, nm)
        sim.advance(1)
        got = _state(sim)
        np.testing.assert_allclose(got["phi"], ref["phi"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["h"], ref["h"], rtol=0, atol=1e-11)
        np.testing.assert_allclose(got["area"], ref["area"], rtol=1e-12)
        np.testing.assert_array_equal(got["offsets"], ref["offsets"])
        np.testing.assert_array_equal(got["shift"], ref["shift"])
        np.testing.assert_allclose(sim.com.numpy(), ref["com"], rtol=0, atol=1e-10)
        # the noise mirror reproduces the kernel's generator (float64 log/cos on both sides)
        np.testing.assert_allclose(got["theta"], ref["theta"], rtol=0, atol=1e-12)
        st = ref
        st["phi"] = got["phi"]  # continue from the kernel's state to keep rounding aligned
        st["h"] = got["h"]
        st["area"] = got["area"]
