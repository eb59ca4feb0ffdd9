"""Accuracy against cost of the numerical choices, and the forward-Euler stability map.

``python -m analysis.accuracy_speed [--device cuda:0] [--out DIR] [--quick]``

Chart.  A fixed scene, N = 36 confluent cells at (d, Pe) = (0.1, 2.0) and (2.0, 1.0),
is relaxed once (float64, Δt = 0.5, 10⁴ steps at Pe = 0, plus 2·10³ motile steps) and
then advanced over the same physical time T by every variant: Δt from 0.05 past the
stability limit, float32 / float64, 5- / 9-point Laplacian, central / third-order
upwind advection, subdomain L = 33 / 41 / 51, float or fixed-point h (``h_sum``).  Each
variant changes one choice of the default (Δt = 0.5, float32, 9pt, upwind3, L = 41, float
h); the Δt scan is done in both precisions.

Reference: the same physical scene on a grid twice as fine (δx/2: R, ξ, the box, the
lattice, the subdomain and v0 doubled in lattice units, λ × 4 so that the area term per
unit area is unchanged, Δt/4 so that every stability number is that of Δt = 0.05 on the
coarse grid), float64, 9pt, upwind3, L = 101 — the relaxed coarse fields are carried
over by cubic interpolation.  Against it the spatial stencils are judged by their error,
not by their distance to the default.  The old same-grid reference (Δt = 0.05, float64,
L = 51) is kept as a variant row, so the chart also shows how far it was from converged.

Same noise: the propulsion angles are frozen (D_r = 0) inside the window, so every
variant sees the same, deterministic forcing; over T = 960 δt the paper's D_r
would turn them by 0.01 rad only.  The high-d scene is chaotic (docs/model.md §4), so T is
kept short and the statistical observables are read over the same window.

Errors against the reference: centre-of-mass trajectories (max over cells and
samples [δx]), areas (max |ΔA|/A0), the interface profile (max |Δh| of the global
h field at the end), ⟨|Ψ6|⟩ over the window, and the rest-frame MSD at lags T/4 and
T/2 (relative).  Cost: wall time per physical time unit and cell-site updates/s on
the device used (the scene is replicated ``--copies`` times so a GPU is filled).

Stability map.  A batch of N = 36 replicas, one per (d, Δt), each with its own Δt,
run forced for a fixed number of steps from the disks; the status of each replica
(ok / non_finite / left_subdomain / area_runaway) is drawn against the analytic
bounds of docs/model.md §4 (local number = 2 and area number = 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from warp_pf import ModelParams, Numerics, Simulator, stability
from warp_pf._version import add_version
from warp_pf.analysis.msd import msd_fft
from warp_pf.analysis.neighbors import BondOrder
from warp_pf.geometry import Box
from warp_pf.reports.figures import save_figure
from warp_pf.warp_runtime import resolve_device

SCENES = [(0.1, 2.0), (2.0, 1.0)]
DEFAULT = {
    "dt": 0.5,
    "precision": "float32",
    "laplacian": "9pt",
    "advection": "upwind3",
    "L": 41,
    "integrator": "euler",
    "h_sum": "float",
}
SAME_GRID_REFERENCE = {
    "dt": 0.05,
    "precision": "float64",
    "laplacian": "9pt",
    "advection": "upwind3",
    "L": 51,
    "integrator": "euler",
    "h_sum": "float",
}
REFINE = 2  # the reference grid is REFINE times finer
REFERENCE = dict(SAME_GRID_REFERENCE, dt=SAME_GRID_REFERENCE["dt"] / REFINE**2, L=REFINE * 50 + 1)


def variants(quick: bool) -> list[dict]:
    # every Δt divides the sampling interval (12 or 48 δt), so all variants share sample times
    dts = [0.1, 0.25, 0.5, 0.75, 1.0] if quick else [0.05, 0.1, 0.2, 0.25, 0.4, 0.5, 0.6, 0.75, 0.8, 1.0, 1.2]
    out = [dict(DEFAULT, dt=dt, precision=p) for p in ("float32", "float64") for dt in dts]
    out += [dict(DEFAULT, laplacian="5pt"), dict(DEFAULT, advection="central")]
    out += [dict(DEFAULT, L=L) for L in (33, 51)]
    out += [dict(DEFAULT, laplacian="5pt", advection="central")]
    out += [dict(DEFAULT, h_sum="fixed")]  # bitwise reproducible GPU runs: what they cost
    out += [SAME_GRID_REFERENCE]
    imp = [0.5, 1.0, 2.0] if quick else [0.5, 1.0, 1.2, 2.0, 3.0, 4.0]
    out += [dict(DEFAULT, integrator="area_implicit", dt=dt) for dt in imp]
    seen, uniq = set(), []
    for v in out:
        k = tuple(sorted(v.items()))
        if k not in seen:
            seen.add(k)
            uniq.append(v)
    return uniq


def resize(phi: np.ndarray, off: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """Crop or zero-pad per-cell subdomains to side L, keeping each cell's global placement."""
    L0 = phi.shape[-1]
    if L == L0:
        return phi.copy(), off.copy()
    d = (L - L0) // 2
    out = np.zeros(phi.shape[:-2] + (L, L), phi.dtype)
    if d > 0:
        out[..., d : d + L0, d : d + L0] = phi
    else:
        out[...] = phi[..., -d : -d + L, -d : -d + L]
    return out, off - d


def prepare(device: str, relax: int, motile: int):
    """The relaxed confluent scene, float64: (fields, offsets, angles, box, model, grid refinement 1)."""

    sim = Simulator.lattice(SCENES, n=6, seeds=[11, 12], numerics=Numerics(precision="float64"), device=device)
    sim.relax(relax)
    sim.advance(motile)
    s = sim.state_dict()
    return s["phi"], s["offsets"] - s["shift"], s["theta"], sim.box, ModelParams(), 1


def refine(init, factor: int = REFINE):
    """The same physical scene on a grid ``factor`` times finer.

    Lengths in lattice units scale by ``factor`` (R, ξ, box, offsets, subdomain; v0 through
    Pe = v0/(D_r R)); energies per site by ``factor²`` where they multiply an area (λ: the area
    term 4λφδV/(πR²φ0²) per unit area stays the same), the local coefficients α, ε do not.
    Each cell's field is interpolated with a cubic spline; coarse site k lands on fine site
    ``factor·k``, so the coarse values are kept exactly.
    """
    from dataclasses import replace

    from scipy.ndimage import map_coordinates

    phi, off, theta, box, model, scale = init
    L = phi.shape[-1]
    Lf = factor * (L - 1) + 1
    x = np.arange(Lf) / factor
    yy, xx = np.meshgrid(x, x, indexing="ij")
    fine = np.empty(phi.shape[:2] + (Lf, Lf))
    for b in range(phi.shape[0]):
        for n in range(phi.shape[1]):
            fine[b, n] = map_coordinates(phi[b, n], [yy, xx], order=3, mode="constant", cval=0.0)
    fmodel = replace(model, R=model.R * factor, xi=model.xi * factor, lam=model.lam * factor**2)
    return fine, off * factor, theta, Box(box.Lx * factor, box.Ly * factor), fmodel, scale * factor


def run_variant(v: dict, init, T: float, sample_T: float, device: str, copies: int) -> dict:
    phi, off, theta, box, model, scale = init
    phi, off = resize(phi, off, v["L"])
    frozen = replace(model, Dr=0.0)
    # Pe is defined through D_r; keep v0 = Pe · 1e-4 · R while the angles are frozen
    v0 = np.array([pe * model.Dr * model.R for _, pe in SCENES])
    nm = Numerics(**v)  # a variant names exactly the Numerics fields it sets
    B = len(SCENES) * copies
    d = np.tile([dd for dd, _ in SCENES], copies)
    sim = Simulator(
        np.tile(phi, (copies, 1, 1, 1)),
        np.tile(off, (copies, 1, 1)),
        np.tile(theta, (copies, 1)),
        d,
        np.zeros(B),
        np.arange(B),
        box,
        model=frozen,
        numerics=nm,
        device=device,
        force=True,
    )
    sim.set_speeds(np.tile(v0, copies))
    steps = int(round(T / v["dt"]))
    every = int(round(sample_T / v["dt"]))
    if abs(every * v["dt"] - sample_T) > 1e-9 or steps % every:
        raise ValueError(f"dt = {v['dt']} does not divide the sampling interval {sample_T}")
    sim.prepare(every)  # compile and capture outside the timing
    import warp as wp

    t0 = time.perf_counter()
    tr = sim.run(steps, every)
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - t0
    # back in coarse lattice units: positions / scale, h on the coarse sites
    return {
        "position": tr["position"][:, : len(SCENES)] / scale,
        "area": tr["area"][:, : len(SCENES)],
        "h": sim.global_h()[: len(SCENES), ::scale, ::scale].astype(np.float64),
        "status": sim.status[: len(SCENES)],
        "wall_per_time": wall / (steps * v["dt"]),
        "site_rate": B * sim.N * sim.L**2 * steps / wall,
        "time": tr["step"] * v["dt"],
    }


def errors(res: dict, ref: dict, box) -> list[dict]:
    out = []
    for k, (d, pe) in enumerate(SCENES):
        ok = res["status"][k] == "ok"
        # align samples on common physical times
        tt = np.intersect1d(np.round(res["time"], 6), np.round(ref["time"], 6))
        ia = np.searchsorted(np.round(res["time"], 6), tt)
        ib = np.searchsorted(np.round(ref["time"], 6), tt)
        row = {"d": d, "Pe": pe, "status": res["status"][k]}
        if ok and len(tt) >= 4:
            pa, pb = res["position"][ia, k], ref["position"][ib, k]
            row["err_position"] = float(np.abs(pa - pb).max())
            row["err_area"] = float(np.abs(res["area"][ia, k] - ref["area"][ib, k]).max())
            row["err_profile"] = float(np.abs(res["h"][k] - ref["h"][k]).max())
            psa = BondOrder((box.Lx, box.Ly)).compute(pa).psi6.mean()
            psb = BondOrder((box.Lx, box.Ly)).compute(pb).psi6.mean()
            row["err_psi6"] = float(abs(psa - psb))
            ma, mb = msd_fft(pa), msd_fft(pb)
            lags = [len(tt) // 4, len(tt) // 2]
            row["err_msd"] = float(max(abs(ma[j] - mb[j]) / max(mb[j], 1e-12) for j in lags))
        else:
            for c in ("err_position", "err_area", "err_profile", "err_psi6", "err_msd"):
                row[c] = np.nan
        out.append(row)
    return out


def pareto(cost: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Mask of points not beaten in both cost and error by another point."""
    ok = np.isfinite(cost) & np.isfinite(err)
    mask = np.zeros(len(cost), bool)
    for i in np.flatnonzero(ok):
        beaten = ok & (cost <= cost[i]) & (err <= err[i]) & ((cost < cost[i]) | (err < err[i]))
        mask[i] = not beaten.any()
    return mask


def chart(device: str, out: Path, quick: bool, copies: int) -> pd.DataFrame:
    relax, motile, T, sample_T = (2000, 400, 240.0, 12.0) if quick else (10_000, 2000, 960.0, 48.0)
    init = prepare(device, relax, motile)
    box = init[3]
    t0 = time.perf_counter()
    ref = run_variant(REFERENCE, refine(init), T, sample_T, device, 1)
    print(f"refined-grid reference {REFERENCE} → {ref['status']} ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows = []
    for v in variants(quick):
        res = run_variant(v, init, T, sample_T, device, copies)
        for e in errors(res, ref, box):
            rows.append(
                {
                    **v,
                    **e,
                    "wall_per_time": res["wall_per_time"],
                    "site_updates_per_s": res["site_rate"],
                    "device": device,
                    "copies": copies,
                    "T": T,
                }
            )
        print(f"{v} → {res['status']} {res['wall_per_time'] * 1e3:.3f} ms per δt", flush=True)
    df = pd.DataFrame(rows)
    df["variant"] = df.apply(
        lambda r: (
            f"dt={r['dt']:g} {r.precision} {r.laplacian} {r.advection} L={r.L} {r.integrator}"
            + ("" if r.h_sum == "float" else f" h_sum={r.h_sum}")
        ),
        axis=1,
    )
    df["pareto"] = False
    for _, g in df.groupby(["d", "Pe"]):
        df.loc[g.index, "pareto"] = pareto(g["wall_per_time"].to_numpy(), g["err_position"].to_numpy())
    return df


def stability_map(device: str, steps: int) -> pd.DataFrame:
    ds = [0.02, 0.025, 0.03, 0.035, 0.05, 0.1, 0.3, 1.0, 3.0]
    dts = [0.25, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9, 1.0, 1.2]
    pts = [(d, 0.0) for d in ds for _ in dts]
    dt = np.array([t for _ in ds for t in dts])
    sim = Simulator.lattice(pts, n=6, seeds=np.arange(len(pts)), device=device, force=True, dt=dt)
    sim.advance(steps)
    m = ModelParams()
    rows = []
    for b, (d, _) in enumerate(pts):
        rep = stability(m, Numerics(dt=float(dt[b])), d)
        rows.append(
            {
                "d": d,
                "dt": dt[b],
                "status": sim.status[b],
                "fail_step": int(sim.fail_step[b]),
                "local_number": rep.local,
                "area_number": rep.area,
                "predicted_stable": rep.stable,
            }
        )
    return pd.DataFrame(rows)


def draw(df: pd.DataFrame, smap: pd.DataFrame, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), constrained_layout=True)
    for k, ((d, pe), g) in enumerate(df.groupby(["d", "Pe"])):
        for j, col in enumerate(("err_position", "err_psi6")):
            ax = axes[j, k]
            for prec, mk in (("float32", "o"), ("float64", "s")):
                base = (g.laplacian == "9pt") & (g.advection == "upwind3") & (g.L == 41) & (g.h_sum == "float")
                s = g[(g.precision == prec) & base & (g.integrator == "euler")]
                ax.plot(s["wall_per_time"], s[col], mk + "-", ms=4, lw=0.8, label=f"Δt scan, {prec}")
                for _, r in s.iterrows():
                    ax.annotate(
                        f"{r['dt']:g}", (r.wall_per_time, r[col]), fontsize=6, xytext=(2, 2), textcoords="offset points"
                    )
            s = g[g.integrator == "area_implicit"]
            ax.plot(s["wall_per_time"], s[col], "v-", ms=5, lw=0.8, label="Δt scan, area-implicit (float32)")
            for _, r in s.iterrows():
                ax.annotate(
                    f"{r['dt']:g}", (r.wall_per_time, r[col]), fontsize=6, xytext=(2, -8), textcoords="offset points"
                )
            other = g[(g.laplacian != "9pt") | (g.advection != "upwind3") | (g.L != 41) | (g.h_sum != "float")]
            for _, r in other.iterrows():
                lab = f"{r.laplacian} {r.advection} L={r.L}" + (" fixed-point h" if r.h_sum != "float" else "")
                ax.plot(r.wall_per_time, r[col], "D", ms=5, label=lab)
            p = g[g.pareto].sort_values("wall_per_time")
            ax.step(p["wall_per_time"], p[col], "k--", lw=0.6, where="post", label="Pareto front (centre error)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("wall time per physical time unit [s/δt]")
            ax.set_ylabel({"err_position": "max centre error [δx]", "err_psi6": "error of ⟨|Ψ6|⟩"}[col])
            ax.set_title(f"d = {d:g}, Pe = {pe:g}", fontsize=9)
            ax.legend(fontsize=6)
    save_figure(fig, out, "accuracy_speed")

    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    colors = {"ok": "#38a169", "non_finite": "#e53e3e", "left_subdomain": "#dd6b20", "area_runaway": "#805ad5"}
    for st, g in smap.groupby("status"):
        ax.scatter(g["d"], g["dt"], c=colors.get(st, "k"), label=st, s=30, zorder=3)

    dgrid = np.geomspace(smap["d"].min(), smap["d"].max(), 200)
    m = ModelParams()
    loc = [2.0 * 0.5 / stability(m, Numerics(dt=0.5), d).local for d in dgrid]
    area = 2.0 * 0.5 / stability(m, Numerics(dt=0.5), 1.0).area
    ax.plot(dgrid, loc, "k-", lw=1, label="local bound (diffusion + reaction + interaction)")
    ax.axhline(area, color="k", ls="--", lw=1, label="area-mode bound")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.25 * smap["dt"].max())
    ax.set_xlabel("deformability d")
    ax.set_ylabel("Δt [δt]")
    ax.set_title("forward Euler: where it fails (N = 36, forced runs)", fontsize=9)
    ax.legend(fontsize=7)
    save_figure(fig, out, "stability_map")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m analysis.accuracy_speed",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_version(p)
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu, cuda or cuda:N (default auto)")
    p.add_argument(
        "--out",
        default="results/accuracy",
        help="directory for accuracy_speed.csv, stability_map.csv and their figures (default results/accuracy)",
    )
    p.add_argument(
        "--quick", action="store_true", help="short scene and fewer Δt: a CPU smoke run (≈ 8 min on 2 cores)"
    )
    p.add_argument("--copies", type=int, default=None, help="scene copies per batch (default 32 on CUDA, 1 on CPU)")
    p.add_argument(
        "--stability-steps",
        type=int,
        default=2000,
        help="forced steps of each (d, Δt) replica of the stability map (default 2000)",
    )
    p.add_argument("--skip-chart", action="store_true", help="only the stability map (minutes), not the chart")
    a = p.parse_args(argv)

    device = resolve_device(a.device)
    copies = a.copies or (32 if device.startswith("cuda") else 1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    smap = stability_map(device, a.stability_steps)
    smap.to_csv(out / "stability_map.csv", index=False)
    agree = (smap["status"] == "ok") == smap["predicted_stable"]
    print(f"stability map: {agree.sum()}/{len(smap)} replicas behave as the analytic bound predicts")
    print(smap[~agree].to_string(index=False) if (~agree).any() else "  (all)")
    if a.skip_chart:
        return 0
    df = chart(device, out, a.quick, copies)
    df.to_csv(out / "accuracy_speed.csv", index=False)
    draw(df, smap, out)
    cols = [
        "d",
        "variant",
        "status",
        "err_position",
        "err_area",
        "err_profile",
        "err_psi6",
        "err_msd",
        "wall_per_time",
        "site_updates_per_s",
        "pareto",
    ]
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(df[cols].to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
