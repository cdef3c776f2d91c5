"""Input checks done in Python before anything reaches C++ (Pinocchio, coal, MuJoCo, OMPL crash on bad input)."""
from __future__ import annotations

import numpy as np

__all__ = ["as_configurations", "as_points"]


def as_configurations(Q, dof: int, name: str = "q") -> tuple[np.ndarray, bool]:
    """Return ``Q`` as a C-contiguous float64 ``(B, dof)`` array and whether the input was one ``(dof,)`` vector.

    Raises
    ------
    ValueError
        Wrong shape, non-numeric, NaN or infinite values.
    """
    try:
        a = np.asarray(Q, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be numeric, got {type(Q).__name__}") from e
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dof:
        raise ValueError(f"{name} must have shape ({dof},) or (B, {dof}), got {np.shape(Q)}")
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} contains NaN or inf (first at index {tuple(int(i) for i in bad)})")
    return np.ascontiguousarray(a), single


def as_points(X, batch: int, name: str = "X") -> np.ndarray:
    """Return points as float64 ``(B, N, 3)``; ``X`` is ``(N, 3)`` (shared) or ``(B, N, 3)``.

    Raises
    ------
    ValueError
        Wrong shape, batch mismatch, NaN or infinite values.
    """
    try:
        a = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be numeric, got {type(X).__name__}") from e
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if a.ndim == 2 and a.shape[1] == 3:
        a = np.broadcast_to(a, (batch,) + a.shape)
    elif not (a.ndim == 3 and a.shape[2] == 3):
        raise ValueError(f"{name} must have shape (N, 3) or (B, N, 3), got {np.shape(X)}")
    if a.shape[0] != batch:
        raise ValueError(f"{name} has {a.shape[0]} point sets for {batch} configurations")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a
