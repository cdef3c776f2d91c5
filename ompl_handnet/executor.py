"""Where embarrassingly parallel work runs: one small executor interface for the long jobs.

The four long jobs (``ompl-handnet dataset``, ``suite generate``, ``benchmark`` and ``train
--search``) hand their tasks to an :class:`Executor` from :func:`make_executor`:

- ``"local"`` (the default): this machine's worker processes (forked where possible; they ignore
  Ctrl-C and die with the parent, see :mod:`~ompl_handnet.interrupts`), or this process when
  ``workers`` <= 1.
- ``"ray"``: tasks on a Ray cluster (``pip install 'ompl_handnet[ray]'``; ``address`` or
  ``$RAY_ADDRESS`` names the cluster, none starts a local instance). One CPU per task.

Every task is a module-level function and its arguments (picklable); :meth:`Executor.map_unordered`
yields ``(task index, result)`` as tasks finish, with one progress bar over finished tasks across
all workers. ``shared`` keyword arguments (large read-only inputs: a dataset, a model) are sent once
(``ray.put``), not once per task. Heavy per-process state (ground-truth kernels, models) is built
once per worker with :func:`worker_cache`. A task that raises is retried up to ``retries`` times (a
worker lost on a cluster too); then the error reaches the caller. On an interrupt or an error the
running tasks are cancelled at once: whatever the caller already wrote (one file per task,
atomically) is kept, so the job resumes by skipping finished tasks. Results do not depend on the
backend: a task runs with one torch and one BLAS thread on every backend.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

__all__ = ["BACKENDS", "Executor", "LocalExecutor", "RayExecutor", "make_executor", "worker_cache", "task_threads"]

#: the backends :func:`make_executor` knows
BACKENDS = ("local", "ray")

log = logging.getLogger("ompl_handnet")

_CACHE: dict = {}


def worker_cache(key, build: Callable):
    """``build()`` once per worker process (and key); the same object for later tasks there.

    For heavy read-only state of tasks: ground-truth kernels, loaded models and problems."""
    try:
        return _CACHE[key]
    except KeyError:
        value = _CACHE[key] = build()
        return value


def task_threads() -> None:
    """One torch intra-op thread and one BLAS thread: what every task runs with, on every backend
    (the same floating-point results everywhere, and one task per core)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    from .learn.threads import limit_numpy_blas

    limit_numpy_blas(1)


@contextmanager
def _one_thread():
    """For a task run in the calling process: its thread settings for the task only."""
    import torch
    from threadpoolctl import threadpool_limits

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(n)


def _worker_start(die_with_parent: bool) -> None:
    from .interrupts import worker_init

    worker_init(die_with_parent)
    task_threads()


def _call(fn: Callable, args: tuple, shared: dict | None):
    return fn(*args, **(shared or {}))


class Executor(ABC):
    """Runs ``fn(*args, **shared)`` for every ``args`` of a list of tasks."""

    #: times a task that raised is run again before its error reaches the caller
    retries: int = 2

    @abstractmethod
    def map_unordered(self, fn: Callable, tasks: Sequence[tuple], desc: str = "", progress: bool = True,
                      shared: dict | None = None, units: Sequence[int] | None = None, unit: str = "task",
                      initial: int = 0) -> Iterator[tuple[int, object]]:
        """Yield ``(i, fn(*tasks[i], **shared))`` as tasks finish (any order).

        Parameters
        ----------
        fn : a module-level function (workers import it by name)
        tasks : one argument tuple per task
        shared : keyword arguments common to all tasks, sent to each worker once
        units, unit, initial : the progress bar counts ``units[i]`` ``unit`` for task i (default:
            one task), starting at ``initial`` (work finished before, on a resume)
        """

    @property
    def parallelism(self) -> int:
        """How many tasks run at once (at most)."""
        return 1

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _bar(self, tasks, desc, progress, units, unit, initial):
        from tqdm.auto import tqdm

        total = initial + (sum(units) if units is not None else len(tasks))
        return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not progress, smoothing=0.05)


class LocalExecutor(Executor):
    """Worker processes on this machine (``workers`` <= 1: in this process, one task after another)."""

    def __init__(self, workers: int | None = None, retries: int = 2):
        self.workers = (os.cpu_count() or 1) if workers is None else max(0, int(workers))
        self.retries = max(0, int(retries))

    @property
    def parallelism(self) -> int:
        return max(1, self.workers)

    def map_unordered(self, fn, tasks, desc="", progress=True, shared=None, units=None, unit="task", initial=0):
        from concurrent.futures import ProcessPoolExecutor, wait, FIRST_COMPLETED

        from .interrupts import die_with_parent, kill_pool

        bar = self._bar(tasks, desc, progress, units, unit, initial)
        step = (lambda i: units[i]) if units is not None else (lambda i: 1)
        try:
            if self.workers <= 1 or len(tasks) <= 1:
                for i, args in enumerate(tasks):
                    out = self._in_process(fn, args, shared)
                    bar.update(step(i))
                    yield i, out
                return
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            pool = ProcessPoolExecutor(min(self.workers, len(tasks)), mp_context=ctx, initializer=_worker_start,
                                       initargs=(die_with_parent(),))
            done = False
            try:
                futs = {pool.submit(_call, fn, args, shared): (i, 0) for i, args in enumerate(tasks)}
                while futs:
                    finished, _ = wait(list(futs), return_when=FIRST_COMPLETED)
                    for f in finished:
                        i, tries = futs.pop(f)
                        err = f.exception()
                        if err is not None:
                            if tries >= self.retries or not isinstance(err, Exception) or _fatal(err):
                                raise err
                            log.warning("task %d of %s failed (%s: %s): retrying (%d of %d)", i, desc or fn.__name__,
                                        type(err).__name__, err, tries + 1, self.retries)
                            futs[pool.submit(_call, fn, tasks[i], shared)] = (i, tries + 1)
                            continue
                        bar.update(step(i))
                        yield i, f.result()
                done = True
            finally:
                if done:
                    pool.shutdown()
                else:  # interrupted, an error, or the caller stopped early: no waiting for running tasks
                    kill_pool(pool)
        finally:
            bar.close()

    def _in_process(self, fn, args, shared):
        for tries in range(self.retries + 1):
            try:
                with _one_thread():
                    return _call(fn, args, shared)
            except Exception as err:  # noqa: PERF203 - retried, bounded
                if tries >= self.retries or _fatal(err):
                    raise
                log.warning("task of %s failed (%s: %s): retrying (%d of %d)", fn.__name__, type(err).__name__, err,
                            tries + 1, self.retries)


def _fatal(err: BaseException) -> bool:
    """Errors a retry cannot help: bad input (the same again) and a broken pool."""
    from concurrent.futures.process import BrokenProcessPool

    return isinstance(err, (ValueError, TypeError, BrokenProcessPool))


def import_ray():
    """``ray``, or an ``ImportError`` that names the extra to install."""
    try:
        import ray
    except ImportError as e:
        raise ImportError("the ray backend needs Ray: pip install 'ompl_handnet[ray]' "
                          "(or pip install 'ray[default]>=2.60')") from e
    return ray


def _ray_task(fn: Callable, args: tuple, shared: dict | None):
    worker_cache("task_threads", task_threads)  # once per Ray worker process
    return _call(fn, args, shared)


class RayExecutor(Executor):
    """Tasks on a Ray cluster, one CPU each.

    Parameters
    ----------
    address : the cluster (``ray.init(address=...)``; default ``$RAY_ADDRESS``; none: a local
        instance of this machine's cores, or ``num_cpus``). An already initialised Ray is used as is.
    num_cpus : CPUs of a local instance this executor starts
    retries : a task that raised (or whose worker died) is run again up to this many times
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None, retries: int = 2):
        ray = import_ray()
        self.retries = max(0, int(retries))
        self._owns = False
        if not ray.is_initialized():
            address = address or os.environ.get("RAY_ADDRESS") or None
            kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
            if address is None:
                kw["num_cpus"] = num_cpus
            ray.init(address=address, **kw)
            self._owns = True
        self._ray = ray
        self._remote = ray.remote(num_cpus=1, max_retries=self.retries, retry_exceptions=True)(_ray_task)

    @property
    def parallelism(self) -> int:
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def map_unordered(self, fn, tasks, desc="", progress=True, shared=None, units=None, unit="task", initial=0):
        ray = self._ray
        bar = self._bar(tasks, desc, progress, units, unit, initial)
        shared_ref = ray.put(shared) if shared else None  # once, by reference
        refs = {self._remote.remote(fn, tuple(args), shared_ref): i for i, args in enumerate(tasks)}
        pending = list(refs)
        try:
            while pending:
                finished, pending = ray.wait(pending, num_returns=1, timeout=0.5)
                for r in finished:
                    i = refs[r]
                    out = ray.get(r)  # the task's own error (after the retries) is raised here, as its class
                    bar.update(units[i] if units is not None else 1)
                    yield i, out
        finally:
            for r in pending:  # interrupted, an error, or the caller stopped early
                try:
                    ray.cancel(r, force=True)
                except Exception:  # noqa: BLE001 - finished meanwhile
                    pass
            bar.close()

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


def make_executor(backend: str = "local", workers: int | None = None, address: str | None = None) -> Executor:
    """An executor for ``backend``: ``"local"`` (``workers`` processes of this machine, default all
    cores) or ``"ray"`` (the cluster at ``address`` / ``$RAY_ADDRESS``, or a local instance with
    ``workers`` CPUs)."""
    if backend == "local":
        if address is not None:
            raise ValueError("--address is for the ray backend; the local backend runs on this machine")
        return LocalExecutor(workers)
    if backend == "ray":
        return RayExecutor(address, num_cpus=workers)
    raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
