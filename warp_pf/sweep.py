"""Ensemble runner: ``python -m warp_pf.sweep grid.toml [--dry-run] [--set k=v] [--device D]``.

One TOML file describes a sweep over the (d, Pe) grid with replicas (schema in
:mod:`warp_pf.config` and the README).  All (d, Pe, replica) tasks of one N are
packed into as few batches as fit the device; each batch runs relax → equilibrate
→ production, checkpointing every ``protocol.checkpoint_every`` steps, then is
analysed and written as one H5MD file plus its rows of the replica table.

Crash safety: every file is written atomically (temporary file + rename).  A batch
is finished when its row file ``tables/replicas_batch_XXX.csv`` exists; finished
batches are never rerun or rewritten.  An unfinished batch resumes from its last
checkpoint and its completed production segments, so a resumed sweep gives the
same numbers as an uninterrupted one (bitwise on CPU).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import config as C
from .io import atomic_write_csv, atomic_write_json, write_h5md
from .params import ConfigError, param_table
from .simulator import Simulator, atomic_save_npz, resolve_device

TIMING_COLUMNS = ("wall_time", "site_updates_per_s")


@dataclass
class BatchSpec:
    """One launch group: replicas of one N, box and subdomain size."""

    id: int
    n: int
    box: tuple[int, int]
    d: list[float] = field(default_factory=list)
    Pe: list[float] = field(default_factory=list)
    replica: list[int] = field(default_factory=list)
    seed: list[int] = field(default_factory=list)

    @property
    def B(self) -> int:
        return len(self.d)


def bytes_per_replica(n: int, box: tuple[int, int], L: int, itemsize: int) -> int:
    """Device memory of one replica: two φ buffers, two h buffers, per-cell arrays."""
    N = n * n
    return 2 * N * L * L * itemsize + 2 * box[0] * box[1] * itemsize + N * 64


def batch_capacity(cfg: dict, n: int, device: str) -> int:
    nm = C.numerics_of(cfg)
    per = bytes_per_replica(n, C.box_of(cfg, n), nm.L, np.dtype(nm.np_dtype).itemsize)
    cap = cfg["run"]["max_batch"]
    if device.startswith("cuda"):
        import warp as wp

        from .simulator import init_warp

        init_warp()
        if wp.is_cuda_available():  # a SLURM login node plans for GPUs it does not have
            free = wp.get_device(device).free_memory
            cap = min(cap, max(1, int(0.5 * free // per)))
    return cap


def plan(cfg: dict, device: str) -> list[BatchSpec]:
    """Deterministic packing of every (n, d, Pe, replica) task into batches."""
    g = cfg["grid"]
    batches: list[BatchSpec] = []
    for n in C.sizes_of(cfg):
        tasks = [(d, pe, r) for d in g["d"] for pe in g["Pe"] for r in range(g["replicas"])]
        cap = batch_capacity(cfg, n, device)
        nb = math.ceil(len(tasks) / cap)
        size = math.ceil(len(tasks) / nb)
        for k in range(nb):
            spec = BatchSpec(len(batches), n, C.box_of(cfg, n))
            for d, pe, r in tasks[k * size : (k + 1) * size]:
                spec.d.append(d)
                spec.Pe.append(pe)
                spec.replica.append(r)
                spec.seed.append(C.task_seed(g["seed"], n, d, pe, r))
            batches.append(spec)
    return batches


# ---------------------------------------------------------------------- one batch
def _build(cfg: dict, spec: BatchSpec, device: str) -> Simulator:
    from .geometry import Box, triangular_lattice

    box = Box(*spec.box)
    sy = cfg["system"]
    return Simulator.from_centres(
        triangular_lattice(spec.n, box),
        box,
        list(zip(spec.d, spec.Pe, strict=True)),
        seeds=spec.seed,
        model=C.model_of(cfg),
        numerics=C.numerics_of(cfg),
        init_radius=sy["init_radius"],
        jitter=sy["jitter"],
        device=device,
        force=cfg["numerics"]["force_unstable"],
    )


def _checkpoint(sim: Simulator, path: Path, segments: int) -> None:
    atomic_save_npz(path, **sim.state_dict(), segments=np.array(segments))


def _load(path: Path, device: str) -> tuple[Simulator, int]:
    with np.load(path) as z:
        segments = int(z["segments"])
    return Simulator.load_checkpoint(path, device=device), segments


def run_batch(cfg: dict, spec: BatchSpec, out: str | os.PathLike, device: str = "auto", progress=None) -> pd.DataFrame:
    """Run (or resume, or just read back) one batch; returns its replica rows.

    Idempotent: a finished batch is read from ``tables/``; an unfinished one resumes
    from ``batches/batch_XXX/``.  ``progress(steps_done_now)`` is called as it goes.
    """
    out = Path(out)
    rows_path = out / "tables" / f"replicas_batch_{spec.id:03d}.csv"
    bdir = out / "batches" / f"batch_{spec.id:03d}"
    if rows_path.exists():
        shutil.rmtree(bdir, ignore_errors=True)
        return pd.read_csv(rows_path)
    device = resolve_device(device)
    bdir.mkdir(parents=True, exist_ok=True)
    ckpt = bdir / "checkpoint.npz"
    pr = cfg["protocol"]
    R, E, P = pr["relax_steps"], pr["equilibrate_steps"], pr["production_steps"]
    every, ck, chunk = pr["sample_every"], pr["checkpoint_every"], cfg["run"]["chunk"]
    if ckpt.exists():
        sim, segments = _load(ckpt, device)
    else:
        sim, segments = _build(cfg, spec, device), 0
    report = progress or (lambda k: None)
    report(sim.step)
    t0, step0 = time.perf_counter(), sim.step

    # relaxation (Pe = 0) and equilibration (motile), checkpointed on the same grid
    while sim.step < R + E:
        s = sim.step
        phase_end = R if s < R else R + E
        target = min(phase_end, (s // ck + 1) * ck)
        sim.set_motility(s >= R)
        while sim.step < target:
            k = min(chunk, target - sim.step)
            sim.advance(k, chunk=k)
            report(k)
        _checkpoint(sim, ckpt, segments)
    sim.set_motility(True)

    # production in segments of checkpoint_every steps, each saved before the checkpoint
    while sim.step < R + E + P:
        seg = min(ck, R + E + P - sim.step)
        tr = sim.run(seg, every, record_fields_every=pr["fields_every"] or None)
        report(seg)
        atomic_save_npz(bdir / f"seg_{segments:05d}.npz", **tr)
        segments += 1
        _checkpoint(sim, ckpt, segments)
    wall = time.perf_counter() - t0
    rate = spec.B * sim.N * sim.L**2 * (sim.step - step0) / wall if sim.step > step0 else np.nan

    samples = _gather(bdir, segments)
    rows, obs, msd = analyse_batch(cfg, spec, sim, samples)
    rows["wall_time"] = wall
    rows["site_updates_per_s"] = rate
    params = {k: rows[k].to_numpy() for k in ("d", "Pe", "alpha", "K", "v0", "seed", "replica")}
    params["status"] = rows["status"].to_numpy().astype(str)
    fields = {k: samples[k] for k in ("fields", "field_offsets", "field_step")} if "fields" in samples else None
    write_h5md(out / "trajectories" / f"batch_{spec.id:03d}.h5", spec.box, samples, params, obs, cfg, fields)
    atomic_write_json(out / "trajectories" / f"batch_{spec.id:03d}_msd.json", msd, indent=None)
    atomic_write_csv(rows_path, rows)
    shutil.rmtree(bdir, ignore_errors=True)
    return rows


def _gather(bdir: Path, segments: int) -> dict:
    parts = []
    for k in range(segments):
        with np.load(bdir / f"seg_{k:05d}.npz") as z:
            parts.append({key: z[key] for key in z.files})
    out = {key: np.concatenate([p[key] for p in parts]) for key in ("step", "time", "position", "theta", "area")}
    if "fields" in parts[0]:
        for key in ("fields", "field_offsets", "field_step"):
            out[key] = np.concatenate([p[key] for p in parts if key in p and len(p[key])])
    return out


def analyse_batch(cfg: dict, spec: BatchSpec, sim: Simulator, samples: dict) -> tuple[pd.DataFrame, dict, dict]:
    """Per-replica observables of SPEC §5 from the production samples."""
    from analysis.msd import d_eff, msd_fft
    from analysis.neighbors import BondOrder
    from analysis.phases import dynamical_label, intermittency, label_method_a, label_method_b

    an = cfg["analysis"]
    th = thresholds_of(cfg)
    model, nm = sim.model, sim.numerics
    table = param_table(model, nm, np.asarray(spec.d), np.asarray(spec.Pe))
    sample_dt = cfg["protocol"]["sample_every"] * nm.dt
    status = sim.status
    S = len(samples["step"])
    psi6 = np.full((S, spec.B), np.nan)
    defects = np.full((S, spec.B), np.nan)
    rows, msd_out = [], {"lag_time": (np.arange(S) * sample_dt).tolist(), "value": []}
    for b in range(spec.B):
        pos = samples["position"][:, b]
        bo = BondOrder(spec.box).compute(pos)
        psi6[:, b], defects[:, b] = bo.psi6, bo.defects
        m = msd_fft(pos)
        msd_out["value"].append(m.tolist())
        de = d_eff(m, np.arange(S) * sample_dt, table[b, 7], model.Dr, tuple(an["deff_window"]))
        inter = intermittency(bo.defects, sample_dt, model.Dr, th.defects, th.min_duration)
        ok = status[b] == "ok"
        psi_mean, psi_var = float(bo.psi6.mean()), float(bo.psi6.var())
        row = {
            "N": spec.n**2,
            "n": spec.n,
            "d": spec.d[b],
            "Pe": spec.Pe[b],
            "alpha": table[b, 0],
            "K": table[b, 1],
            "v0": table[b, 7],
            "replica": spec.replica[b],
            "seed": spec.seed[b],
            "batch": spec.id,
            "status": status[b],
            "fail_step": int(sim.fail_step[b]),
            "border_max": float(sim.border_max[b]),
            "D_eff": de.value if ok else np.nan,
            "psi6_mean": psi_mean if ok else np.nan,
            "psi6_var": psi_var if ok else np.nan,
            "psi6_n": S if ok else 0,
            "psi6_sem": math.sqrt(psi_var / S) if ok else np.nan,
            "defects_mean": float(bo.defects.mean()) if ok else np.nan,
            "n_jumps": inter.n_jumps if ok else -1,
            "fraction_liquid": inter.fraction_liquid if ok else np.nan,
        }
        row["label_dynamical"] = dynamical_label(row["D_eff"], th) if ok else status[b]
        row["label_A"] = label_method_a(row["D_eff"], row["psi6_sem"], th) if ok else status[b]
        row["label_B"] = label_method_b(row["D_eff"], row["n_jumps"], th) if ok else status[b]
        rows.append(row)
    return pd.DataFrame(rows), {"psi6": psi6, "defects": defects}, msd_out


def thresholds_of(cfg: dict):
    from analysis.phases import Thresholds

    an = cfg["analysis"]
    return Thresholds(
        an["d_eff_threshold"], an["psi6_sem_threshold"], an["defect_threshold"], an["min_duration"], an["min_jumps"]
    )


# ---------------------------------------------------------------------- tables
def aggregate(rows: pd.DataFrame, cfg: dict) -> pd.DataFrame:
    """One row per (N, d, Pe) from the replica rows (healthy replicas only).

    D_eff: mean of the replicas' D̄_eff (the least-squares slope is linear in the
    MSD, so this equals the fit of the replica-averaged MSD).  psi6_sem: SPEC §5,
    std of the pooled |Ψ6| series / √(all samples); psi6_replica_spread: std of
    the replica means / √(replicas).  n_jumps: the most any replica shows.
    """
    from analysis.phases import dynamical_label, label_method_a, label_method_b, structural_label

    th = thresholds_of(cfg)
    out = []
    for (N, d, Pe), g in rows.groupby(["N", "d", "Pe"], sort=True):
        ok = g[g["status"] == "ok"]
        n_ok = len(ok)
        r = {
            "N": N,
            "d": d,
            "Pe": Pe,
            "alpha": g["alpha"].iloc[0],
            "K": g["K"].iloc[0],
            "v0": g["v0"].iloc[0],
            "replicas": len(g),
            "n_ok": n_ok,
        }
        if n_ok:
            n = ok["psi6_n"].to_numpy(float)
            m = ok["psi6_mean"].to_numpy(float)
            v = ok["psi6_var"].to_numpy(float)
            mean = float((n * m).sum() / n.sum())
            pooled_var = float((n * (v + (m - mean) ** 2)).sum() / n.sum())
            r.update(
                D_eff=float(ok["D_eff"].mean()),
                psi6_mean=mean,
                psi6_sem=math.sqrt(pooled_var / n.sum()),
                psi6_replica_spread=float(m.std(ddof=1) / math.sqrt(n_ok)) if n_ok > 1 else np.nan,
                defects_mean=float(ok["defects_mean"].mean()),
                n_jumps=int(ok["n_jumps"].max()),
                fraction_liquid=float(ok["fraction_liquid"].mean()),
            )
            r["label_dynamical"] = dynamical_label(r["D_eff"], th)
            r["label_A"] = label_method_a(r["D_eff"], r["psi6_sem"], th)
            r["label_B"] = label_method_b(r["D_eff"], r["n_jumps"], th)
            r["label_structural"] = structural_label(mean)
        else:
            r.update(
                D_eff=np.nan,
                psi6_mean=np.nan,
                psi6_sem=np.nan,
                psi6_replica_spread=np.nan,
                defects_mean=np.nan,
                n_jumps=-1,
                fraction_liquid=np.nan,
                label_dynamical="failed",
                label_A="failed",
                label_B="failed",
                label_structural="failed",
            )
        r["wall_time"] = float(g["wall_time"].sum() / max(len(g), 1))
        r["site_updates_per_s"] = float(g["site_updates_per_s"].mean())
        out.append(r)
    return pd.DataFrame(out)


# ---------------------------------------------------------------------- driver
def check_output_dir(out: Path, cfg: dict, new_run: bool) -> None:
    """Refuse to mix configs in one output directory (``--new-run`` moves the old one aside)."""
    stored = out / "config.json"
    if not stored.exists():
        return
    old = json.loads(stored.read_text())
    a, b = C.physics_key(old), C.physics_key(cfg)
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    if not diff:
        return
    if new_run:
        aside = out.with_name(out.name + time.strftime(".old-%Y%m%d-%H%M%S"))
        out.rename(aside)
        print(f"moved the previous run to {aside}", file=sys.stderr)
        return
    shown = ", ".join(f"{k}: {a.get(k)!r} → {b.get(k)!r}" for k in diff[:6])
    raise ConfigError(
        f"{out} holds a run with a different config ({shown}{' …' if len(diff) > 6 else ''}); "
        "use another run.output, or --new-run to move the old results aside"
    )


def versions(device: str) -> dict:
    import warp as wp

    from . import __version__

    return {
        "warp_pf": __version__,
        "warp": wp.__version__,
        "numpy": np.__version__,
        "pandas": pd.__version__,
        "python": platform.python_version(),
        "device": device,
        "device_name": wp.get_device(device).name,
        "host": platform.node(),
    }


def describe_plan(cfg: dict, batches: list[BatchSpec]) -> str:
    pr = cfg["protocol"]
    steps = pr["relax_steps"] + pr["equilibrate_steps"] + pr["production_steps"]
    nm = C.numerics_of(cfg)
    isz = np.dtype(nm.np_dtype).itemsize
    lines = [
        f"grid: d = {cfg['grid']['d']}",
        f"      Pe = {cfg['grid']['Pe']}",
        f"      {len(cfg['grid']['d']) * len(cfg['grid']['Pe'])} points × {cfg['grid']['replicas']} replicas "
        f"× N in {[n * n for n in C.sizes_of(cfg)]}",
        f"protocol: relax {pr['relax_steps']}, equilibrate {pr['equilibrate_steps']}, produce "
        f"{pr['production_steps']} steps, sample every {pr['sample_every']} "
        f"({pr['production_steps'] // pr['sample_every']} samples), checkpoint every {pr['checkpoint_every']}",
        f"{len(batches)} batch(es):",
    ]
    total = 0
    for b in batches:
        mem = b.B * bytes_per_replica(b.n, b.box, nm.L, isz)
        upd = b.B * b.n**2 * nm.L**2 * steps
        total += upd
        lines.append(
            f"  batch {b.id:3d}: N = {b.n**2:4d}, box {b.box[0]}×{b.box[1]}, {b.B} replicas, "
            f"{mem / 2**20:.1f} MiB on the device, {upd:.3e} cell-site updates"
        )
    lines.append(
        f"total {total:.3e} cell-site updates ≈ {_duration(total / 1.0e11)} at 1e11/s (H100 class), "
        f"{_duration(total / 5.0e7)} at 5e7/s (one CPU core)"
    )
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    """tqdm bar on a terminal, plain log lines otherwise."""

    def __init__(self, total_steps: int, sites_per_step: int, label: str):
        self.total, self.sites, self.label = total_steps, sites_per_step, label
        self.done, self.t0, self.last = 0, time.perf_counter(), 0.0
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total_steps, desc=label, unit="step", dynamic_ncols=True)

    def __call__(self, k: int) -> None:
        if k == 0:
            return
        self.done += k
        dt = max(time.perf_counter() - self.t0, 1e-9)
        rate = self.done / dt
        if self.bar is not None:
            self.bar.update(k)
            self.bar.set_postfix_str(f"{rate * self.sites:.2e} site-upd/s")
        elif time.perf_counter() - self.last > 10 or self.done >= self.total:
            self.last = time.perf_counter()
            eta = (self.total - self.done) / rate if rate > 0 else float("inf")
            print(
                f"[{self.label}] step {self.done}/{self.total} {rate:.1f} steps/s "
                f"{rate * self.sites:.2e} site-upd/s ETA {eta:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    def close(self):
        if self.bar is not None:
            self.bar.close()


def finish(cfg: dict, out: Path, tables: list[pd.DataFrame]) -> pd.DataFrame:
    rows = pd.concat(tables, ignore_index=True).sort_values(["N", "d", "Pe", "replica"]).reset_index(drop=True)
    atomic_write_csv(out / "replicas.csv", rows)
    points = aggregate(rows, cfg)
    atomic_write_csv(out / "points.csv", points)
    if cfg["analysis"]["figure"]:
        from analysis.phase_diagram import draw_phase_diagram

        draw_phase_diagram(points, out / "figures")
    return points


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("config", help="grid.toml")
    p.add_argument("--dry-run", action="store_true", help="print the expanded plan and exit")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key, e.g. protocol.production_steps=1e5 (repeatable)",
    )
    p.add_argument("--device", help="override run.device (auto, cpu, cuda, cuda:N)")
    p.add_argument("--out", help="override run.output")
    p.add_argument("--new-run", action="store_true", help="move an existing run with another config aside")
    a = p.parse_args(argv)
    try:
        overrides = [C.parse_override(s) for s in a.set]
        if a.device:
            overrides.append(("run.device", a.device))
        if a.out:
            overrides.append(("run.output", a.out))
        cfg = C.resolve(C.load_toml(a.config), overrides)
        device = resolve_device("cuda:0" if cfg["run"]["device"] == "cuda" else cfg["run"]["device"])
        batches = plan(cfg, device)
        if a.dry_run:
            print(describe_plan(cfg, batches))
            return 0
        out = Path(cfg["run"]["output"])
        check_output_dir(out, cfg, a.new_run)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", cfg)
    atomic_write_json(out / "versions.json", versions(device))
    atomic_write_json(out / "plan.json", [asdict(b) for b in batches])
    print(describe_plan(cfg, batches), file=sys.stderr)
    from .executors import make_executor

    try:
        tables = make_executor(cfg).run(cfg, batches, out, device)
        points = finish(cfg, out, tables)
    except KeyboardInterrupt:
        print(
            "interrupted: finished batches and the last checkpoints are kept; rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    rows = pd.read_csv(out / "replicas.csv")
    bad = rows[rows["status"] != "ok"]
    for _, r in bad.iterrows():
        print(
            f"replica d={r['d']:g} Pe={r['Pe']:g} #{r['replica']}: {r['status']} at step {r['fail_step']}",
            file=sys.stderr,
        )
    cols = ["N", "d", "Pe", "D_eff", "psi6_mean", "psi6_sem", "label_dynamical", "label_A", "label_B"]
    print(points[cols].to_string(index=False))
    print(f"results in {out}/ (points.csv, replicas.csv, trajectories/, figures/)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
