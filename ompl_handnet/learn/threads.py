"""numpy's BLAS threads next to torch's: one BLAS thread by default.

The learned model alternates small numpy matrix products (the small-batch path) with torch calls.
OpenBLAS and torch's OpenMP pool both keep their threads spinning after a call; on a machine with
few cores they then compete, and torch's large batches ran 2.5x slower inside the planners than
alone (16-D PRM* coarse edge checks, 2 cores). numpy's products here are small, so one BLAS thread
loses nothing.
"""
from __future__ import annotations

import os

__all__ = ["limit_numpy_blas"]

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
