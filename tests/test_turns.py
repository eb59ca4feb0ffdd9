"""Work in turns (warp_pf.turns): the scheduler's order and its failure handling, and simulators
advanced in turns giving what they give one after the other."""

from __future__ import annotations

import numpy as np
import pytest

from warp_pf import Numerics, Simulator
from warp_pf.turns import drain, interleave


def worker(name: str, n: int, log: list, fail: bool = False):
    def make():
        log.append((name, "start"))
        try:
            for i in range(n):
                log.append((name, i))
                yield
            if fail:
                raise RuntimeError(f"{name} failed")
            return name.upper()
        finally:
            log.append((name, "end"))

    return make


def test_interleave_runs_at_most_k_in_rotation_and_returns_in_task_order():
    log: list = []
    got = interleave([worker("a", 3, log), worker("b", 1, log), worker("c", 2, log)], k=2)
    assert got == ["A", "B", "C"]
    order = [e for e in log if e[1] != "end"]
    # a and b alternate; c starts in the slot b leaves, while a still runs
    assert order[:4] == [("a", "start"), ("a", 0), ("b", "start"), ("b", 0)]
    assert log.index(("c", "start")) < log.index(("a", "end"))
    running = 0
    for _, what in log:
        running += (what == "start") - (what == "end")
        assert running <= 2


def test_interleave_closes_the_others_and_raises_when_one_fails():
    log: list = []
    with pytest.raises(RuntimeError, match="b failed"):
        interleave([worker("a", 5, log), worker("b", 1, log, fail=True), worker("c", 1, log)], k=2)
    assert ("a", "end") in log  # closed at its last yield: its finally ran
    assert ("c", "start") not in log  # never started
    with pytest.raises(ValueError):
        interleave([], k=0)


def test_drain_returns_the_generators_value():
    log: list = []
    assert drain(worker("x", 4, log)()) == "X"
    assert [e for e in log if isinstance(e[1], int)] == [("x", i) for i in range(4)]


def _pair(device: str, stream: bool, precision: str = "float32") -> list[Simulator]:
    nm = Numerics(h_sum="fixed", precision=precision)
    return [
        Simulator.lattice([(0.5, 1.5), (2.0, 2.0)], n=3, seeds=[s, s + 1], numerics=nm, device=device, stream=stream)
        for s in (3, 11)
    ]


def _turns(sims: list[Simulator], rounds: int, steps: int) -> list[dict]:
    gens = [s.sampling(rounds * steps, steps) for s in sims]
    return interleave([lambda g=g: g for g in gens], k=len(gens))


def test_simulators_advanced_in_turns_give_what_they_give_one_after_the_other(device):
    alone = [s.run(120, 40) for s in _pair(device, stream=False)]
    sims = _pair(device, stream=True)
    together = _turns(sims, 3, 40)
    for a, b in zip(alone, together, strict=True):
        for key in ("step", "position", "theta", "area"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for s in sims:
        assert s.step == 120 == int(s._clock[s._cur].numpy()[0])  # the host's mirror is the device clock


def test_the_step_counter_mirrors_the_device_clock_through_relax_run_and_checkpoint(tmp_path):
    sim = Simulator.lattice([(1.0, 1.0)], n=3, seeds=[5], device="cpu")
    sim.relax(30)
    sim.advance(7, capture=False)
    sim.run(20, 10)
    assert sim.step == 57 == int(sim._clock[sim._cur].numpy()[0])
    sim.save_checkpoint(tmp_path / "c.npz")
    back = Simulator.from_checkpoint(tmp_path / "c.npz", device="cpu")
    assert back.step == 57 == int(back._clock[back._cur].numpy()[0])


def test_once_a_batch_stops_on_time_no_other_batch_starts(monkeypatch, tmp_path):
    """--stop-after: a batch that has not started when another one stopped on time is left for the resume
    (a fresh batch knows nothing of how long its first chunk takes, which on a GPU includes compiling)."""
    from types import SimpleNamespace

    from warp_pf import executors as EX
    from warp_pf.rows import BatchResult

    started = []

    def fake_turns(cfg, b, out, device, progress=None, deadline=None, stream=False):
        started.append(b.id)
        yield
        return BatchResult(b.id, "stopped" if b.id == 0 else "computed")

    monkeypatch.setattr(EX, "batch_turns", fake_turns)
    cfg = SimpleNamespace(protocol=SimpleNamespace(total_steps=10))
    batches = [SimpleNamespace(id=i, n=3, L=41, B=1) for i in range(4)]
    for k in (1, 2):
        started.clear()
        got = EX.LocalExecutor(k).run(cfg, batches, tmp_path, "cpu", deadline=1.0)
        assert [r.action for r in got][:k] == ["stopped", "computed"][:k]
        assert started == list(range(k)) and all(r.action == "not started" for r in got[k:])
