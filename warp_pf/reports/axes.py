"""Axis helpers every figure of a sweep shares: the tick labels' size, limits that keep markers off the frame,
and enough labels on a log axis.  (Importing this module does not select a matplotlib backend.)"""

from __future__ import annotations

import numpy as np

#: tick labels of every figure here [pt]: readable at the size a figure is printed (7 pt was not)
TICK_SIZE = 9


def marker_margin(v: np.ndarray, log: bool, frac: float = 0.08) -> tuple[float, float]:
    """Axis limits around the grid values ``v`` that keep a marker off the frame: ``frac`` of the span (of
    the log span on a log axis) beyond the outer values, and for a single value ±``frac``·max(|v|, 1) — a
    tile's half-width would have put a one-Pe grid's markers on the frame once the legend's headroom
    was added."""
    v = np.asarray(v, dtype=np.float64)
    if len(v) == 1:
        h = frac * max(abs(v[0]), 1.0)
        return v[0] - h, v[0] + h
    if log:
        f = (v[-1] / v[0]) ** frac
        return v[0] / f, v[-1] * f
    span = v[-1] - v[0]
    return v[0] - frac * span, v[-1] + frac * span


def log_ticks(lo: float, hi: float, least: int = 3) -> list[float]:
    """Ticks for a log axis from ``lo`` to ``hi``: 1, 2, 5 × 10^k inside it, or every 1 … 9 × 10^k when
    those give fewer than ``least`` (a range under a decade labelled at its decades alone shows one or
    two numbers)."""
    out: list[float] = []
    for subs in ((1.0, 2.0, 5.0), tuple(float(k) for k in range(1, 10))):
        out = [
            m * 10.0**e
            for e in range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
            for m in subs
            if lo * (1 - 1e-9) <= m * 10.0**e <= hi * (1 + 1e-9)
        ]
        if len(out) >= least:
            break
    return out
