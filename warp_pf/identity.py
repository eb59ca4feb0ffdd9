"""What a batch is: its spec, its manifest and the code that computed it.

A *batch* is one launch group of (N, d, Pe, replica) tasks (:class:`BatchSpec`: the packing in
:mod:`warp_pf.plan` makes them, but what a spec holds is what its manifest is made of, so the two
change together and live here).  Its
*manifest* — the config hash, its points, replicas and seeds, the shard and the code
version — is carried by every file the batch writes (its batch directory, checkpoint
records, trajectory and table), so a rerun or a merge can tell which files belong to
which batch of which sweep; :func:`manifest_id` keys its checkpoints.  :func:`provenance`
records where results came from (not compared).

This module imports neither Warp nor the simulator: whatever checks results needs no GPU.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ._version import __version__
from .config import Sweep

PLAN_FORMAT = 2  # of manifests and plan.json: a change makes every older file another batch's


@dataclass
class BatchSpec:
    """One launch group: replicas of one N, box and subdomain side L."""

    id: int
    n: int
    box: tuple[int, int]
    L: int = 41
    d: list[float] = field(default_factory=list)
    Pe: list[float] = field(default_factory=list)
    replica: list[int] = field(default_factory=list)
    seed: list[int] = field(default_factory=list)

    @property
    def B(self) -> int:
        return len(self.d)

    @property
    def N(self) -> int:
        return self.n * self.n

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BatchSpec:
        return cls(
            id=int(d["id"]),
            n=int(d["n"]),
            box=(int(d["box"][0]), int(d["box"][1])),
            L=int(d["L"]),
            d=[float(x) for x in d["d"]],
            Pe=[float(x) for x in d["Pe"]],
            replica=[int(x) for x in d["replica"]],
            seed=[int(x) for x in d["seed"]],
        )


def code_version() -> str:
    return __version__


def provenance() -> dict:
    """Where results came from (recorded, not compared): git commit of the code, Warp version."""
    out: dict = {"warp_pf": code_version(), "git": None}
    try:
        import warp

        out["warp"] = warp.__version__
    except ImportError:  # pragma: no cover
        out["warp"] = None
    try:
        r = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if r.returncode == 0:
            out["git"] = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def manifest(cfg: Sweep, spec: BatchSpec) -> dict:
    """What a batch is: every file of the batch carries this, and a rerun reuses a file only if it matches."""
    return {
        "format": PLAN_FORMAT,
        "config_hash": cfg.config_hash,
        "code_version": code_version(),
        "shard": cfg.run.shard,
        "batch": spec.id,
        "n": spec.n,
        "box": list(spec.box),
        "L": spec.L,
        "d": list(spec.d),
        "Pe": list(spec.Pe),
        "replica": list(spec.replica),
        "seed": list(spec.seed),
    }


def manifest_id(man: dict) -> str:
    return hashlib.sha256(json.dumps(man, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def manifest_difference(found: dict, expected: dict) -> str:
    """A short human description of how two manifests differ ('' if equal)."""
    if not isinstance(found, dict):
        return "no readable manifest"
    keys = sorted(set(found) | set(expected))
    diff = [k for k in keys if found.get(k) != expected.get(k)]
    if not diff:
        return ""
    parts = []
    for k in diff[:3]:
        a, b = found.get(k), expected.get(k)
        if isinstance(a, list) and len(json.dumps(a)) > 40:
            parts.append(f"{k} differs")
        else:
            parts.append(f"{k} {a!r} ≠ {b!r}")
    return ", ".join(parts) + (" …" if len(diff) > 3 else "")
