"""numba, its on-disk cache in the project's cache folder (``$NUMBA_CACHE_DIR``, set before numba is
imported): compiled kernels load in a new process instead of compiling again."""
from __future__ import annotations

import os

from .resources import cache_dir

os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir("numba")))

import numba  # noqa: E402

__all__ = ["numba"]
