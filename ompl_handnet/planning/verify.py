"""Verification of paths on the exact ground truth."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..groundtruth import GroundTruth
from ..hand import Hand
from ..validation import as_margin, as_number
from .scene import Scene
from .space import HandSpace

__all__ = ["PathCheck", "densify", "verify_path"]


@dataclass
class PathCheck:
    """Result of :func:`verify_path`."""

    collision_free: bool  # min_distance > margin at every checked state
    min_distance: float  # m, exact, over the densely interpolated path
    worst_state: np.ndarray  # full configuration (dof,) where it is attained
    n_states: int  # states checked
    length: float  # rad, sum of the segments' L2 lengths
    within_limits: bool = True  # every waypoint (so every straight segment) inside the joint limits

    @property
    def valid(self) -> bool:
        """Collision-free and inside the joint limits: what "verified" means."""
        return self.collision_free and self.within_limits

    def __bool__(self) -> bool:
        return self.valid


def _as_array(path, space: HandSpace | None) -> np.ndarray:
    try:
        from ompl import geometric as og

        if isinstance(path, og.PathGeometric):
            if space is None:
                raise ValueError("an og.PathGeometric needs the HandSpace its states live in (space=...)")
            n = path.getStateCount()
            return np.array([space.read(path.getState(i)) for i in range(n)]).reshape(n, space.dim)
    except ImportError:  # pragma: no cover
        pass
    a = np.asarray(path, dtype=np.float64)
    if a.ndim != 2 or len(a) == 0:
        raise ValueError(f"path must be an og.PathGeometric or a (K, dim) array, got shape {a.shape}")
    return a


def densify(P: np.ndarray, resolution: float) -> np.ndarray:
    """Waypoints ``(K, dim)`` -> states with consecutive L2 distance <= ``resolution`` (rad), ends kept."""
    if len(P) == 1:
        return P.copy()
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    n = np.maximum(1, np.ceil(seg / resolution).astype(np.int64))
    out = [P[:1]]
    for k in range(len(P) - 1):  # once per waypoint, each segment batched
        t = np.arange(1, n[k] + 1)[:, None] / n[k]
        out.append(P[k] + t * (P[k + 1] - P[k]))
    return np.concatenate(out)


def verify_path(path, hand: Hand | GroundTruth, scene: Scene | None = None, resolution: float = 0.01,
                space: HandSpace | None = None, margin: float = 0.0) -> PathCheck:
    """Minimum exact distance along a densely interpolated path, and whether it stays above ``margin``.

    Parameters
    ----------
    path : og.PathGeometric or array (K, dim)
        Waypoints; reduced states of ``space`` or full ``(K, dof)`` configurations.
    hand : Hand, or a GroundTruth to reuse
    scene : obstacles (None: self-collision only)
    resolution : max L2 step between checked states (rad)
    space : HandSpace for reduced states (required for an og.PathGeometric)
    margin : required clearance (m); 0 means "not in collision"
    """
    gt = hand if isinstance(hand, GroundTruth) else GroundTruth(hand)
    P = _as_array(path, space)
    if not np.isfinite(P).all():
        raise ValueError("path contains NaN or inf")
    if space is not None and P.shape[1] == space.dim and space.dim != gt.hand.dof:
        P = space.to_full(P)
    elif P.shape[1] != gt.hand.dof:
        raise ValueError(f"path states have dimension {P.shape[1]}; give the HandSpace of a {P.shape[1]}-D space")
    resolution = as_number(resolution, "resolution", positive=True)
    margin = as_margin(margin, "margin")
    if scene is not None and not isinstance(scene, Scene):
        raise ValueError(f"scene must be a Scene (or None), got {type(scene).__name__}")
    D = densify(P, resolution)
    sc = scene if scene is not None else Scene()
    d = np.atleast_1d(gt.min_distance(D, None if sc.empty else sc.points, None if sc.empty else sc.radii))
    k = int(np.argmin(d))
    return PathCheck(bool(d.min() > margin), float(d.min()), D[k].copy(), len(D),
                     float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()),
                     within_limits=bool(gt.hand.within_limits(P, tol=1e-9).all()))
