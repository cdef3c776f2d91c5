"""Input checks done in Python before anything reaches C++ (Pinocchio, coal, MuJoCo, OMPL crash on bad input)."""
from __future__ import annotations

import numpy as np

__all__ = ["as_float_array", "as_configurations", "as_points", "as_radii", "as_margin", "as_number", "as_count", "as_seed",
           "check_within_limits", "as_joint_indices"]


def as_float_array(x, name: str) -> np.ndarray:
    """``x`` as float64; complex values (whose imaginary part numpy would drop) are refused."""
    if np.iscomplexobj(x):
        raise ValueError(f"{name} must be real, got complex values")
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be numeric, got {type(x).__name__}") from e


def as_configurations(Q, dof: int, name: str = "q") -> tuple[np.ndarray, bool]:
    """Return ``Q`` as a C-contiguous float64 ``(B, dof)`` array and whether the input was one ``(dof,)`` vector.

    Raises
    ------
    ValueError
        Wrong shape, non-numeric, NaN or infinite values.
    """
    a = as_float_array(Q, name)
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
    a = as_float_array(X, name)
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if not np.isfinite(a).all():  # before broadcasting: shared points are checked once, also for no states
        raise ValueError(f"{name} contains NaN or inf")
    if a.ndim == 2 and a.shape[1] == 3:
        a = np.broadcast_to(a, (batch,) + a.shape)
    elif not (a.ndim == 3 and a.shape[2] == 3):
        raise ValueError(f"{name} must have shape (N, 3) or (B, N, 3), got {np.shape(X)}")
    if a.shape[0] != batch:
        raise ValueError(f"{name} has {a.shape[0]} point sets for {batch} configurations")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a


def as_radii(radii, n: int, name: str = "radii") -> np.ndarray:
    """Return obstacle radii as float64 ``(n,)``: a scalar is shared by all ``n`` points.

    Raises
    ------
    ValueError
        Non-numeric, wrong length, NaN, infinite or negative values.
    """
    try:
        r = np.asarray(0.0 if radii is None else radii, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be numeric, got {type(radii).__name__}") from e
    if r.ndim > 1 or (r.ndim == 1 and len(r) != n):
        raise ValueError(f"{name} must be a number or have shape ({n},) for {n} points, got {r.shape}")
    if not np.isfinite(r).all() or (r < 0).any():
        raise ValueError(f"{name} must be finite and >= 0 (m)")
    return np.broadcast_to(r, (n,)).copy()


def as_margin(value, name: str = "d_safe") -> float:
    """A safety margin or clearance threshold: a finite float >= 0 (m)."""
    v = as_number(value, name)
    if v < 0:
        raise ValueError(f"{name} must be >= 0 (m), got {v}")
    return v


def as_number(value, name: str, positive: bool = False) -> float:
    """A finite real number (``positive``: also > 0), as float."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a number, got {value!r}") from e
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v}")
    return v


def as_count(value, name: str, minimum: int = 0) -> int:
    """An integer >= ``minimum`` (an integral float such as 5.0 is accepted; 5.7 is not)."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        v = int(value)
    else:
        try:
            f = float(value)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{name} must be an integer, got {value!r}") from e
        if not np.isfinite(f) or f != int(f):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        v = int(f)
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def as_seed(seed, name: str = "seed") -> int | None:
    """None (random) or an integer seed >= 0."""
    return None if seed is None else as_count(seed, name, minimum=0)


def check_within_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, names, tol: float = 0.0,
                        name: str = "q") -> None:
    """Raise a ``ValueError`` naming the first joint of ``q`` ``(B, dof)`` outside ``[lower - tol, upper + tol]`` (rad)."""
    out = (q < lower - tol) | (q > upper + tol)
    if out.any():
        b, j = (int(i) for i in np.argwhere(out)[0])
        where = f"{name}[{b}]" if len(q) > 1 else name
        raise ValueError(f"{where} is outside the joint limits: {names[j]} = {q[b, j]:.6g} rad, limits "
                         f"[{lower[j]:.6g}, {upper[j]:.6g}]")


def as_joint_indices(joints, names) -> np.ndarray:
    """Active joints given as names (``"joint_5.0"``), canonical indices, or a mix -> distinct indices ``(k,)``.

    A single name is one joint. Raises ``ValueError`` for unknown names, non-integer or out-of-range
    indices, duplicates or an empty list.
    """
    names = list(names)
    if isinstance(joints, (str, int, np.integer)):
        joints = [joints]
    try:
        items = list(joints)
    except TypeError as e:
        raise ValueError(f"joints must be a list of joint names or indices, got {joints!r}") from e
    out = []
    for j in items:
        if isinstance(j, str):
            if j not in names:
                raise ValueError(f"unknown joint {j!r}; the hand's joints are {names[0]} ... {names[-1]}")
            out.append(names.index(j))
        else:
            k = as_count(j, "a joint index")
            if k >= len(names):
                raise ValueError(f"joint index {k} out of range [0, {len(names)})")
            out.append(k)
    if not out or len(set(out)) != len(out):
        raise ValueError(f"joints must be distinct and at least one, got {items!r}")
    return np.asarray(out, dtype=np.int64)
