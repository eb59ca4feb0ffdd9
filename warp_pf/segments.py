"""A batch's production segments (``seg_NNNNN.npz``, checkpoint_every steps each): made from the sub-runs
that reported progress, with |Ψ6|(t) and ⟨|ΔN_nn|⟩(t) computed frame by frame as they are made (and, with
run.keep = "series", the field snapshots reduced to their per-cell structure rows), then verified and
gathered into the batch's production series.
"""

from __future__ import annotations

import numpy as np

from .analysis.neighbors import BondOrder
from .analysis.structure import STRUCTURE_COLUMNS, eccentricity, local_overlap, shape_index
from .config import Sweep
from .files import load_verified_npz
from .results import BatchFiles
from .rows import FULL_SERIES, MSD_SERIES, SAMPLE_SERIES


class BatchDamaged(Exception):
    """A file of the running batch changed after it was written."""


def merge_parts(parts: list[dict], fe, box: tuple[int, int], cfg: Sweep) -> dict:
    """One production segment from the sub-runs that reported progress.

    |Ψ6|(t) and ⟨|ΔN_nn|⟩(t) are computed here, frame by frame (the same numbers as from the whole
    series), and the positions kept for the MSD are those on the ``msd_every`` grid of absolute steps,
    so a segment does not depend on where a run was cut.  With run.keep = "series" that is all it
    holds of the positions, and field snapshots are reduced to their structure rows right away
    (``structure_step``, ``structure_<name>``): a RESULTS_DIR that travels mid-run carries neither
    full trajectories nor fields."""

    pos = np.concatenate([np.asarray(t["position"]) for t in parts])
    out = {k: np.concatenate([np.asarray(t[k]) for t in parts]) for k in ("step", "time")}
    S, B, N = pos.shape[:3]
    # all replicas' frames in one call (same box and N): the frames are independent, and many of them
    # let BondOrder spread the work over processes
    bo = BondOrder(box).compute(pos.transpose(1, 0, 2, 3).reshape(B * S, N, 2))
    out["psi6"] = bo.psi6.reshape(B, S).T.copy()
    out["defects"] = bo.defects.reshape(B, S).T.copy()
    pr = cfg.protocol
    keep = (out["step"] - pr.production_start) % pr.msd_stride == 0
    out["msd_step"] = out["step"][keep].astype(np.int64)
    out["msd_position"] = pos[keep]
    series = cfg.run.keep == "series"
    if not series:
        out["position"] = pos
        for k in ("theta", "area"):
            out[k] = np.concatenate([np.asarray(t[k]) for t in parts])
    if fe:
        snaps = [t for t in parts if "fields" in t and len(t["field_step"])]
        if series:
            rows = structure_rows(
                box,
                {"step": out["step"], "position": pos},
                ((t["field_step"], t["fields"], t["field_offsets"]) for t in snaps),
            )
            for k, v in rows.items():
                out[f"structure_{k}"] = v.astype(np.int64) if k == "step" else v
        elif snaps:
            out["fields"] = np.concatenate([t["fields"] for t in snaps])
            out["field_offsets"] = np.concatenate([t["field_offsets"] for t in snaps])
            out["field_step"] = np.concatenate([t["field_step"] for t in snaps]).astype(np.int64)
        else:
            out["field_step"] = np.zeros(0, np.int64)
    return out


def load_segment(files: BatchFiles, k: int, digest: str) -> dict:
    try:
        return load_verified_npz(files.segment(k), digest)
    except ValueError as e:
        raise BatchDamaged(f"production segment {e}") from None


def gather(files: BatchFiles, segments: list[str], cfg: Sweep) -> dict:
    """The production series of all segments (verified), without the field snapshots: every sample's
    step, time, |Ψ6|, ⟨|ΔN_nn|⟩ (and positions, angles, areas when kept), the MSD's positions, and
    (series mode) the snapshots' structure rows under ``structure``, all read in one pass."""
    pr = cfg.protocol
    want = {"step": pr.samples, "msd_step": pr.production_steps // pr.msd_stride}
    keys = [*SAMPLE_SERIES, *MSD_SERIES] + (list(FULL_SERIES) if cfg.run.keep == "full" else [])
    parts: dict[str, list] = {k: [] for k in keys}
    rows: dict[str, list] = {k: [] for k in ("step", *STRUCTURE_COLUMNS)}
    for k, digest in enumerate(segments):
        z = load_segment(files, k, digest)
        missing = [key for key in keys if key not in z]
        if missing:  # e.g. written by a version whose segments held positions only
            raise BatchDamaged(f"segment {k} lacks {missing} (an older segment layout)")
        for key in keys:
            parts[key].append(z[key])
        if "structure_step" in z and len(z["structure_step"]):
            for key in rows:
                rows[key].append(z[f"structure_{key}"])
    if not segments:
        raise BatchDamaged("no production segments")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["structure"] = {k: np.concatenate(v) if v else np.zeros((0,)) for k, v in rows.items()}
    for key, n in want.items():
        if len(out[key]) != n:
            raise BatchDamaged(
                f"segments hold {len(out[key])} of the {n} {key.replace('_step', '')} samples of production"
            )
    return out


def field_blocks(files: BatchFiles, segments: list[str]):
    for k, digest in enumerate(segments):
        z = load_segment(files, k, digest)
        if "fields" in z and len(z["field_step"]):
            yield z["field_step"], z["fields"], z["field_offsets"]


def structure_rows(box: tuple[int, int], samples: dict, blocks) -> dict:
    """Per-snapshot, per-cell structure of a batch from its field snapshots: neighbour count ``n_nn`` and
    mean neighbour distance ``d_nn`` (Voronoi bonds of the centres), local overlap ``chi``, area ``area``
    of the φ = 1 contour, shape index ``q`` and eccentricity ``ecc`` (docs/model.md §5), each (F, B, N),
    with ``step`` (F,): what ``run.keep = "series"`` keeps of the fields."""

    out: dict[str, list] = {k: [] for k in ("step", *STRUCTURE_COLUMNS)}
    for step, value, offsets in blocks:
        idx = np.searchsorted(samples["step"], step)
        for k in range(len(step)):
            B, N = value.shape[1], value.shape[2]
            frame = {c: np.full((B, N), np.nan, np.float32) for c in STRUCTURE_COLUMNS}
            for b in range(B):
                bo = BondOrder(box, workers=1).compute(samples["position"][idx[k], b][None])
                frame["n_nn"][b], frame["d_nn"][b] = bo.n_nn[0], bo.d_nn[0]
                frame["chi"][b] = local_overlap(value[k, b], offsets[k, b], box)
                for n in range(N):
                    sh = shape_index(value[k, b, n])
                    frame["area"][b, n] = sh.area if sh.closed else np.nan
                    frame["q"][b, n] = sh.shape_index
                    frame["ecc"][b, n] = eccentricity(value[k, b, n])
            out["step"].append(int(step[k]))
            for c in STRUCTURE_COLUMNS:
                out[c].append(frame[c])
    return {k: np.asarray(v) for k, v in out.items()}
