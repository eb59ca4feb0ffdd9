"""The CPU kernels (issue 38) against the CUDA kernels at one lane, and one batch on several threads.

On the CPU, launches of one lane per block run :func:`warp_pf.kernels.step_kernels` ``(cpu=True)``: row
loops that read φ in place and a separate gather of h by box rows, instead of the CUDA path's staged
tile and per-site h scatter.  Both walk a cell's sites in the same order and add the same terms in the
same order (h: cell after cell at every site; the per-cell sums: site after site), so they are asked to
agree bit for bit, in float h as in fixed-point h — any rounding difference is a change of the
arithmetic, not reduction order.  The NumPy reference (tests/test_reference.py) and the lanes tier
(tests/test_lanes.py, whose one-lane runs now use these kernels) check the physics.

Threads: a step's cells, then its h rows (and replicas), are split between threads; each site of h is
still summed by one thread in cell order and each replica's health folded in cell order, so every
number is the same at any thread count, float h included.  Timing is the bench's business
(``python -m warp_pf.bench --device cpu --threads 1 2``), not a test's.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warp_pf import ConfigError, Numerics, Simulator, kernels
from warp_pf import simulator as S

POINTS = [(0.3, 20.0), (2.0, 15.0)]  # fast cells: advection and re-centring act within the runs
STEPS = 150


def _run(precision="float64", integrator="euler", h_sum="float", points=POINTS, steps=STEPS, threads=1, **kw):
    nm = Numerics(precision=precision, integrator=integrator, h_sum=h_sum)
    seeds = list(range(8, 8 + len(points)))
    sim = Simulator.lattice(points, n=3, seeds=seeds, numerics=nm, device="cpu", threads=threads, **kw)
    assert sim.threads == threads
    sim.advance(steps)
    return sim


def _state(sim) -> dict:
    s = sim.state_dict()
    s["com"] = sim.com.numpy()
    return {k: v for k, v in s.items() if isinstance(v, np.ndarray) and v.dtype != object and k != "meta"}


def _assert_bitwise(a: dict, b: dict, what: str) -> None:
    for k in a:
        assert np.array_equal(a[k], b[k]), f"{what}: {k} differs"


def _cuda_kernels_one_lane(monkeypatch, **kw):
    with monkeypatch.context() as m:
        m.setattr(S, "CPU_KERNELS", False)
        sim = _run(**kw)
        assert not sim._cpu
        return _state(sim)


FAST = [("float64", "euler", "float"), ("float32", "area_implicit", "fixed")]
SLOW = [
    ("float32", "euler", "float"),
    ("float64", "euler", "fixed"),
    ("float64", "area_implicit", "float"),
    ("float32", "area_implicit", "float"),
]


@pytest.mark.parametrize("precision,integrator,h_sum", FAST + [pytest.param(*c, marks=pytest.mark.slow) for c in SLOW])
def test_cpu_kernels_give_the_cuda_kernels_bits_at_one_lane(monkeypatch, precision, integrator, h_sum):
    sim = _run(precision, integrator, h_sum)
    assert sim._cpu
    _assert_bitwise(_state(sim), _cuda_kernels_one_lane(monkeypatch, precision=precision, integrator=integrator,
                                                         h_sum=h_sum), "CPU against CUDA kernels")  # fmt: skip


def test_a_blow_up_stops_its_replica_at_the_same_step_as_with_the_cuda_kernels(monkeypatch):
    # d = 0.005 is past forward Euler's local bound (forced): the middle replica fails, is frozen from the next
    # step on, and its neighbours run on; the health folding of the CPU gather gives the CUDA atomics' result
    pts = [(0.5, 1.0), (0.005, 1.0), (0.5, 1.0)]
    sim = _run("float32", points=pts, steps=300, force=True)
    assert list(sim.status) == ["ok", sim.status[1], "ok"] and sim.status[1] != "ok"
    assert 0 < sim.fail_step[1] < 300
    ref = _cuda_kernels_one_lane(monkeypatch, precision="float32", points=pts, steps=300, force=True)
    _assert_bitwise(_state(sim), ref, "blow-up")


@pytest.mark.parametrize(
    "B,threads,h_sum,native",
    [
        (1, 2, "fixed", True),  # one replica: the cells split, the h rows in two bands
        (1, 2, "float", True),  # float h too: a site is still summed by one thread, in cell order
        (3, 2, "float", True),  # replicas and cells split unevenly, two bands per replica
        (3, 2, "float", False),  # the same, the threads meeting in Python (where no native meeting is)
        pytest.param(2, 3, "fixed", True, marks=pytest.mark.slow),  # more threads than replicas, three bands
    ],
)
def test_threads_give_the_bits_of_one_thread(monkeypatch, B, threads, h_sum, native):
    monkeypatch.setattr(S, "NATIVE_THREADS", native)
    if native and S._native_meeting() is None:
        pytest.skip("no native meeting on this system")
    pts = [(0.3, 20.0), (2.0, 15.0), (1.0, 10.0)][:B]
    one = _state(_run(h_sum=h_sum, points=pts))
    # launches of 7 steps (then 3: STEPS = 150): the threads go in and out of their drives, meeting across
    # launches that begin at every state of the buffers' rotation (7 is prime to 2 and 3)
    sites = B * 9 * 41**2
    monkeypatch.setattr(S, "DRIVE_SITES", -(-7 * sites // threads))
    many = _run(h_sum=h_sum, points=pts, threads=threads)
    assert many._bands * B % threads == 0  # the gather's tasks split evenly
    assert many._drives() == native and (not native or many._drive_chunk() == 7)
    _assert_bitwise(one, _state(many), f"B = {B}, {threads} threads")


def test_a_thread_that_comes_late_leaves_its_cells_to_the_other_with_the_same_bits(monkeypatch):
    # thread 1 sleeps before each launch: thread 0 does its own share of the first steps, then thread 1's
    # (kernels.claim), and thread 1 joins in part-way through a step; every cell once a step, same bits
    import time

    if S._native_meeting() is None:
        pytest.skip("no native meeting on this system")
    one = _state(_run(points=POINTS[:1]))
    monkeypatch.setattr(S, "DRIVE_SITES", -(-7 * 9 * 41**2 // 2))  # launches of 7 steps
    sim = _run(points=POINTS[:1], steps=0, threads=2)
    cmd = sim._drive_cmd(1)

    class Late:
        def set_param_by_name(self, name, value):
            cmd.set_param_by_name(name, value)

        def launch(self):
            time.sleep(0.02)  # a 7-step launch takes ≈ 2 ms here
            cmd.launch()

    sim._thread_cmds[("drive", 1)] = Late()
    sim.advance(STEPS)
    _assert_bitwise(one, _state(sim), "thread 1 late at every launch")


def test_threads_stop_a_blow_up_as_one_thread_does():
    # the failing replica's cells are split between the threads: its health is folded once, in cell order
    pts = [(0.5, 1.0), (0.005, 1.0)]
    one = _run("float32", points=pts, steps=300, force=True)
    many = _run("float32", points=pts, steps=300, force=True, threads=2)
    assert many.status[1] != "ok" and list(many.fail_step) == list(one.fail_step)
    _assert_bitwise(_state(one), _state(many), "blow-up on 2 threads")
    frozen = many.fields()[0][1].copy()
    many.advance(10)
    np.testing.assert_array_equal(frozen, many.fields()[0][1])  # a stopped replica stays frozen


def test_a_checkpoint_of_a_threaded_run_resumes_on_one_thread_bit_for_bit(tmp_path):
    full = _run(h_sum="float", points=POINTS[:1], steps=100)
    full.advance(100)
    part = _run(h_sum="float", points=POINTS[:1], steps=100, threads=2)
    part.save_checkpoint(tmp_path / "c.npz")
    res = Simulator.from_checkpoint(tmp_path / "c.npz", device="cpu", threads=1)
    res.advance(100)
    _assert_bitwise(_state(full), _state(res), "resumed")


def test_the_thread_rules(monkeypatch):
    monkeypatch.delenv(S.CPU_THREADS_ENV, raising=False)
    assert S.resolve_threads("cpu", 1) == 1  # default: one thread
    assert S.resolve_threads("cpu", 1, 3) == 3 and S.resolve_threads("cpu", 1, "auto") == S.cpu_cores()
    monkeypatch.setenv(S.CPU_THREADS_ENV, "2")
    assert S.resolve_threads("cpu", 1) == 2
    # the CUDA kernels' scatter is not thread-safe: one thread with cooperative CPU blocks and on CUDA
    assert S.resolve_threads("cpu", 128) == 1 and S.resolve_threads("cuda:0", 128) == 1
    with pytest.raises(ConfigError, match="several threads run only the CPU kernels"):
        S.resolve_threads("cpu", 128, 2)
    monkeypatch.setenv(S.CPU_THREADS_ENV, "many")
    with pytest.raises(ConfigError, match="WARP_PF_CPU_THREADS = 'many'"):
        S.resolve_threads("cpu", 1)
    with pytest.raises(ConfigError, match="threads = 0"):
        S.resolve_threads("cpu", 1, 0)
    with pytest.raises(ConfigError, match="threads = 2.7: allowed a positive integer"):
        S.resolve_threads("cpu", 1, 2.7)
    assert S.resolve_threads("cpu", 1, 2.0) == 2
    # never more threads than cells
    monkeypatch.setenv(S.CPU_THREADS_ENV, "64")
    assert Simulator.lattice([(1.0, 0.0)], n=3, device="cpu").threads == 9


def _in_thread(fn, timeout=60):
    """``fn()`` on a thread of its own, waited for at most ``timeout`` s (a test that would hang fails
    instead); its exception, if any."""
    import threading

    box: list = []

    def go():
        try:
            fn()
        except BaseException as e:  # noqa: B036 - handed to the test
            box.append(e)

    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(timeout)
    assert not th.is_alive(), "still running: a thread waits at a meeting nobody comes to"
    return box[0] if box else None


@pytest.mark.parametrize("native", [True, False])
def test_an_error_on_one_thread_stops_every_thread_and_reaches_the_caller(monkeypatch, native):
    import time

    monkeypatch.setattr(S, "NATIVE_THREADS", native)
    if native and S._native_meeting() is None:
        pytest.skip("no native meeting on this system")
    monkeypatch.setattr(S, "DRIVE_SITES", 2 * 9 * 41**2)  # native: launches of 4 steps (2 threads)
    sim = _run(points=POINTS[:1], steps=2, threads=2)
    sim.prepare(10)
    waited = []

    class Fails:
        """Thread 1's launches: the recorded ones until launch ``fail_at`` raises — natively the second, once
        its partner waits inside its own second launch, at a meeting that thread 1 will never come to."""

        def __init__(self, cmd, fail_at):
            self.cmd, self.calls, self.fail_at = cmd, 0, fail_at

        def set_param_by_name(self, name, value):
            self.cmd.set_param_by_name(name, value)

        def launch(self):
            self.calls += 1
            if self.calls == self.fail_at:
                if native:
                    arrivals = sim._meeting.numpy()
                    t = time.monotonic()
                    while arrivals[0] < 1 and time.monotonic() - t < 10:
                        time.sleep(1e-4)
                    waited.append(arrivals[0] >= 1)
                raise RuntimeError("planted")
            self.cmd.launch()

    if native:
        sim._thread_cmds[("drive", 1)] = Fails(sim._thread_cmds[("drive", 1)], 2)
    else:
        key = next(k for k in sim._thread_cmds if k[0] == 1)  # thread 1's launches of one state
        sim._thread_cmds[key] = (Fails(None, 1), Fails(None, 1))
    step = sim.step
    err = _in_thread(lambda: sim.advance(10))  # the other thread waits at a meeting that is stopped, not forever
    assert isinstance(err, RuntimeError) and "planted" in str(err)
    assert waited == ([True] if native else [])  # natively, the partner was inside its launch, waiting
    assert sim.step == step  # the steps were not counted as done
    # and the state, no step's, is not used: not advanced, sampled nor saved
    for use in (lambda: sim.advance(1), sim.sample, sim.state_dict):
        with pytest.raises(RuntimeError, match="no step's"):
            use()


def test_ctrl_c_stops_every_thread_at_one_step_and_counts_it(monkeypatch):
    # SIGINT while two threads run: held until the launch every thread is in ends, then raised; the steps
    # done are counted and the run goes on from them as if never stopped
    import os
    import signal
    import threading

    if S._native_meeting() is None:
        pytest.skip("no native meeting on this system")
    monkeypatch.setattr(S, "DRIVE_SITES", -(-7 * 9 * 41**2 // 2))  # launches of 7 steps
    sim = _run(points=POINTS[:1], steps=0, threads=2)
    sim.prepare(7)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        sim.advance(10**7)
    timer.join()
    n = sim.step
    assert 0 < n < 10**7 and n % 7 == 0  # at the end of a launch of every thread
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is back
    sim.advance(5)
    _assert_bitwise(_state(_run(points=POINTS[:1], steps=n + 5)), _state(sim), f"interrupted at {n} steps")


def test_one_thread_stopped_between_launches_counts_the_steps_it_did(monkeypatch):
    # Ctrl-C reaches one thread between its launches: the state is that of the steps done, and counted
    monkeypatch.setattr(S, "DRIVE_SITES", 5 * 9 * 41**2)  # launches of 5 steps
    sim = _run(points=POINTS[:1], steps=0)
    cmd = sim._drive_cmd(0)

    class Interrupted:
        def __init__(self):
            self.calls = 0

        def set_param_by_name(self, name, value):
            cmd.set_param_by_name(name, value)

        def launch(self):
            self.calls += 1
            if self.calls == 3:
                raise KeyboardInterrupt
            cmd.launch()

    sim._thread_cmds[("drive", 0)] = Interrupted()
    with pytest.raises(KeyboardInterrupt):
        sim.advance(40)
    assert sim.step == 10  # two launches of 5
    sim._thread_cmds[("drive", 0)] = cmd
    sim.advance(STEPS - 10)
    _assert_bitwise(_state(_run(points=POINTS[:1])), _state(sim), "interrupted at 10 steps, then on to 150")


@pytest.mark.parametrize("kind", ["_LockBarrier", "_PthreadBarrier"])
def test_the_barriers_hold_threads_in_step_and_let_them_go_when_one_stops(kind):
    import threading

    cls = getattr(S, kind)
    if kind == "_PthreadBarrier" and not cls.available():
        pytest.skip("no pthread_barrier_wait in this C library")
    bar, arrived, late = cls(3), [0, 0, 0], []

    def run(t):
        for i in range(1, 201):
            arrived[t] = i
            if not bar.wait(t):
                return
            if min(arrived) < i:  # someone let through before every thread reached this meeting
                late.append((t, i))
            if t == 2 and i == 150:
                bar.abort(t)
                return

    threads = [threading.Thread(target=run, args=(t,)) for t in range(1, 3)]
    for th in threads:
        th.start()
    run(0)
    for th in threads:
        th.join(timeout=10)
    assert not any(th.is_alive() for th in threads)  # nobody left waiting once one stopped
    assert not late and arrived[2] == 150 and set(arrived[:2]) <= {150, 151}  # the others stop at the next meeting


ROUNDS, STOP_AT = 1000, 700


@wp.kernel(enable_backward=False, module="test_native_meeting")
def meet_rounds(
    meeting: wp.array(dtype=wp.int32),
    arrived: wp.array(dtype=wp.int32),
    late: wp.array(dtype=wp.int32),
    me: int,
    parties: int,
    spin: int,
    sysfn: wp.int64,
    futex: int,
):
    """Thread ``me`` meets the others ROUNDS times, counting those found behind it after a meeting; thread 2
    sets the stop slot after meeting STOP_AT and leaves."""
    for i in range(1, ROUNDS + 1):
        arrived[me] = i
        if kernels.meet(meeting, parties, spin, sysfn, futex) < 0:
            return
        for t in range(parties):
            if arrived[t] < i:  # someone let through before every thread reached this meeting
                late[me] = late[me] + 1
        if me == 2 and i == STOP_AT:
            meeting[3] = 1  # the stop slot
            return


@pytest.mark.parametrize("spin", [kernels.MEET_SPIN, 0])  # 0: every wait sleeps on the futex
def test_the_native_meeting_holds_threads_in_step_and_lets_them_go_when_one_stops(spin):
    import threading

    native = S._native_meeting()
    if native is None:
        pytest.skip("no native meeting on this system")
    meeting, arrived, late = (wp.zeros(n, dtype=wp.int32, device="cpu") for n in (kernels.MEET_SLOTS, 3, 3))

    def run(t, parties=3):
        wp.launch(meet_rounds, dim=1, inputs=[meeting, arrived, late, t, parties, spin, *native], device="cpu")

    run(0, 1)  # compiled before the threads start; alone, it never waits
    assert arrived.numpy()[0] == ROUNDS and not late.numpy().any()
    arrived.zero_()
    threads = [threading.Thread(target=run, args=(t,), daemon=True) for t in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=30)
    assert not any(th.is_alive() for th in threads)  # nobody left waiting once one stopped
    a = arrived.numpy()
    # the others stop at the meeting they are leaving or at the next one, never later
    assert not late.numpy().any() and a[2] == STOP_AT and set(a[:2]) <= {STOP_AT, STOP_AT + 1}


def test_the_futex_calls_the_meeting_makes_do_what_it_expects():
    # the meeting sleeps and wakes through libc's syscall with these numbers: a wrong one would make every
    # wait a 10 ms poll or a busy loop, which the meeting tests above would not see
    import ctypes
    import errno
    import time

    native = S._native_meeting()
    if native is None:
        pytest.skip("no native meeting on this system")
    addr, futex = native
    call = ctypes.CFUNCTYPE(ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_long, ctypes.c_long,
                            ctypes.c_void_p, ctypes.c_long, ctypes.c_long, use_errno=True)(addr)  # fmt: skip
    word = ctypes.c_int(7)

    class Limit(ctypes.Structure):  # the snippet's { long sec; long nsec; }
        _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]

    limit = Limit(0, 2_000_000)  # 2 ms
    wait, wake = 128, 129  # FUTEX_WAIT_PRIVATE, FUTEX_WAKE_PRIVATE
    assert call(futex, ctypes.addressof(word), wait, 6, ctypes.addressof(limit), 0, 0) == -1
    assert ctypes.get_errno() == errno.EAGAIN  # the word is not the value waited on, no sleep
    t = time.perf_counter()
    assert call(futex, ctypes.addressof(word), wait, 7, ctypes.addressof(limit), 0, 0) == -1
    assert ctypes.get_errno() == errno.ETIMEDOUT and time.perf_counter() - t >= 1.9e-3  # after the limit
    assert call(futex, ctypes.addressof(word), wake, 0x7FFFFFFF, None, 0, 0) == 0  # nobody to wake
