"""Work in turns: generators that queue device work, yield, and wait for it when resumed.

A batch (:func:`warp_pf.batch.batch_turns`) and the simulator's stepping
(:meth:`warp_pf.simulator.Simulator.advancing`) are written as generators that yield right
after they queue work on the device.  Driven one at a time (:func:`drain`) they are the plain
sequential calls; driven in turns (:func:`interleave`) several batches on their own CUDA streams
each have work queued on the card while the others wait, so batches too small to fill the card
run at the same time instead of one after the other.  On the CPU a launch runs when it is issued,
so turns change the order of the work, never its results.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterable
from typing import Any, TypeVar

R = TypeVar("R")


def drain(gen: Generator[Any, Any, R]) -> R:
    """Run a generator to its end and return its return value."""
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value


def interleave(tasks: Iterable[Callable[[], Generator[Any, Any, R]]], k: int) -> list[R]:
    """Run the generators the ``tasks`` make, at most ``k`` at once, one turn each in rotation.

    A task is started (its generator made) when a slot is free, in the given order; the results
    come back in that order.  If one raises (or the caller is interrupted), the others still
    running are closed (``GeneratorExit`` at their last yield: what they finished is kept, as
    after a kill) and the exception propagates.
    """
    if k < 1:
        raise ValueError(f"k = {k}: at least one task at a time")
    pending = list(enumerate(tasks))
    results: dict[int, R] = {}
    active: list[tuple[int, Generator]] = []
    try:
        while pending or active:
            while pending and len(active) < k:
                i, make = pending.pop(0)
                active.append((i, make()))
            for item in list(active):
                i, gen = item
                try:
                    next(gen)
                except StopIteration as stop:
                    results[i] = stop.value
                    active.remove(item)
    finally:
        for _, gen in active:
            gen.close()
    return [results[i] for i in sorted(results)]
