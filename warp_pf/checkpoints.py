"""A running batch's checkpoints: two generations in its directory (``ckpt_{0,1}.npz``), written
alternately, each with a record (``ckpt_{0,1}.json``) of its SHA-256 and of every production segment it
counts; a generation is used only if it and its segments verify (a damaged newest one falls back to the
older one, or to the start of the batch).
"""

from __future__ import annotations

import json
from pathlib import Path

from .files import atomic_save_npz, atomic_write_json, sha256_file
from .results import BatchFiles
from .simulator import Simulator


class Checkpoints:
    """Two checkpoint generations in a batch directory, written alternately, verified on load."""

    def __init__(self, files: BatchFiles, mid: str):
        self.files, self.mid = files, mid
        self.slot = 1  # the next save goes to 1 - slot

    def npz(self, slot: int) -> Path:
        return self.files.checkpoint(slot)

    def meta(self, slot: int) -> Path:
        return self.files.checkpoint_record(slot)

    def save(self, sim, segments: list[str]) -> None:
        slot = 1 - self.slot
        digest = atomic_save_npz(self.npz(slot), **sim.state_dict())
        atomic_write_json(
            self.meta(slot),
            {"manifest_id": self.mid, "step": sim.step, "sha256": digest, "segments": segments},
        )
        self.slot = slot

    def candidates(self, say) -> list[tuple[int, dict]]:
        """Readable generations of this batch, newest first."""
        out = []
        for slot in (0, 1):
            if not self.meta(slot).exists() and not self.npz(slot).exists():
                continue
            try:
                meta = json.loads(self.meta(slot).read_text())
                ok = meta["manifest_id"] == self.mid and isinstance(meta["segments"], list)
                int(meta["step"])
            except (OSError, ValueError, KeyError, TypeError):
                ok = False
            if ok:
                out.append((slot, meta))
            else:
                say(f"checkpoint generation {slot} has no valid record; not used")
        return sorted(out, key=lambda c: -int(c[1]["step"]))

    def resume(self, device: str, say, stream: bool = False):
        """(simulator, segment digests) from the newest generation that verifies, or (None, [])."""

        cands = self.candidates(say)
        for k, (slot, meta) in enumerate(cands):
            step = int(meta["step"])
            older = "; trying the older one" if k + 1 < len(cands) else ""
            try:
                if sha256_file(self.npz(slot)) != meta["sha256"]:
                    raise ValueError("contents differ from what was written (checksum mismatch)")
                for j, digest in enumerate(meta["segments"]):
                    seg = self.files.segment(j)
                    if not seg.exists():
                        raise ValueError(f"the segment {seg.name} it counts is missing")
                    if sha256_file(seg) != digest:
                        raise ValueError(f"the segment {seg.name} it counts is damaged")
                sim = Simulator.from_checkpoint(self.npz(slot), device=device, stream=stream)
            except FileNotFoundError:
                say(f"checkpoint ckpt_{slot}.npz (step {step}) is missing{older}")
                continue
            except Exception as e:  # any failure to load means this generation is unusable
                say(f"checkpoint ckpt_{slot}.npz (step {step}) is not usable ({e}){older}")
                continue
            if sim.step != step:
                say(f"checkpoint ckpt_{slot}.npz holds step {sim.step}, its record says {step}{older}")
                continue
            self.slot = slot
            say(f"resuming from {'the older ' if k else ''}checkpoint ckpt_{slot}.npz (step {step})")
            return sim, list(meta["segments"])
        if cands:
            say("no usable checkpoint: the batch starts over")
        return None, []
