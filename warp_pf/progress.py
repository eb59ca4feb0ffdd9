"""Progress of one batch: a tqdm bar on a terminal, plain log lines otherwise.

It is told the batch's absolute step after every chunk (``progress(step)``).  The
first call fixes the origin, so after a resume the bar starts where the batch
stands and the rate and ETA count only the steps done in this process.
"""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(
        self,
        total_steps: int,
        sites_per_step: int,
        label: str,
        stream=None,
        tty: bool | None = None,
        interval: float = 10.0,
        clock=time.perf_counter,
        position: int | None = None,
    ):
        self.total, self.sites, self.label = int(total_steps), int(sites_per_step), label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval, self.clock = interval, clock
        self.origin: int | None = None
        self.step = 0
        self.t0 = self.last = 0.0
        self.bar = None
        self.position = position  # the bar's line on a terminal when several batches run at once

    def rate(self) -> float:
        """Steps per second since the origin (0 before any step was done here)."""
        dt = self.clock() - self.t0
        return (self.step - self.origin) / dt if self.origin is not None and dt > 0 else 0.0

    def eta(self) -> float:
        r = self.rate()
        return (self.total - self.step) / r if r > 0 else float("inf")

    def __call__(self, step: int) -> None:
        step = int(step)
        if self.origin is None:
            self.origin, self.step, self.t0 = step, step, self.clock()
            self.last = self.t0
            if self.tty:
                from tqdm import tqdm

                self.bar = tqdm(
                    total=self.total,
                    initial=step,
                    desc=self.label,
                    unit="step",
                    dynamic_ncols=True,
                    file=self.stream,
                    position=self.position,
                )
            elif step:
                print(f"[{self.label}] resuming at step {step}/{self.total}", file=self.stream, flush=True)
            return
        k, self.step = step - self.step, step
        if self.bar is not None:
            self.bar.update(k)
            self.bar.set_postfix_str(f"{self.rate() * self.sites:.2e} site-upd/s", refresh=False)
            return
        now = self.clock()
        if now - self.last >= self.interval or self.step >= self.total:
            self.last = now
            r, eta = self.rate(), self.eta()
            print(
                f"[{self.label}] step {self.step}/{self.total} {r:.1f} steps/s {r * self.sites:.2e} site-upd/s "
                f"ETA {_eta(eta)}",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _eta(s: float) -> str:
    if s == float("inf"):
        return "?"
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"
