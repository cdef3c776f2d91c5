"""The benchmarks' one timing rule: warm up once, then the median of ``repeats`` runs."""
from __future__ import annotations

import statistics
import time


def median_seconds(fn, repeats: int, warmup: bool = True, sync=None) -> float:
    """Median wall time of ``fn()`` over ``repeats`` runs (s); ``sync`` (e.g. ``torch.cuda.synchronize``)
    is called before each clock stop."""
    if warmup:
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        if sync is not None:
            sync()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)
