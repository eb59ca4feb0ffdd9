"""Batched simulator: state on the device, steps in captured graphs (CUDA) or in each CPU thread's native
drive, samples to NumPy.

A :class:`Simulator` advances ``B`` independent replicas of ``N`` cells in one
set of launches.  Replicas may differ in every per-replica parameter (d, Pe,
seed), never in N, box or subdomain size.

Example
-------
>>> from warp_pf import Simulator
>>> sim = Simulator.lattice([(0.1, 1.0), (2.0, 1.0)], n=6, seeds=[1, 2], device="cpu")
>>> sim.relax(1000)
>>> traj = sim.run(2000, sample_every=100)
>>> traj["position"].shape     # (samples, B, N, 2), unwrapped centres of mass
(20, 2, 36, 2)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import json
import math
import os
import platform
import signal
import sys
import threading
from collections.abc import Generator
from dataclasses import replace

import numpy as np
import warp as wp

from . import kernels
from .files import atomic_save_npz
from .geometry import Box, initial_disks, paper_box, triangular_lattice
from .params import (
    ADVECTIONS,
    DT,
    LAPLACIANS,
    V0,
    ConfigError,
    ModelParams,
    Numerics,
    check_cells,
    check_initial_radius,
    check_point,
    check_range,
    check_stability,
    check_subdomain,
    param_table,
)
from .turns import drain
from .warp_runtime import resolve_block_dim, resolve_device

STATUS_NAMES = {
    kernels.OK: "ok",
    kernels.AREA_RUNAWAY: "area_runaway",
    kernels.LEFT_SUBDOMAIN: "left_subdomain",
    kernels.NON_FINITE: "non_finite",
}
NO_FAIL = kernels.NO_FAIL
MAX_STEPS = np.iinfo(np.int32).max - 1


def check_rules(model: ModelParams, nm: Numerics, d, Pe, dt, force: bool = False) -> None:
    """The model's rules for replicas at (d, Pe) with time steps dt (all (B,)): cells the health checks
    can flag, a subdomain that holds a cell and the forward-Euler bound (both unless ``force``), each
    replica's point and step."""
    check_cells(model, nm)
    check_subdomain(model, nm, force=force)
    for b in range(len(d)):
        check_point(d[b], Pe[b], model)
        check_range("dt", dt[b], 0.0, None, lo_open=True)
        check_stability(model, replace(nm, dt=float(dt[b])), d[b], force=force)


#: CPU launches of one lane per block run the CPU kernels (``kernels.step_kernels(cpu=True)``); False runs the
#: CUDA kernels there instead, one lane per block (the CPU path before issue 38; tests compare the two)
CPU_KERNELS = True
#: environment switch: ``WARP_PF_CPU_THREADS`` = n (or ``auto``, see :func:`resolve_threads`) is the default
#: number of threads a CPU simulator's steps run on (``Simulator(threads=…)``; 1 when unset)
CPU_THREADS_ENV = "WARP_PF_CPU_THREADS"
#: ``threads = "auto"`` gives each thread at least this many cell-site updates a step (≈ 0.04 ms of a
#: core): the threads meet twice a step, and a much smaller share is lost to the meetings and to the
#: system's putting one thread off while the other waits.  N = 16 at L = 41 (26 896 a step) gets two
#: threads, 1.48× one thread (median of 15 rounds, docs/performance.md); N = 9 (15 129) keeps one
SITES_PER_THREAD = 2**13
#: The threads' steps run in native code (one launch a thread for many steps, meeting in the kernel:
#: ``kernels.meet``) where the system allows it (:func:`_native_meeting`); False: one launch a thread
#: for each half step, meeting in Python (the path elsewhere; tests compare the two)
NATIVE_THREADS = True
#: cell-site updates a thread's native launch runs (then it returns to Python, where Ctrl-C is seen):
#: ≈ 0.1 s of a core
DRIVE_SITES = 2**24


def cpu_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_threads(device: str, block_dim: int, threads: int | str | None = None, sites: int | None = None) -> int:
    """Threads one simulator's steps run on: 1 on CUDA and with cooperative CPU blocks (the CUDA kernels,
    whose h scatter is not thread-safe on the CPU); on the CPU ``threads``, by default
    :data:`CPU_THREADS_ENV` or 1.  ``"auto"``: every core, but no more than ``sites`` (cell-site updates a
    step) over :data:`SITES_PER_THREAD`."""
    asked = threads is not None
    if threads is None:
        threads = os.environ.get(CPU_THREADS_ENV, "1").strip() or "1"
    if threads == "auto":
        threads = cpu_cores() if sites is None else max(1, min(cpu_cores(), sites // SITES_PER_THREAD))
    try:
        p = int(threads)
        if isinstance(threads, float) and threads != p:  # 2.7 threads is no count
            p = 0
    except (TypeError, ValueError):
        p = 0
    if p < 1:
        src = "threads" if asked else CPU_THREADS_ENV
        raise ConfigError(f"{src} = {threads!r}: allowed a positive integer or 'auto'")
    if device != "cpu" or block_dim != 1:
        if asked and p > 1:
            where = "on CUDA" if device != "cpu" else f"with cooperative CPU blocks (block_dim = {block_dim})"
            raise ConfigError(f"threads = {p}: several threads run only the CPU kernels, not {where}")
        return 1
    return p


def _native_meeting() -> tuple[int, int] | None:
    """(address of the C library's ``syscall``, the futex call's number) where the threads of one batch can
    meet in native code (:func:`warp_pf.kernels.meet`): Linux on x86-64 or aarch64.  Else None, and they
    meet in Python between launches."""
    global _MEETING
    if _MEETING is None:
        futex = {"x86_64": 202, "aarch64": 98}.get(platform.machine())  # the kernel's; a 64-bit process:
        found: tuple[int, int] | tuple[()] = ()
        if sys.platform.startswith("linux") and futex is not None and ctypes.sizeof(ctypes.c_void_p) == 8:
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                found = (int(ctypes.cast(libc.syscall, ctypes.c_void_p).value), futex)
            except (OSError, AttributeError):
                pass
        _MEETING = found
    return _MEETING or None


_MEETING: tuple[int, int] | tuple[()] | None = None


class _DeferredSignals:
    """While active (and in the main thread, where Python runs signal handlers), SIGINT and SIGTERM are
    noted instead of acted on; on leaving, the handlers in place before come back and the first signal
    noted is passed to its own (Ctrl-C then raises KeyboardInterrupt there), unless an exception is
    already on its way.  The threads of one batch use this to stop together at a step that is every
    thread's (:meth:`Simulator._drive`)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, active: bool = True):
        self.active = active and threading.current_thread() is threading.main_thread()
        self.pending: list[int] = []
        self.saved: dict[int, object] = {}

    def __enter__(self):
        if self.active:
            for sig in self.SIGNALS:
                self.saved[sig] = signal.signal(sig, lambda num, frame: self.pending.append(num))
        return self

    def __exit__(self, kind, exc, tb) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
        if self.pending and kind is None:
            sig = self.pending[0]
            handler = self.saved.get(sig)
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), sig)


class _LockBarrier:
    """A barrier of ``parties`` threads on plain locks, each thread waiting on a lock of its own that the last
    to arrive releases: native lock waits, none of ``threading.Barrier``'s condition variable (a lock made,
    queued and notified per wait).  :meth:`wait` returns False once the barrier is broken
    (:meth:`abort`), whoever waits."""

    def __init__(self, parties: int):
        self.parties = parties
        self.count = 0
        self.broken = False
        self.mutex = threading.Lock()
        self.gates = [threading.Lock() for _ in range(parties)]
        for g in self.gates:
            g.acquire()

    def wait(self, me: int) -> bool:
        with self.mutex:
            if self.broken:
                return False
            self.count += 1
            last = self.count == self.parties
            if last:
                self.count = 0
                for t, g in enumerate(self.gates):
                    if t != me:
                        g.release()
        if not last:
            self.gates[me].acquire()
        return not self.broken

    def abort(self, me: int) -> None:
        """Break the barrier: every thread waiting now or later goes on, and :meth:`wait` says so."""
        with self.mutex:
            if not self.broken:
                self.broken = True
                for g in self.gates:
                    if g.locked():
                        g.release()


class _PthreadBarrier:
    """A POSIX barrier (glibc's ``pthread_barrier_wait`` through ctypes, which releases the GIL): a thread
    woken in native code, no Python lock on the way (≈ half the cost of :class:`_LockBarrier` a meeting
    here).  A POSIX barrier cannot be broken, so :meth:`abort` names the meeting after which every thread
    stops — the next one of the thread that stops, which arrives there once more for itself: every thread
    meets at the same points, passes that meeting and then sees it."""

    _libc = None

    def __init__(self, parties: int):
        self.met = [0] * parties  # meetings each thread has come to
        self.stop_after: int | None = None
        self.buf = ctypes.create_string_buffer(128)  # a pthread_barrier_t (32 B on x86-64 glibc), room to spare
        if self._lib().pthread_barrier_init(self.buf, None, ctypes.c_uint(parties)) != 0:
            raise OSError("pthread_barrier_init failed")

    @classmethod
    def _lib(cls):
        if cls._libc is None:
            cls._libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return cls._libc

    @classmethod
    def available(cls) -> bool:
        try:
            return hasattr(cls._lib(), "pthread_barrier_wait")
        except OSError:
            return False

    def wait(self, me: int) -> bool:
        self.met[me] += 1
        self._libc.pthread_barrier_wait(self.buf)
        return self.stop_after is None or self.met[me] < self.stop_after

    def abort(self, me: int) -> None:
        if self.stop_after is None:
            self.stop_after = self.met[me] + 1
        self.met[me] += 1
        self._libc.pthread_barrier_wait(self.buf)

    def __del__(self):
        if self._libc is not None:
            self._libc.pthread_barrier_destroy(self.buf)


def _barrier(parties: int):
    """The threads' meeting point: a POSIX barrier where the C library has one, else one of locks."""
    return _PthreadBarrier(parties) if _PthreadBarrier.available() else _LockBarrier(parties)


def cell_seeds(seed: int, n_cells: int) -> np.ndarray:
    """Per-cell int32 noise keys hashed from a replica's seed (independent of the batch)."""
    ss = np.random.SeedSequence([int(seed), 0x5EED])
    return ss.generate_state(n_cells, dtype=np.uint32).view(np.int32)


def replica_rng(seed: int) -> np.random.Generator:
    """Generator for a replica's initial jitter and angles."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x1417]))


class Simulator:
    """B replicas of the multi-phase-field model, advanced together.

    Parameters
    ----------
    phi : (B, N, L, L) initial fields in per-cell subdomains
    offsets : (B, N, 2) int, global (x, y) of each subdomain's site (0, 0)
    theta : (B, N) initial propulsion angles [rad]
    d, Pe : (B,) deformability and Péclet number of each replica
    seeds : (B,) integer seeds (noise keys; a replica's noise depends on its seed only)
    box : periodic box
    model, numerics : constants and discretisation
    device : "auto", "cpu" or "cuda[:N]"
    force : run settings past the stability bound (for stability studies)
    dt : (B,) per-replica time steps (default ``numerics.dt`` for all); for stability studies
    block_dim : threads per cell block (default 128); on the CPU only with cooperative blocks on
        (``WARP_PF_CPU_BLOCKS=1``), else 1 there (see :func:`resolve_block_dim`)
    stream : on CUDA, run on a stream of its own (so that several simulators advancing in turn
        overlap on the card, see :meth:`advancing`); every launch, graph and copy of this
        simulator then goes to that stream and host reads wait for it alone.  No effect on CPU.
    threads : on the CPU, threads the steps run on (``"auto"``: every core the batch has work for;
        default ``WARP_PF_CPU_THREADS`` or 1): each step's cells, then its h rows, split between
        them; the same bits at any number (see :func:`resolve_threads`)

    A run stopped and resumed comes back through :meth:`from_checkpoint` (a file) or :meth:`from_state`
    (the arrays of :meth:`state_dict`), which also restore the step counter, pending shifts, h and the
    replicas' health.
    """

    def __init__(
        self,
        phi: np.ndarray,
        offsets: np.ndarray,
        theta: np.ndarray,
        d,
        Pe,
        seeds,
        box: Box,
        model: ModelParams | None = None,
        numerics: Numerics | None = None,
        device: str = "auto",
        force: bool = False,
        dt=None,
        block_dim: int | None = None,
        stream: bool = False,
        threads: int | str | None = None,
    ):
        self._build(
            phi, offsets, theta, d, Pe, seeds, box, model, numerics, device, force, dt, block_dim, stream, threads
        )

    @classmethod
    def from_state(
        cls,
        phi: np.ndarray,
        offsets: np.ndarray,
        theta: np.ndarray,
        d,
        Pe,
        seeds,
        box: Box,
        model: ModelParams | None = None,
        numerics: Numerics | None = None,
        device: str = "auto",
        force: bool = False,
        dt=None,
        block_dim: int | None = None,
        stream: bool = False,
        threads: int | str | None = None,
        *,
        step: int = 0,
        shift: np.ndarray | None = None,
        h: np.ndarray | None = None,
        sums: np.ndarray | None = None,
        com: np.ndarray | None = None,
        status: np.ndarray | None = None,
        fail_step: np.ndarray | None = None,
        border_max: np.ndarray | None = None,
    ) -> Simulator:
        """A simulator in a saved state: the constructor's arguments, and what a run adds to them.

        Parameters
        ----------
        step : value of the step counter
        shift : (B, N, 2) pending re-centring shifts
        h : (B, Ly, Lx) h field consistent with ``phi`` (rebuilt if None): float, or with
            ``numerics.h_sum = "fixed"`` the int64 counts of ``kernels.H_QUANTUM`` that
            :meth:`state_dict` saves (a float h is converted either way; one step rebuilds h from φ)
        sums, com : (B, N, ·) the block sums and centres that go with ``h`` (all three, or none)
        status, fail_step, border_max : (B,) the replicas' health so far
        """
        sim = cls.__new__(cls)
        restore = dict(
            step=step, shift=shift, h=h, sums=sums, com=com, status=status, fail_step=fail_step, border_max=border_max
        )
        sim._build(
            phi,
            offsets,
            theta,
            d,
            Pe,
            seeds,
            box,
            model,
            numerics,
            device,
            force,
            dt,
            block_dim,
            stream,
            threads,
            restore,
        )
        return sim

    def _build(
        self,
        phi,
        offsets,
        theta,
        d,
        Pe,
        seeds,
        box,
        model,
        numerics,
        device,
        force,
        dt,
        block_dim,
        stream,
        threads=None,
        restore=None,
    ) -> None:
        """The constructor's work; ``restore``: :meth:`from_state`'s saved state (None: a fresh start)."""
        r = restore or {}
        step, shift, h, sums, com = r.get("step", 0), r.get("shift"), r.get("h"), r.get("sums"), r.get("com")
        status, fail_step, border_max = r.get("status"), r.get("fail_step"), r.get("border_max")
        self.model = model or ModelParams()
        self.numerics = numerics or Numerics()
        self.box = box
        nm = self.numerics
        dtype = nm.np_dtype
        phi = np.asarray(phi)
        if phi.ndim != 4 or phi.shape[2] != phi.shape[3]:
            raise ConfigError(f"phi has shape {phi.shape}; expected (B, N, L, L)")
        B, N, L, _ = phi.shape
        if L != nm.L:
            raise ConfigError(f"phi subdomain side {L} differs from numerics.L = {nm.L}")
        if nm.h_sum == "fixed":
            if N > kernels.H_MAX_CELLS:
                raise ConfigError(
                    f"numerics.h_sum = 'fixed' holds at most {kernels.H_MAX_CELLS} cells per replica "
                    f"(int64 range of a site's sum), got N = {N}; use h_sum = 'float'"
                )
            if self.model.phi0 > kernels.H_PHI0_MAX:
                raise ConfigError(
                    f"numerics.h_sum = 'fixed' caps one cell's φ² at {kernels.H_CAP:g}, checked for "
                    f"model.phi0 ≤ {kernels.H_PHI0_MAX:g}; got phi0 = {self.model.phi0:g}; use h_sum = 'float'"
                )
        if box.Lx < L or box.Ly < L:
            raise ConfigError(
                f"box {box.Lx}×{box.Ly} is smaller than the subdomain L = {L}: a cell would overlap itself"
            )
        self.d = np.broadcast_to(np.asarray(d, dtype=np.float64), (B,)).copy()
        self.Pe = np.broadcast_to(np.asarray(Pe, dtype=np.float64), (B,)).copy()
        self.seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (B,)).copy()
        dts = np.full(B, nm.dt) if dt is None else np.broadcast_to(np.asarray(dt, np.float64), (B,)).copy()
        check_rules(self.model, nm, self.d, self.Pe, dts, force=force)
        offsets = np.asarray(offsets)
        theta = np.asarray(theta)
        if offsets.shape != (B, N, 2) or theta.shape != (B, N):
            raise ConfigError(f"offsets {offsets.shape} / theta {theta.shape} do not match phi {phi.shape}")
        if not np.all(np.isfinite(phi)):
            raise ConfigError("phi contains non-finite values")
        if not 0 <= step <= MAX_STEPS:
            raise ConfigError(f"step = {step}: allowed [0, {MAX_STEPS}]")

        self.B, self.N, self.L = B, N, L
        self.device = resolve_device(device)
        self.block_dim = resolve_block_dim(self.device, block_dim)
        # one lane per block on the CPU: the CPU kernels (row loops, h gathered by rows), else the CUDA ones
        self._cpu = CPU_KERNELS and self.device == "cpu" and self.block_dim == 1
        self.threads = min(resolve_threads(self.device, self.block_dim, threads, B * N * L * L), B * N)
        self.stream = wp.Stream(self.device) if stream and self.device != "cpu" else None
        self._pinned: dict[tuple, object] = {}  # host buffers of the reads on a private stream
        self._steps = int(step)  # the device clock's value, mirrored so reading it needs no sync
        self._table = param_table(self.model, nm, self.d, self.Pe)
        self._table[:, DT] = dts
        self.dt = dts
        self._motile = True
        dev = self.device
        wdt = wp.float32 if dtype == np.float32 else wp.float64
        self.wdtype = wdt

        # stored with a zero margin of kernels.PAD sites; the kernels.HELD outer rings are held at 0
        lap, adv = LAPLACIANS[nm.laplacian], ADVECTIONS[nm.advection]
        self._kern = kernels.step_kernels(L, lap, adv, nm.precision, nm.h_sum, cpu=self._cpu)
        P, LP, R = kernels.PAD, self._kern["LP"], kernels.HELD
        padded = np.zeros((B, N, LP, LP), dtype)
        padded[:, :, P + R : P + L - R, P + R : P + L - R] = phi[:, :, R : L - R, R : L - R]
        self.phi = [wp.array(padded, dtype=wdt, device=dev), wp.zeros(padded.shape, dtype=wdt, device=dev)]
        # three h buffers in rotation (read, scatter into, clear for the next step); int64 counts
        # of kernels.H_QUANTUM with h_sum = "fixed"
        hdt = self._kern["h_dtype"]
        self.h = [wp.zeros((B, box.Ly, box.Lx), dtype=hdt, device=dev) for _ in range(3)]
        # flat views: the kernels index the per-site arrays with one integer
        self._phi_flat = [p.flatten() for p in self.phi]
        self._phi_rows = [p.reshape((B * N * LP, LP)) for p in self.phi]
        self._h_flat = [h.flatten() for h in self.h]
        self._box = wp.vec2i(box.Lx, box.Ly)
        self.prm = wp.array(self._table.astype(dtype), dtype=wdt, device=dev)
        self.theta = wp.array(theta.astype(dtype), dtype=wdt, device=dev)
        self.offset = wp.array(offsets.astype(np.int32), dtype=wp.int32, device=dev)
        sh = np.zeros((B, N, 2), np.int32) if shift is None else np.asarray(shift, np.int32)
        self.shift = wp.array(sh, dtype=wp.int32, device=dev)
        self.com = wp.zeros((B, N, 2), dtype=wdt, device=dev)
        self.sums = wp.zeros((B, N, kernels.N_SUMS), dtype=wdt, device=dev)
        self.quad = wp.zeros((B, N, 3), dtype=wdt, device=dev) if nm.integrator == "area_implicit" else None
        if self._cpu:  # a step's per-cell results for the CPU kernels' h gather (kernels.CELL_FROZEN, …)
            self.cell_code = wp.zeros((B, N), dtype=wp.int32, device=dev)
            self.cell_border = wp.zeros((B, N), dtype=wdt, device=dev)
        # the h rows of a replica split into this many bands, so that B · bands tasks split evenly over the threads
        self._bands = self.threads // math.gcd(B, self.threads)
        self._thread_cmds: dict[tuple, object] = {}
        self._broken: str | None = None  # why the state is no step's (see _whole)
        # the threads' native meeting (kernels.MEET_SLOTS counters), and a 3-D stand-in for quad
        self._meeting = wp.zeros(kernels.MEET_SLOTS, dtype=wp.int32, device=dev) if self._cpu else None
        # each thread's share's claim counters, cells' then h tasks' (kernels.claim)
        self._claims = wp.zeros(2 * self.threads, dtype=wp.int64, device=dev) if self._cpu else None
        self._no_quad = wp.zeros((0, 0, 0), dtype=wdt, device=dev) if self._cpu else None
        st = np.zeros(B, np.int32) if status is None else np.asarray(status, np.int32)
        fs = np.full(B, NO_FAIL, np.int32) if fail_step is None else np.asarray(fail_step, np.int32)
        self.status_arr = wp.array(st, dtype=wp.int32, device=dev)
        self.fail_step_arr = wp.array(fs, dtype=wp.int32, device=dev)
        bm = np.zeros(B) if border_max is None else np.asarray(border_max)
        self.border_max_arr = wp.array(bm.astype(dtype), dtype=wdt, device=dev)
        seeds_arr = np.stack([cell_seeds(s, N) for s in self.seeds])
        self.cell_seed = wp.array(seeds_arr, dtype=wp.int32, device=dev)
        # the step count, in two buffers that rotate with φ (a step reads one, writes the other)
        self._clock = [wp.array(np.array([step], np.int32), dtype=wp.int32, device=dev) for _ in range(2)]
        self._cur = 0  # φ and clock buffer of the current state
        self._hq = 0  # h buffer of the current state
        self._graphs: dict[tuple[int, int, int], object] = {}

        if h is None or sums is None or com is None:
            if shift is not None and np.any(sh):
                raise ConfigError("a state with pending shifts needs its saved h, sums and com")
        else:
            self.h[self._hq].assign(self._h_stored(np.asarray(h)))
            self.sums.assign(np.asarray(sums, dtype)[:, :, : kernels.N_SUMS])
            self.com.assign(np.asarray(com, dtype))
        if self.stream is not None:  # the uploads above ran on the device's current stream
            self.stream.wait_stream(wp.get_device(dev).stream)
        if h is None or sums is None or com is None:
            self._measure()

    def _h_stored(self, h: np.ndarray) -> np.ndarray:
        """A given h (float, or int64 fixed-point counts) as this simulator's h buffers hold it."""
        fixed = self.numerics.h_sum == "fixed"
        if np.issubdtype(h.dtype, np.integer):
            return h.astype(np.int64) if fixed else (h * kernels.H_QUANTUM).astype(self.numerics.np_dtype)
        if fixed:
            return np.round(np.minimum(h.astype(np.float64), self.N * kernels.H_CAP) * kernels.H_SCALE).astype(np.int64)
        return h.astype(self.numerics.np_dtype)

    # ------------------------------------------------------------------ builders
    @classmethod
    def lattice(
        cls,
        points,
        n: int = 6,
        seeds=None,
        model: ModelParams | None = None,
        numerics: Numerics | None = None,
        spacing: float = 16.0,
        init_radius: float = 7.0,
        jitter: float = 0.5,
        **kw,
    ) -> Simulator:
        """Replicas of ``n × n`` cells on the paper's triangular lattice (docs/model.md §3).

        Parameters
        ----------
        points : sequence of (d, Pe), one per replica
        seeds : one integer per replica (default 0, 1, 2, …)
        """
        box = paper_box(n, spacing)
        centres = triangular_lattice(n, box)
        return cls.from_centres(centres, box, points, seeds, model, numerics, init_radius, jitter, **kw)

    @classmethod
    def from_centres(
        cls,
        centres: np.ndarray,
        box: Box,
        points,
        seeds=None,
        model: ModelParams | None = None,
        numerics: Numerics | None = None,
        init_radius: float = 7.0,
        jitter: float = 0.5,
        **kw,
    ) -> Simulator:
        """Replicas with disks of ``init_radius`` at ``centres`` (N, 2) in ``box``."""
        model = model or ModelParams()
        numerics = numerics or Numerics()
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        B = len(pts)
        if B == 0:
            raise ConfigError("points: need at least one (d, Pe) point")
        seeds = np.arange(B) if seeds is None else np.asarray(seeds, dtype=np.int64)
        if seeds.shape != (B,):
            raise ConfigError(f"seeds: need one seed per point ({B}), got {seeds.shape}")
        # the rules Simulator() applies, checked before any disk is drawn
        check_rules(model, numerics, pts[:, 0], pts[:, 1], np.full(B, numerics.dt), force=kw.get("force", False))
        check_initial_radius(model, numerics, init_radius)
        phis, offs, ths = [], [], []
        for s in seeds:
            rng = replica_rng(s)
            phi, off = initial_disks(centres, numerics.L, init_radius, model.phi0, jitter, rng, numerics.np_dtype)
            phis.append(phi)
            offs.append(off)
            ths.append(rng.uniform(-np.pi, np.pi, size=len(centres)))
        phi, off, th = np.stack(phis), np.stack(offs), np.stack(ths)
        return cls(phi, off, th, pts[:, 0], pts[:, 1], seeds, box, model, numerics, **kw)

    # ------------------------------------------------------------------ kernels
    def _cells(self):
        """The per-cell state and health limits, as the kernels' struct (built once)."""
        if getattr(self, "_cells_struct", None) is None:
            nm = self.numerics
            c = self._kern["Cells"]()
            c.offset, c.shift, c.com, c.theta, c.sums = self.offset, self.shift, self.com, self.theta, self.sums
            c.status, c.fail_step, c.border_max = self.status_arr, self.fail_step_arr, self.border_max_arr
            c.recentre, c.border_tol = float(nm.recentre), float(nm.border_tol)
            c.area_lo, c.area_hi = float(nm.area_range[0]), float(nm.area_range[1])
            if self._cpu:
                c.code, c.border = self.cell_code, self.cell_border
            self._cells_struct = c
        return self._cells_struct

    def _measure(self) -> None:
        """Rebuild h, reductions and centres from the current fields (no time step, no noise)."""
        q = self._hq
        with wp.ScopedStream(self.stream, sync_enter=False):
            for k in range(3):
                self.h[k].zero_()
        if self._cpu:
            cur = self._cur
            BN, cells = self.B * self.N, self._cells()
            inputs = [self._phi_flat[cur], self.prm, self.cell_seed, self._clock[cur], cells, 0]
            wp.launch(self._kern["measure"], dim=BN, inputs=inputs, block_dim=1, device=self.device)
            inputs = [self._phi_flat[cur], self._h_flat[q], self._clock[cur], self._box, 1, 0, cells]
            wp.launch(self._kern["gather"], dim=self.B, inputs=inputs, block_dim=1, device=self.device)
            return
        wp.launch_tiled(
            self._kern["measure"],
            dim=(self.B, self.N),
            inputs=[self._phi_flat[self._cur], self.prm, self.cell_seed, self._clock[self._cur], self._box],
            outputs=[self._h_flat[q], self._cells()],
            block_dim=self.block_dim,
            device=self.device,
            stream=self.stream,
        )

    def _share(self, part: int, parts: int) -> tuple[int, int, int, int]:
        """Thread ``part`` of ``parts``'s cells k0 … k1 − 1 of the flat (B·N) order and h tasks t0 … t1 − 1
        of the flat (B, bands) order, as (k0, k1, t0, t1)."""
        BN, tasks = self.B * self.N, self.B * self._bands
        return part * BN // parts, (part + 1) * BN // parts, part * tasks // parts, (part + 1) * tasks // parts

    def _cpu_launches(self, src: int, q: int, part: int = 0, parts: int = 1) -> list[tuple]:
        """The CPU kernels' launches of a step from φ buffer ``src`` and h buffer ``q``, thread ``part`` of
        ``parts``'s share: (kernel, dim, inputs) of its cells' update, then of its h tasks' gather."""
        dst = 1 - src
        k0, k1, t0, t1 = self._share(part, parts)
        cells, clock, hout = self._cells(), self._clock[src], self._h_flat[(q + 1) % 3]
        head = [self._phi_flat[src], self._h_flat[q], self.prm, self.cell_seed]
        # the third h buffer, which no kernel of this step reads: scratch rows for the cell kernels
        tail = [clock, self._box, self._phi_flat[dst], self._clock[dst], cells, k0, self._h_flat[(q + 2) % 3]]
        if self.quad is None:
            cell = (self._kern["update"], k1 - k0, [*head, *tail])
        else:
            cell = (self._kern["area_step"], k1 - k0, [*head, self.quad, *tail])
        gather = (self._kern["gather"], t1 - t0, [self._phi_flat[dst], hout, clock, self._box, self._bands, t0, cells])
        return [cell, gather]

    def _step(self) -> None:
        """One step from the current buffers into the next ones, which become current.

        CUDA kernels: the h buffer two ahead is cleared during the step (the next step scatters into it);
        CPU kernels: the gather writes the next h whole.
        """
        src, dst = self._cur, 1 - self._cur
        q = self._hq
        if self._cpu:
            for kernel, dim, inputs in self._cpu_launches(src, q):
                wp.launch(kernel, dim=dim, inputs=inputs, block_dim=1, device=self.device)
            self._cur = dst
            self._hq = (q + 1) % 3
            return
        hin, hout, hzero = (self._h_flat[(q + k) % 3] for k in range(3))
        tail_in = [self._clock[src], self._box]
        tail_out = [hout, hzero, self._clock[dst], self._cells()]
        if self.quad is None:
            wp.launch_tiled(
                self._kern["update"],
                dim=(self.B, self.N),
                inputs=[self._phi_rows[src], hin, self.prm, self.cell_seed, *tail_in],
                outputs=[self._phi_flat[dst], *tail_out],
                block_dim=self.block_dim,
                device=self.device,
                stream=self.stream,
            )
        else:
            wp.launch_tiled(
                self._kern["predict"],
                dim=(self.B, self.N),
                inputs=[self._phi_rows[src], hin, self.prm, self._clock[src], self._box, self._cells()],
                outputs=[self._phi_flat[dst], self.quad],
                block_dim=self.block_dim,
                device=self.device,
                stream=self.stream,
            )
            wp.launch_tiled(
                self._kern["correct"],
                dim=(self.B, self.N),
                inputs=[self._phi_flat[src], self.prm, self.cell_seed, self.quad, *tail_in],
                outputs=[self._phi_flat[dst], *tail_out],
                block_dim=self.block_dim,
                device=self.device,
                stream=self.stream,
            )
        self._cur = dst
        self._hq = (q + 1) % 3

    def _graph(self, n_steps: int):
        key = (n_steps, self._cur, self._hq)
        if key not in self._graphs:
            gc.collect()
            cur, hq = self._cur, self._hq
            try:
                with wp.ScopedCapture(device=self.device, stream=self.stream, force_module_load=True) as cap:
                    for _ in range(n_steps):
                        self._step()
            finally:
                self._cur, self._hq = cur, hq
            self._graphs[key] = cap.graph
        return self._graphs[key]

    def prepare(self, steps: int, chunk: int = 100) -> None:
        """Compile and capture every graph that ``advance(steps, chunk)`` will replay, without running it
        (on the CPU: compile and record each thread's drive).

        Timings that call this first measure stepping only (capture does not execute work).
        """
        steps = int(steps)
        chunk = max(1, min(int(chunk), steps)) if steps else 1
        sizes = {chunk, steps % chunk} - {0}
        cur, hq = self._cur, self._hq
        if self._drives():  # no graphs: each thread launches its drive
            for t in range(self.threads):
                self._drive_cmd(t)
            return
        if self.threads > 1:  # no graphs: each thread replays its recorded launches
            for t in range(self.threads):
                for s in range(6):
                    self._commands(t, (cur + s) % 2, (hq + s) % 3)
            return
        for k in sizes:
            for self._cur in (0, 1):
                for self._hq in (0, 1, 2):
                    self._graph(k)
        self._cur, self._hq = cur, hq

    def advance(self, steps: int, chunk: int = 100, capture: bool = True) -> None:
        """Advance every replica by ``steps`` time steps, with no host work per step: replayed graphs on
        CUDA, each thread's drive on the CPU (:meth:`_drive`).

        ``capture=False`` issues a step's launches one by one instead (for per-kernel profiling; one thread).
        ``chunk``: steps a CUDA graph holds (the CPU's drives run about :data:`DRIVE_SITES` a launch).
        """
        steps = int(steps)
        if steps < 0:
            raise ConfigError(f"steps = {steps}: must be ≥ 0")
        if self.step + steps > MAX_STEPS:
            raise ConfigError(f"step counter would pass {MAX_STEPS}")
        self._whole()
        if not capture and self.threads == 1:
            for _ in range(steps):
                self._step()
            self._steps += steps
            return
        if self._drives():
            self._drive(steps)
            return
        if self.threads > 1:
            self._advance_threads(steps)
            return
        chunk = max(1, min(int(chunk), steps)) if steps else 1
        done = 0
        while done < steps:
            k = min(chunk, steps - done)
            wp.capture_launch(self._graph(k), stream=self.stream)
            self._cur = (self._cur + k) % 2
            self._hq = (self._hq + k) % 3
            self._steps += k
            done += k

    def _commands(self, part: int, cur: int, hq: int) -> tuple:
        """Thread ``part``'s recorded launches of a step from state (``cur``, ``hq``)."""
        key = (part, cur, hq)
        if key not in self._thread_cmds:
            self._thread_cmds[key] = tuple(
                wp.launch(k, dim=dim, inputs=inputs, block_dim=1, device=self.device, record_cmd=True)
                for k, dim, inputs in self._cpu_launches(cur, hq, part, self.threads)
            )
        return self._thread_cmds[key]

    def _drives(self) -> bool:
        """Whether the steps run in the CPU kernels' drives (:meth:`_drive`): one thread, or several that
        can meet in native code (:func:`_native_meeting`)."""
        return self._cpu and (self.threads == 1 or (NATIVE_THREADS and _native_meeting() is not None))

    def _drive_cmd(self, part: int):
        """Thread ``part``'s recorded launch of ``kernels`` ``drive`` (its share of many steps, meeting the
        other threads in the kernel); each launch sets ``cur``, ``hq`` and ``steps``."""
        key = ("drive", part)
        if key not in self._thread_cmds:
            sysfn, futex = _native_meeting() or (0, 0)  # one thread never sleeps
            P = self.threads
            kern = self._kern["drive" if self.quad is None else "drive_area"]
            quad = self._no_quad if self.quad is None else self.quad
            head = [*self._phi_flat, *self._h_flat, *self._clock, self.prm, self.cell_seed, quad, self._box]
            tasks = [self.B * self.N, self.B * self._bands, self._bands, 0, 0, 0, 0, part, self._claims]
            inputs = [*head, self._cells(), *tasks, self._meeting, P, kernels.MEET_SPIN, sysfn, futex]
            self._thread_cmds[key] = wp.launch(
                kern, dim=1, inputs=inputs, block_dim=1, device=self.device, record_cmd=True
            )
        return self._thread_cmds[key]

    def _drive_chunk(self) -> int:
        """Steps a thread's drive runs a launch: about :data:`DRIVE_SITES` cell-site updates a thread."""
        return max(1, DRIVE_SITES * self.threads // (self.B * self.N * self.L**2))

    def _drive(self, steps: int) -> None:
        """``steps`` steps on :attr:`threads` threads, each running its share of every step in native code
        (``kernels`` ``drive``), in launches of :meth:`_drive_chunk` steps, the threads meeting twice a step
        inside the kernel.

        Ctrl-C (or SIGTERM) stops the run where every thread has ended the same launch: one thread sees it
        between launches; several threads hold it (:class:`_DeferredSignals`) and meet before each launch
        (a Python barrier, once every ≈ 0.1 s), where the caller's thread says whether they go on.  The
        steps done are counted and the signal then takes effect.  An error on one thread sets the meeting's
        stop slot instead: the others stop at their next meeting, in different steps, and the simulator
        refuses to go on (:meth:`_whole`); the error reaches the caller."""
        P, cur, hq = self.threads, self._cur, self._hq
        chunk = self._drive_chunk()
        cmds = [self._drive_cmd(t) for t in range(P)]
        meeting = self._meeting.numpy()  # a view: the stop slot is seen by the kernels at once
        meeting[:] = 0
        self._claims.zero_()
        errors: list[BaseException] = []
        done = [0] * P
        signals = _DeferredSignals(P > 1)
        barrier = threading.Barrier(P)
        go = [True]

        def launch(t: int) -> None:
            k = min(chunk, steps - done[t])
            cmd = cmds[t]
            cmd.set_param_by_name("cur", (cur + done[t]) % 2)
            cmd.set_param_by_name("hq", (hq + done[t]) % 3)
            cmd.set_param_by_name("first", done[t])
            cmd.set_param_by_name("steps", k)
            cmd.launch()
            done[t] += k

        def run(t: int) -> None:
            try:
                while True:
                    if t == 0:  # the caller's thread decides for all, before they meet
                        go[0] = done[0] < steps and not signals.pending and not meeting[3]
                    if P > 1:
                        barrier.wait()
                    if not go[0]:
                        return
                    launch(t)
            except threading.BrokenBarrierError:
                return
            except BaseException as e:  # noqa: B036 - passed on to the caller below, with the others stopped
                errors.append(e)
                stop()

        def stop() -> None:
            meeting[3] = 1
            barrier.abort()

        with signals:
            try:
                self._run_threads(run, stop)
            finally:
                if P == 1:  # the steps the device did: a Ctrl-C may come between a launch and its count
                    n = max(int(c.numpy()[0]) for c in self._clock) - self._steps
                elif errors or meeting[3]:
                    n = 0
                    self._broken = "a step on several threads stopped part-way"
                else:  # every thread ended the same launches
                    n = done[0]
                self._cur = (cur + n) % 2
                self._hq = (hq + n) % 3
                self._steps += n
            if errors:
                raise errors[0]

    def _run_threads(self, run, stop=None) -> None:
        """``run(t)`` on threads 1 … P − 1 and ``run(0)`` on the caller's, then wait for all.  On an exception
        here (Ctrl-C), ``stop()`` first; a second Ctrl-C while the threads are waited for stops them again and
        is raised once every thread has ended, so that none is left running in this simulator's buffers."""
        workers: list[threading.Thread] = []
        interrupted: BaseException | None = None
        try:
            for t in range(1, self.threads):
                workers.append(threading.Thread(target=run, args=(t,), daemon=True))
                workers[-1].start()
            run(0)
        except BaseException:
            if stop is not None:
                stop()
            raise
        finally:
            for w in workers:
                while w.is_alive():
                    try:
                        w.join()
                    except KeyboardInterrupt as e:
                        interrupted = e
                        if stop is not None:
                            stop()
        if interrupted is not None:
            raise interrupted

    def _advance_threads(self, steps: int) -> None:
        """``steps`` steps on :attr:`threads` threads: each runs its share of a step's cells, all wait, each
        runs its share of the h gather, all wait.  A Warp CPU launch releases the GIL while it runs, so the
        threads' kernels run at once (the CPU kernels use no tile storage, which Warp keeps per module).  An error
        on one thread (or Ctrl-C on the caller's) breaks the barrier: the others stop at their next meeting
        and the error reaches the caller, the steps not counted."""
        P, cur, hq = self.threads, self._cur, self._hq
        cmds = [[self._commands(t, (cur + s) % 2, (hq + s) % 3) for s in range(6)] for t in range(P)]
        barrier = _barrier(P)
        errors: list[BaseException] = []

        def run(t: int) -> None:
            mine = cmds[t]
            try:
                for s in range(steps):
                    cell, gather = mine[s % 6]
                    cell.launch()
                    if not barrier.wait(t):
                        return
                    gather.launch()
                    if not barrier.wait(t):
                        return
            except BaseException as e:  # noqa: B036 - passed on to the caller below, with the others stopped
                errors.append(e)
                barrier.abort(t)

        try:
            self._run_threads(run)
        except BaseException:
            self._broken = "a step on several threads stopped part-way"
            raise
        if errors:
            self._broken = "a step on several threads stopped part-way"
            raise errors[0]
        self._cur = (cur + steps) % 2
        self._hq = (hq + steps) % 3
        self._steps += steps

    def _whole(self) -> None:
        """Refuse to go on from a state that is no step's (threads stopped in different steps by an error or
        Ctrl-C): its fields, h and cells are partly advanced, so a sample or a checkpoint of it would be
        wrong.  Start again from the last checkpoint."""
        if self._broken:
            raise RuntimeError(f"this simulator's state is no step's ({self._broken}): resume from a checkpoint")

    def synchronize(self) -> None:
        """Wait until this simulator's queued work is done (its own stream only, where it has one)."""
        if self.stream is not None:
            wp.synchronize_stream(self.stream)
        elif self.device != "cpu":
            wp.synchronize_device(self.device)

    def advancing(self, steps: int, chunk: int = 100) -> Generator[None, None, None]:
        """:meth:`advance` in turns: queue the steps, yield, then wait for them.

        A scheduler that drives several simulators (each with ``stream=True``) through such
        generators queues every simulator's work before it waits for any, so their batches run
        on the card at the same time; on the CPU a launch runs when it is issued, so turns
        only interleave and every result is the same as run one after the other.
        """
        self.advance(steps, chunk)
        yield
        self.synchronize()

    # ------------------------------------------------------------------ protocol
    def set_motility(self, on: bool) -> None:
        """Switch self-propulsion on (each replica's v0) or off (v0 = 0, relaxation)."""
        t = self._table.copy()
        if not on:
            t[:, V0] = 0.0
        host = wp.array(t.astype(self.numerics.np_dtype), dtype=self.wdtype, device="cpu")
        wp.copy(self.prm, host, stream=self.stream)  # ordered after the launches that read prm
        self._motile = bool(on)

    def set_speeds(self, v0) -> None:
        """Override each replica's self-propulsion speed v0 [δx/δt] (normally Pe · D_r · R).

        For numerical studies at a fixed speed with frozen angles (D_r = 0).
        """
        self._table[:, V0] = np.broadcast_to(np.asarray(v0, np.float64), (self.B,))
        self.set_motility(self._motile)

    def relax(self, steps: int) -> None:
        """Passive relaxation at Pe = 0 (docs/model.md §3: cells grow to confluence)."""
        self.set_motility(False)
        try:
            self.advance(steps)
        finally:
            self.set_motility(True)

    def run(self, steps: int, sample_every: int, record_fields_every: int | None = None) -> dict:
        """Advance ``steps`` and sample every ``sample_every`` steps (:meth:`sampling` at once).

        Returns
        -------
        dict of NumPy arrays, S = steps // sample_every samples taken after each interval:
        ``step`` (S,), ``time`` (S,) [δt], ``position`` (S, B, N, 2) unwrapped centres of
        mass [δx] (float64), ``theta`` (S, B, N) [rad], ``area`` (S, B, N) ∫φ²/(πR²φ0²),
        ``status`` (B,) at the end; with ``record_fields_every`` also ``fields`` (F, B, N, L, L),
        ``field_offsets`` (F, B, N, 2) and ``field_step`` (F,).
        """
        return drain(self.sampling(steps, sample_every, record_fields_every))

    def sampling(
        self, steps: int, sample_every: int, record_fields_every: int | None = None
    ) -> Generator[None, None, dict]:
        """:meth:`run` in turns: yields after queuing each sampling interval (see :meth:`advancing`)
        and returns what :meth:`run` returns."""
        steps, sample_every = int(steps), int(sample_every)
        if sample_every <= 0 or steps % sample_every:
            raise ConfigError(f"steps = {steps} must be a positive multiple of sample_every = {sample_every}")
        if record_fields_every is not None and record_fields_every % sample_every:
            raise ConfigError("record_fields_every must be a multiple of sample_every")
        out: dict[str, list] = {"step": [], "position": [], "theta": [], "area": []}
        fields: dict[str, list] = {"fields": [], "field_offsets": [], "field_step": []}
        for _ in range(steps // sample_every):
            yield from self.advancing(sample_every)
            s = self.sample()
            for k in out:
                out[k].append(s[k])
            if record_fields_every and s["step"] % record_fields_every == 0:
                phi, off = self.fields()
                fields["fields"].append(phi)
                fields["field_offsets"].append(off)
                fields["field_step"].append(s["step"])
        res = {k: np.asarray(v) for k, v in out.items()}
        res["time"] = res["step"] * self.numerics.dt  # the batch's nominal Δt (see ``dt`` for per-replica)
        res["status"] = self.status
        if record_fields_every:
            res.update({k: np.asarray(v) for k, v in fields.items()})
        return res

    # ------------------------------------------------------------------ read-out
    @property
    def step(self) -> int:
        """The step counter (the device clock's value, kept on the host as well)."""
        return self._steps

    def _host(self, a) -> np.ndarray:
        """A device array as a NumPy array, once the work queued before this read is done."""
        return self._hosts(a)[0]

    def _hosts(self, *arrays) -> list[np.ndarray]:
        """Device arrays as NumPy arrays, once the work queued before this read is done.

        ``wp.array.numpy()`` copies on the legacy default stream, which waits for every blocking
        stream of the device; on a private stream the copies go through pinned buffers on that
        stream (all queued, then one wait), so a read waits for this simulator only.
        """
        if self.stream is None:
            return [a.numpy() for a in arrays]
        bufs = []
        for a in arrays:
            key = (a.shape, a.dtype, len(bufs))  # one buffer per slot: two reads of one shape in one call
            if key not in self._pinned:
                self._pinned[key] = wp.empty(a.shape, dtype=a.dtype, device="cpu", pinned=True)
            wp.copy(self._pinned[key], a, stream=self.stream)
            bufs.append(self._pinned[key])
        wp.synchronize_stream(self.stream)
        return [b.numpy().copy() for b in bufs]

    def sample(self) -> dict:
        """The recorded quantities now (one small device-to-host copy)."""
        self._whole()
        off, com, sums, theta = self._hosts(self.offset, self.com, self.sums, self.theta)
        return {
            "step": self.step,
            "position": off.astype(np.float64) + com.astype(np.float64),
            "theta": theta.astype(np.float64),
            "area": sums[:, :, kernels.S_AREA].astype(np.float64) / self.model.area0,
        }

    def fields(self) -> tuple[np.ndarray, np.ndarray]:
        """Current fields (B, N, L, L) and the (x, y) offsets of the frame they are in."""
        self._whole()
        off, shift = self._hosts(self.offset, self.shift)
        return self._window(self.phi[self._cur]), off - shift

    def _window(self, buf) -> np.ndarray:
        """The L × L subdomains of a padded field buffer, as a NumPy copy."""
        P = kernels.PAD
        return np.ascontiguousarray(self._host(buf)[:, :, P : P + self.L, P : P + self.L])

    def global_h(self) -> np.ndarray:
        """h(r) = Σ φ² of the current fields, (B, Ly, Lx), in the working precision."""
        h = self._host(self.h[self._hq])
        if self.numerics.h_sum == "fixed":
            return (h * kernels.H_QUANTUM).astype(self.numerics.np_dtype)
        return h.copy()

    @property
    def status(self) -> np.ndarray:
        """Per-replica status names ('ok', 'non_finite', 'left_subdomain', 'area_runaway')."""
        return np.array([STATUS_NAMES[int(c)] for c in self._host(self.status_arr)])

    @property
    def border_max(self) -> np.ndarray:
        """Largest |φ| seen on any cell's outermost evolving ring, per replica.

        How close cells came to their subdomain's edge; a replica is stopped once this
        passes ``numerics.border_tol``.
        """
        return self._host(self.border_max_arr).astype(np.float64)

    @property
    def fail_step(self) -> np.ndarray:
        """Step at which each replica was stopped (-1 if it is healthy)."""
        fs = self._host(self.fail_step_arr).astype(np.int64)
        return np.where(fs == NO_FAIL, -1, fs)

    def health_report(self) -> list[str]:
        """One line per stopped replica, for logs."""
        lines = []
        for b, (st, fs) in enumerate(zip(self.status, self.fail_step, strict=True)):
            if st != "ok":
                who = f"replica {b} (d={self.d[b]:g}, Pe={self.Pe[b]:g}, seed={self.seeds[b]})"
                lines.append(f"{who}: {st} at step {fs}")
        return lines

    # ------------------------------------------------------------------ checkpoints
    def allocated_bytes(self) -> int:
        """Bytes of the distinct Warp arrays this simulator holds [B] (views share their owner's pointer):
        what :func:`warp_pf.layout.replica_device_bytes` plans, as allocated, on either device."""
        seen: dict[int, int] = {}

        def visit(v):
            if isinstance(v, wp.array):
                seen[v.ptr] = max(seen.get(v.ptr, 0), v.capacity)
            elif isinstance(v, list | tuple):
                for x in v:
                    visit(x)
            elif isinstance(v, dict):
                for x in v.values():
                    visit(x)

        for v in vars(self).values():
            visit(v)
        return sum(seen.values())

    def state_dict(self) -> dict:
        """Everything the next step reads, as NumPy arrays (for checkpoints).

        ``h`` is saved as the buffers hold it: with ``numerics.h_sum = "fixed"`` the int64
        counts, exact, so a resumed run continues bit for bit.
        """
        self._whole()
        meta = {
            "model": self.model.to_dict(),
            "numerics": self.numerics.to_dict(),
            "box": [self.box.Lx, self.box.Ly],
            "motile": self._motile,
        }
        names = ("h", "sums", "com", "offsets", "shift", "theta", "status", "fail_step", "border_max")
        arrays = (self.h[self._hq], self.sums, self.com, self.offset, self.shift, self.theta)
        arrays += (self.status_arr, self.fail_step_arr, self.border_max_arr)
        return {
            "phi": self._window(self.phi[self._cur]),
            **dict(zip(names, self._hosts(*arrays), strict=True)),
            "step": np.array(self.step),
            "d": self.d,
            "Pe": self.Pe,
            "dt": self.dt,
            "seeds": self.seeds,
            "meta": np.array(json.dumps(meta)),
        }

    def save_checkpoint(self, path: str | os.PathLike) -> None:
        """Write the full state atomically; :meth:`from_checkpoint` resumes it exactly."""
        atomic_save_npz(path, **self.state_dict())

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "auto", **kw) -> Simulator:
        """The simulator :meth:`save_checkpoint` wrote to ``path``, exactly as it was (``kw``: how it runs here,
        e.g. ``stream``, ``block_dim``)."""
        with np.load(path) as z:
            s = {k: z[k] for k in z.files}
        meta = json.loads(str(s["meta"]))
        model = ModelParams(**meta["model"])
        numerics = Numerics.from_dict(meta["numerics"])
        sim = cls.from_state(
            s["phi"],
            s["offsets"],
            s["theta"],
            s["d"],
            s["Pe"],
            s["seeds"],
            Box(*meta["box"]),
            model,
            numerics,
            device=device,
            force=True,
            step=int(s["step"]),
            shift=s["shift"],
            h=s["h"],
            sums=s["sums"],
            com=s["com"],
            status=s["status"],
            fail_step=s["fail_step"],
            border_max=s["border_max"],
            dt=s["dt"],
            **kw,
        )
        sim.set_motility(meta["motile"])
        return sim

    def __repr__(self) -> str:
        return (
            f"Simulator(B={self.B}, N={self.N}, L={self.L}, box={self.box.Lx}×{self.box.Ly}, "
            f"device={self.device!r}, precision={self.numerics.precision!r}, step={self.step})"
        )
