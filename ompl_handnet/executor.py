"""Where embarrassingly parallel work runs: one small executor interface for the long jobs.

``make_executor("local", workers=N)`` (the default) runs tasks in this machine's worker processes
(forked where possible; they ignore Ctrl-C and die with the parent, see
:mod:`~ompl_handnet.interrupts`). Every task is a module-level function and its arguments (picklable);
:meth:`Executor.map_unordered` yields ``(task index, result)`` as tasks finish, with a progress bar
over finished tasks. On an interrupt or an error the pool is killed at once (no waiting for running
tasks): whatever the caller already wrote (one file per task, atomically) is kept, so the job
resumes by skipping finished tasks.
"""
from __future__ import annotations

import multiprocessing as mp
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence

__all__ = ["Executor", "LocalExecutor", "make_executor"]


def _worker_start(die_with_parent: bool) -> None:
    from .interrupts import worker_init

    worker_init(die_with_parent)
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one task per core: no thread pools inside a task
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


class Executor(ABC):
    """Runs ``fn(*args)`` for every ``args`` of a list of tasks."""

    @abstractmethod
    def map_unordered(self, fn: Callable, tasks: Sequence[tuple], desc: str = "", progress: bool = True
                      ) -> Iterator[tuple[int, object]]:
        """Yield ``(i, fn(*tasks[i]))`` as tasks finish (any order)."""

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalExecutor(Executor):
    """Worker processes on this machine (``workers`` <= 1: in this process, one task after another)."""

    def __init__(self, workers: int | None = None):
        self.workers = (os.cpu_count() or 1) if workers is None else max(0, int(workers))

    def map_unordered(self, fn, tasks, desc="", progress=True):
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from tqdm.auto import tqdm

        from .interrupts import die_with_parent, kill_pool

        bar = tqdm(total=len(tasks), desc=desc, unit="task", disable=not progress, smoothing=0.05)
        try:
            if self.workers <= 1 or len(tasks) <= 1:
                for i, args in enumerate(tasks):
                    out = fn(*args)
                    bar.update(1)
                    yield i, out
                return
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            pool = ProcessPoolExecutor(min(self.workers, len(tasks)), mp_context=ctx, initializer=_worker_start,
                                       initargs=(die_with_parent(),))
            done = False
            try:
                futs = {pool.submit(fn, *args): i for i, args in enumerate(tasks)}
                for f in as_completed(futs):
                    out = f.result()
                    bar.update(1)
                    yield futs[f], out
                done = True
            finally:
                if done:
                    pool.shutdown()
                else:  # interrupted, an error, or the caller stopped early: no waiting for running tasks
                    kill_pool(pool)
        finally:
            bar.close()


def make_executor(backend: str = "local", workers: int | None = None, address: str | None = None) -> Executor:
    """An executor for ``backend`` ("local": this machine's processes)."""
    if backend == "local":
        if address is not None:
            raise ValueError("--address is for the ray backend; the local backend runs on this machine")
        return LocalExecutor(workers)
    raise ValueError(f"unknown backend {backend!r}; known: local")
