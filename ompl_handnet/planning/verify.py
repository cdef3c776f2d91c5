"""Verification of paths on the exact ground truth."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..groundtruth import GroundTruth
from ..hand import Hand
from ..validation import as_margin, as_number
from .scene import Scene
from .space import HandSpace

__all__ = ["PathCheck", "METHODS", "densify", "path_length", "verify_path"]


@dataclass
class PathCheck:
    """Result of :func:`verify_path`."""

    collision_free: bool  # certified: clearance_bound > margin; sampled: min_distance > margin at every state
    min_distance: float  # m, the smallest exact distance at the states evaluated (an upper bound of the clearance)
    worst_state: np.ndarray  # full configuration (dof,) where it is attained
    n_states: int  # states evaluated on the exact geometry
    length: float  # rad, sum of the segments' L2 lengths
    within_limits: bool = True  # every waypoint (so every straight segment) inside the joint limits
    certified: bool = False  # the continuous path was certified (method "certify"), not sampled
    clearance_bound: float = float("nan")  # m, certified lower bound of the clearance along the continuous path

    @property
    def valid(self) -> bool:
        """Collision-free and inside the joint limits: what "verified" means."""
        return self.collision_free and self.within_limits

    def __bool__(self) -> bool:
        return self.valid


#: how :func:`verify_path` checks a path
METHODS = ("certify", "sample")
#: the shortest segment (rad, L2) bisection makes while certifying; one still uncertified is not certified
_MIN_SEGMENT = 1e-5
#: states certification evaluates at most (a path grazing the margin along a long stretch would need
#: millions); beyond it the path is not certified
MAX_CERTIFY_STATES = 200_000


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


def path_length(P: np.ndarray) -> float:
    """Sum of the L2 lengths (rad) of the straight segments of ``P`` ``(K, dim)``."""
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())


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
                space: HandSpace | None = None, margin: float = 0.0, method: str = "certify") -> PathCheck:
    """Check a path of straight joint-space segments on the exact geometry.

    ``method="certify"`` (default) proves the *continuous* path free (adaptive dynamic collision
    checking, Schwarzer, Saha and Latombe 2005): each segment's exact distances at its two ends, per
    group pair and per group to the obstacles, are compared with a bound on how far the bodies can move
    along it (:class:`~ompl_handnet.motion_bounds.MotionBounds`); a distance can fall by at most that
    travel, so the clearance along the segment is at least ``(d_a + d_b - travel) / 2``. Segments where
    that bound is not above ``margin`` are bisected (every segment of one level in one batched query)
    until they are certified, an evaluated state is at or below ``margin`` (not free), or they are shorter
    than 1e-5 rad or need more than :data:`MAX_CERTIFY_STATES` states (not certified). Nothing can hide between two checked states.
    ``method="sample"`` checks states every ``resolution`` rad only (faster on long paths far from
    everything, but a thin obstacle can sit between two samples).

    Parameters
    ----------
    path : og.PathGeometric or array (K, dim)
        Waypoints; reduced states of ``space`` or full ``(K, dof)`` configurations.
    hand : Hand, or a GroundTruth to reuse
    scene : obstacles (None: self-collision only); static
    resolution : max L2 step between sampled states (rad), for ``method="sample"``
    space : HandSpace for reduced states (required for an og.PathGeometric)
    margin : required clearance (m); 0 means "not in collision"
    method : ``"certify"`` or ``"sample"``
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
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if scene is not None and not isinstance(scene, Scene):
        raise ValueError(f"scene must be a Scene (or None), got {type(scene).__name__}")
    sc = scene if scene is not None else Scene()
    X, r = (None, None) if sc.empty else (sc.points, sc.radii)
    length = path_length(P)
    within = bool(gt.hand.within_limits(P, tol=1e-9).all())
    if method == "sample":
        D = densify(P, resolution)
        d = np.atleast_1d(gt.min_distance(D, X, r))
        k = int(np.argmin(d))
        return PathCheck(bool(d.min() > margin), float(d.min()), D[k].copy(), len(D), length, within_limits=within)
    free, bound, S, d = _certify(P, gt, X, r, margin)
    k = int(np.argmin(d))
    return PathCheck(free, float(d[k]), S[k].copy(), len(S), length, within_limits=within, certified=free,
                     clearance_bound=bound)


#: m: a column of a certified state is measured only where its exact bounds are below the margin
#: plus its segments' travel plus this (bounded columns then certify with this much to spare)
_BOUND_SLACK = 1e-4


def _pair_need(margin: float, travel: np.ndarray, other: np.ndarray) -> np.ndarray:
    """What a column must reach at one end of a segment for the segment's bound with the other end's
    value ``other`` (a lower bound, m) to clear ``margin`` with :data:`_BOUND_SLACK` to spare:
    ``d + other - travel >= 2 margin + slack``."""
    return 2.0 * margin + _BOUND_SLACK + travel - other


def _certify(P: np.ndarray, gt: GroundTruth, X, r, margin: float):
    """Bisection of the path's segments until each is certified above ``margin`` or shown not to be.

    A state's column (a group pair, or a group to the obstacles) whose cheap exact bound is already
    high enough is not measured (the bound stands in: ``GroundTruth.distance_columns(at_least=...)``);
    the others are. High enough: for a waypoint, ``margin`` plus the travel of its segments (the
    bound alone certifies both); for a midpoint, what certifies both halves with the values at their
    other ends (:func:`_pair_need`), and at least the smallest distance measured so far unless that
    is above the waypoints' rule (a bound is then never the path's minimum). On 16d_static's paths
    (``benchmarks/verify_speed.py``) this took 17 % less time than the waypoints' rule at every
    level, with the same states, verdicts and minimum distances.

    Returns (certified, clearance lower bound (m), evaluated states ``(S, dof)``, their exact minimum
    distances ``(S,)``).
    """
    mb = gt.motion_bounds
    pairs = np.array([[gt.groups.index(a), gt.groups.index(b)] for a, b in gt.group_pairs]).reshape(-1, 2)

    def travel(A, B, rA, rB):  # (S, P + G): how much each column's distance can change along each segment
        t = mb.travel(A, B, rA, rB)
        return np.concatenate([t[:, pairs[:, 0]] + t[:, pairs[:, 1]], t], axis=1)

    R = mb.end_data(P)  # per state: each body's distance from each upstream joint's axis, its velocity Jacobian
    base = margin + _BOUND_SLACK
    shape = (len(P), len(pairs) + len(gt.groups))
    need = np.full(shape, base)
    if len(P) > 1:  # the waypoints' columns: measured where a bound could not certify both segments
        t = travel(P[:-1], P[1:], R[:-1], R[1:])
        need[:-1] = np.maximum(need[:-1], base + t)
        need[1:] = np.maximum(need[1:], base + t)
    D = gt.distance_columns(P, X, r, at_least=need)
    states, dists, cols, needs = [P], [D.min(axis=1)], [D], [need]
    if dists[0].min() <= margin or len(P) == 1:
        return _exact_minimum(bool(dists[0].min() > margin), float(dists[0].min()), P, gt, X, r, cols, needs)
    A, B, dA, dB, rA, rB = P[:-1], P[1:], D[:-1], D[1:], R[:-1], R[1:]
    bound = np.inf
    certified = True
    while len(A):
        lb = np.minimum(((dA + dB - travel(A, B, rA, rB)) / 2).min(axis=1), np.minimum(dA, dB).min(axis=1))
        done = lb > margin
        if done.any():
            bound = min(bound, float(lb[done].min()))
        todo = np.flatnonzero(~done)
        short = np.linalg.norm(B[todo] - A[todo], axis=1) < _MIN_SEGMENT
        if short.any():  # too close to the margin to decide: not certified
            certified, bound = False, min(bound, float(lb[todo].min()))
            break
        if len(todo) == 0:
            break
        if sum(map(len, states)) + len(todo) > MAX_CERTIFY_STATES:
            certified, bound = False, min(bound, float(lb[todo].min()))
            break
        A, B, dA, dB, rA, rB = A[todo], B[todo], dA[todo], dB[todo], rA[todo], rB[todo]
        M = 0.5 * (A + B)
        rM = mb.end_data(M)
        tA, tB = travel(A, M, rA, rM), travel(M, B, rM, rB)
        # a column must reach what certifies both halves with the ends' values, and (so that a bound
        # is never the path's minimum) the smallest value measured so far, unless that is above what
        # certifies the halves alone
        measured = min(float(np.where(c < n, c, np.inf).min()) for c, n in zip(cols, needs))
        need = np.maximum(np.maximum(_pair_need(margin, tA, dA), _pair_need(margin, tB, dB)),
                          np.minimum(measured, base + np.maximum(tA, tB)))
        # a column falls by at most its travel from either end: where that already reaches the need, the
        # column is not measured (5 % less time on 16d_static's paths, the same states and answers)
        inherited = np.maximum(dA - tA, dB - tB)
        known = inherited >= need
        dM = gt.distance_columns(M, X, r, at_least=np.where(known, -np.inf, need))
        dM = np.where(known, np.maximum(dM, inherited), dM)
        states.append(M)
        dists.append(dM.min(axis=1))
        cols.append(dM)
        needs.append(need)
        if dists[-1].min() <= margin:  # an evaluated state is not free: the path is not
            certified, bound = False, min(bound, float(dists[-1].min()))
            break
        A, B, dA, dB, rA, rB = np.r_[A, M], np.r_[M, B], np.r_[dA, dM], np.r_[dM, dB], np.r_[rA, rM], np.r_[rM, rB]
    return _exact_minimum(certified, bound, np.concatenate(states), gt, X, r, cols, needs)


def _exact_minimum(certified: bool, bound: float, S: np.ndarray, gt: GroundTruth, X, r, cols, needs):
    """``(certified, bound, S, d)`` with ``d`` the states' smallest columns, made exact where it
    matters: the states whose value may be a bound below the smallest measured one are measured
    below that value (``GroundTruth.min_distance(below=...)``: pairs and points whose bounds are above
    it cannot hold the path's minimum), so the path's smallest value is a measured distance."""
    D, need = np.concatenate(cols), np.concatenate(needs)
    d = D.min(axis=1)
    c = D.argmin(axis=1)
    rows = np.arange(len(D))
    maybe_bound = D[rows, c] >= need[rows, c]  # the smallest column was not measured (below its need it was)
    while True:  # every state whose bound lies below the smallest measured value, in one query
        m = d[~maybe_bound].min(initial=np.inf)
        low = maybe_bound & (d < m)
        if not low.any():
            return certified, bound, S, d
        v = np.atleast_1d(gt.min_distance(S[low], X, r, below=m if np.isfinite(m) else None))
        # "at or above m" is not the minimum: just above m, so that the worst state is one measured there
        d[low] = np.where(v >= m, np.nextafter(m, np.inf), v)
        maybe_bound[low] = v >= m
