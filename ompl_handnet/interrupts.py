"""Ctrl-C (and ``SystemExit``) during OMPL solves: turned into the planner's termination condition.

A ``KeyboardInterrupt`` must never travel through OMPL's C++ code: inside PRMstar (a joinable
``std::thread`` beside the roadmap) and inside ``ompl.tools.Benchmark`` (its progress-collector
thread) the unwinding reaches ``std::thread::~thread`` and the process aborts ("terminate called
without an active exception", SIGABRT). So:

- The C++-called callbacks (``isValid``, ``clearance``, ``checkMotion`` in
  :mod:`~ompl_handnet.planning.validity`, our planners' ``solve``) catch ``BaseException`` at the
  boundary and call :func:`request`: a process-wide "interrupt requested" flag is set and every
  active termination condition is made true. While the flag is set, the callbacks answer
  "invalid" at once (cheap), so nothing expensive runs until the solve returns.
- :func:`solving` (a context manager) wraps a C++ solve: during it SIGINT only calls
  :func:`request` (Python runs signal handlers whenever Python code runs in the main thread: the
  callbacks run constantly); on the way out a pending interrupt is raised again *in Python*, as
  the ``KeyboardInterrupt`` (or ``SystemExit``) that was requested.
- :func:`solve` is ``ss.solve(seconds)`` with a terminable condition
  (``ob.timedPlannerTerminationCondition(seconds)``, whose C++ ``terminate()`` :func:`request`
  calls): no Python termination condition (those deadlock PRMstar), and the solve returns within
  one planner iteration of the interrupt.
- ``ompl.tools.Benchmark`` builds its own condition per run, out of reach: "time left and resident
  size below ``memStart + Request.maxMem``" (OMPL's ``machine::getProcessMemoryUsage``: RSS from
  ``/proc/self/stat``), evaluated every 0.1 s by a C++ thread. ``solving(benchmark_max_mem_mb=...)``
  makes that condition true on an interrupt by raising the RSS above the limit *without using RAM*:
  one 32 MB ``memfd`` mapped again and again with ``MAP_POPULATE`` (each mapping's pages count in
  RSS, the memory is there once; ~30 ms and 2 MB of page tables per GB of limit, skipped above
  64 GB), unmapped when the block ends. The benchmark's pre-/post-run events (Python, outside the
  run's threads) then raise the interrupt out of ``Benchmark.benchmark()``, which propagates cleanly.
- The pending exception is a fresh one: the caught one's traceback would keep the callback's frames,
  hence Python wrappers of C++ states that the planner frees; nanobind hands such a stale wrapper
  out again for a new state at the same address (segfault in the next ``si.allocState()`` user,
  seen 1 in 4 runs before this was done).

Pool workers (:func:`worker_init`, used by the ground truth and the dataset generator) ignore SIGINT
and get ``PR_SET_PDEATHSIG`` = SIGKILL, so they die with their parent even when it is SIGKILLed;
:func:`kill_pool` ends a pool without waiting for running tasks.

Measured (2-core x86-64, Python 3.11, OMPL 2.0.1, scene ``16d_static``, learned checker):

- KeyboardInterrupt raised in ``isValid``/``checkMotion`` (150th model query) during
  ``interrupts.solve(ss, 5.0)``: RRTConnect, RRTstar 0.2-0.5 ms, PRMstar 0.8-1.9 ms from the raise to
  the ``KeyboardInterrupt`` in Python (tests/test_interrupts.py).
- The same during a plain ``ss.solve(seconds)`` (OMPL's private timed condition: nothing can end it
  early): no abort; the solve runs out its limit with every check answering "invalid" (RRTstar 4.1 s,
  PRMstar 3.7 s after a raise 1 s into a 5 s solve), the interrupt stays pending and is raised by the
  next batched query, :func:`check` or :func:`solving`. Use :func:`solve` instead.
- SIGINT to ``ompl-handnet benchmark`` (runs of 5 s) 1 s into a run: before, SIGABRT ("terminate called
  without an active exception"; 5 of 5 tries in the issue's report). Now the interrupted message after 0.42-0.47 s and exit 130
  after 1.1-1.9 s (PRMstar 1.1-1.4 s, RRTstar 1.5-1.9 s, DSRRTstar 1.4 s; about 1 s of it is the
  interpreter's shutdown with torch loaded), no ``.partial-*`` folder, no worker left.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading

__all__ = ["requested", "request", "clear", "check", "solving", "solve", "worker_init", "die_with_parent", "kill_pool"]

_lock = threading.RLock()
_pending: BaseException | None = None  # the interrupt requested (KeyboardInterrupt / SystemExit)
_ptcs: list = []  # active terminable OMPL termination conditions
_bench_limits: list[int] = []  # Benchmark memory limits (bytes of RSS) of the active blocks
_reserved: list = []  # mmap objects inflating the resident size (see _exceed_memory_limit)


def requested() -> bool:
    """Whether an interrupt is pending (set by :func:`request`, cleared by :func:`check`/:func:`clear`)."""
    return _pending is not None


def request(exc: BaseException | None = None) -> None:
    """Record an interrupt and make every active solve terminate (callable from any thread and
    from signal handlers; never raises)."""
    global _pending
    try:
        with _lock:
            if _pending is None:
                # a fresh exception: the caught one's traceback holds the callback's frames, hence
                # Python wrappers of C++ states that the planner frees (nanobind would hand a stale
                # wrapper out again for a new state at the same address: a segfault)
                _pending = SystemExit(exc.code) if isinstance(exc, SystemExit) else KeyboardInterrupt()
            for p in list(_ptcs):
                p.terminate()  # C++: an atomic flag, no Python call back
            for limit in _bench_limits:
                _exceed_memory_limit(limit)
    except BaseException:  # noqa: BLE001 - this runs at C++ boundaries; it must not raise
        pass


def clear() -> BaseException | None:
    """Forget a pending interrupt; return it."""
    global _pending
    with _lock:
        exc, _pending = _pending, None
    return exc


def check() -> None:
    """Raise the pending interrupt (once), in Python: call it where no C++ frame is below."""
    exc = clear()
    if exc is not None:
        raise exc


# ------------------------------------------------------------------------------ Benchmark's memory limit
# Above this, inflating the resident size would cost too much (page tables: 2 MB per GB, ~30 ms per GB):
# the run then ends at its time limit, every check answering "invalid" at once.
_MAX_INFLATE_MB = 65536
_CHUNK = 32 << 20


def _rss() -> int:
    """Resident size (bytes) as OMPL's ``machine::getProcessMemoryUsage`` reads it (/proc/self/stat
    on Linux); 0 where it cannot be read (then the trick is not used)."""
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return int(fields[21]) * os.sysconf("SC_PAGE_SIZE")  # field 24 (rss, pages), after "pid (comm)"
    except (OSError, ValueError, IndexError):
        return 0


def _exceed_memory_limit(limit: int) -> None:
    """Raise the resident size above ``limit`` (bytes) without using RAM: one small ``memfd`` mapped
    again and again (``MAP_POPULATE``); every mapping's pages count in RSS, the memory once."""
    import mmap

    rss = _rss()
    need = limit - rss
    if rss <= 0 or need <= 0 or need > (_MAX_INFLATE_MB << 20) or not hasattr(os, "memfd_create"):
        return
    fd = os.memfd_create("ompl_handnet-interrupt")
    try:
        os.ftruncate(fd, _CHUNK)
        for _ in range(need // _CHUNK + 2):
            _reserved.append(mmap.mmap(fd, _CHUNK, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE, prot=mmap.PROT_READ))
            if _rss() > limit:
                break
    except OSError:
        pass
    finally:
        os.close(fd)  # the mappings keep the memory alive


def _release_reserved() -> None:
    while _reserved:
        _reserved.pop().close()


# ------------------------------------------------------------------------------ solves
def _on_sigint(signum, frame):
    request(KeyboardInterrupt())


@contextlib.contextmanager
def solving(ptc=None, benchmark_max_mem_mb: float | None = None):
    """Run a C++ solve (or ``Benchmark.benchmark``) in this block: an interrupt in it terminates
    ``ptc`` (and the benchmark's runs, if ``benchmark_max_mem_mb`` is its ``Request.maxMem``) and
    is raised again when the block ends. A pending interrupt is raised on entry."""
    check()
    limit = None
    if benchmark_max_mem_mb is not None and (rss := _rss()) > 0:
        # OMPL: terminate when RSS > (RSS at benchmark() start) + maxMem; a margin for the estimate
        limit = rss + int(benchmark_max_mem_mb * 1024 * 1024) + (256 << 20)
    old = None
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # leave SIG_IGN, custom handlers
        old = signal.signal(signal.SIGINT, _on_sigint)
    try:
        with _lock:
            if ptc is not None:
                _ptcs.append(ptc)
            if limit is not None:
                _bench_limits.append(limit)
        yield
    finally:
        with _lock:
            if ptc is not None and ptc in _ptcs:
                _ptcs.remove(ptc)
            if limit is not None and limit in _bench_limits:
                _bench_limits.remove(limit)
            if not _bench_limits:
                _release_reserved()
        if old is not None:
            signal.signal(signal.SIGINT, old)
    check()


def solve(ss, seconds: float):
    """``ss.solve(seconds)`` (``ss``: a SimpleSetup or a planner) that Ctrl-C / an interrupt in a
    callback stops at once; the interrupt is then raised here, in Python."""
    from ompl import base as ob

    ptc = ob.timedPlannerTerminationCondition(float(seconds))
    with solving(ptc):
        status = ob.Planner.solve(ss, ptc) if isinstance(ss, ob.Planner) else ss.solve(ptc)
    return status


# ------------------------------------------------------------------------------ worker processes
def worker_init(die_with_parent: bool = True) -> None:
    """For pool workers: die with the parent (Linux ``PR_SET_PDEATHSIG`` = SIGKILL, so even a
    SIGKILLed parent leaves no worker behind) and leave Ctrl-C to the parent (SIGINT ignored).

    The kernel sends the signal when the parent *thread* that started the worker ends: pass
    ``die_with_parent=False`` for pools started from a thread that may end before the pool
    (:func:`die_with_parent` decides this in the parent)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not die_with_parent:
        return
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def die_with_parent() -> bool:
    """In the parent, before workers are started: may they die with this thread (it is the main one)?"""
    return threading.current_thread() is threading.main_thread()


def kill_pool(pool) -> None:
    """Shut a ``ProcessPoolExecutor`` down now: cancel what has not started, kill the workers
    (running tasks are not waited for), reap them."""
    if pool is None:
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.kill()
    with contextlib.suppress(Exception):
        pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(1.0)
