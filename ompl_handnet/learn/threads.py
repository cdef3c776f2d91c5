"""numpy's BLAS threads next to torch's: one BLAS thread by default.

The learned model alternates small numpy matrix products (the small-batch path) with torch calls.
OpenBLAS and torch's OpenMP pool both keep their threads spinning after a call; on a machine with
few cores they then compete, and torch's large batches ran 2.5x slower inside the planners than
alone (16-D PRM* coarse edge checks, 2 cores). numpy's products here are small, so one BLAS thread
loses nothing.

torch's own intra-op pool has the same problem at the batch sizes planners use (tens to thousands
of states): with 2 threads on 2 cores, any other busy process (a second benchmark, a dataset job)
makes every parallel torch op wait for the busy core. Measured on DS-RRT* over 6 finger2 problems
(2026-12-16, 2 cores): quiet machine, 2 threads vs 1 thread the same (median 1.3 vs 1.5 s per
solve); one other busy process, 2 threads 3.5x slower than 1 (5 of 6 solved in 5 s vs 6 of 6 with
1 thread at 1.0-2.3 s; posing the pruning spheres of 1,400 states: 81 ms vs 3.7 ms). So
:func:`small_batch_threads` runs batches below :data:`SMALL_BATCH` states on one thread.
"""
from __future__ import annotations

import os
from contextlib import contextmanager

__all__ = ["limit_numpy_blas", "small_batch_threads", "SMALL_BATCH"]

#: states per query below which torch runs on one intra-op thread (:func:`small_batch_threads`)
SMALL_BATCH = 16384

_state: dict = {"limits": None, "done": False}


def limit_numpy_blas(threads: int | None = None) -> None:
    """Limit numpy's BLAS to ``threads`` (default: ``$OMPL_HANDNET_BLAS_THREADS`` or 1) for the
    process. Done once by the first :class:`~ompl_handnet.learn.model.DistanceModel`; call again to
    change it. ``OMPL_HANDNET_BLAS_THREADS=0`` leaves BLAS alone."""
    from threadpoolctl import threadpool_limits

    _state["done"] = True
    n = int(os.environ.get("OMPL_HANDNET_BLAS_THREADS", "1")) if threads is None else int(threads)
    if n > 0:
        _state["limits"] = threadpool_limits(limits=n, user_api="blas")  # stays in effect


def ensure_limited() -> None:
    """:func:`limit_numpy_blas` with the default, once per process."""
    if not _state["done"]:
        limit_numpy_blas()


@contextmanager
def small_batch_threads(states: int):
    """Run the torch work inside on one intra-op thread when ``states`` < :data:`SMALL_BATCH`
    (restored after; ``torch.set_num_threads`` costs < 1 us). The thread count is process-wide:
    Python threads that query models concurrently share it."""
    import torch

    n = torch.get_num_threads()
    if states >= SMALL_BATCH or n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)
