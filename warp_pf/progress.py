"""Progress of one batch: a tqdm bar on a terminal, plain log lines otherwise.

It is told the batch's absolute step after every chunk (``progress(step)``).  The
first call fixes the origin, so after a resume the bar starts where the batch
stands and the rate and ETA count only the steps done in this process.

Within its first seconds a run says something: :meth:`Progress.start` prints one line
before the batch is built (its kernels compile then, the first time), and the first line
after the origin comes as soon as ``first_after`` seconds of steps have run (the batch's
first chunks are short on the CPU, :mod:`warp_pf.batch`), not after the full interval.  That
line measures the load factor this process really gets — wall time over its thread's CPU
time since the origin — and gives the ETA from it beside the plan's estimate (``planned``
seconds), so an estimate made before the run's own processes competed is corrected at once.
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
        planned: float | None = None,
        first_after: float = 3.0,
        cpu_clock=time.thread_time,
    ):
        self.total, self.sites, self.label = int(total_steps), int(sites_per_step), label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval, self.clock, self.cpu_clock = interval, clock, cpu_clock
        self.origin: int | None = None
        self.step = 0
        self.t0 = self.last = self.c0 = 0.0
        self.bar = None
        self.position = position  # the bar's line on a terminal when several batches run at once
        self.planned, self.first_after = planned, first_after  # the plan's seconds for this batch (None: unknown)
        self.first_done = False

    def start(self, what: str = "") -> None:
        """One line before the batch is built (the first run of a configuration compiles its kernels then)."""
        print(f"[{self.label}] started{': ' + what if what else ''}", file=self.stream, flush=True)

    def load(self) -> float:
        """Wall time / this thread's CPU time since the origin: 1 on a core of its own, 2 when it gets half of
        one (Warp runs a CPU launch on the calling thread, so its CPU time is the steps')."""
        cpu = self.cpu_clock() - self.c0
        wall = self.clock() - self.t0
        return max(1.0, wall / cpu) if cpu > 0 else 1.0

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
            self.origin, self.step, self.t0, self.c0 = step, step, self.clock(), self.cpu_clock()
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
        first = not self.first_done and now - self.t0 >= self.first_after
        if first or now - self.last >= self.interval or self.step >= self.total:
            self.last, self.first_done = now, True
            r, eta = self.rate(), self.eta()
            extra = ""
            if first:  # the estimate corrected by the load this process measured over its first seconds
                plan = f" against the plan's ≈ {_eta(self.planned)}" if self.planned is not None else ""
                extra = (
                    f": ≈ {_eta(now - self.t0 + eta)} of steps in all{plan}, at the load × {self.load():.2f} this "
                    f"process measured over its first {now - self.t0:.0f} s"
                )
            print(
                f"[{self.label}] step {self.step}/{self.total} {r:.1f} steps/s {r * self.sites:.2e} site-upd/s "
                f"ETA {_eta(eta)}{extra}",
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
