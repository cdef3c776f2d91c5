"""Path tightening on the learned distance: an elastic band whose waypoints are pulled straight and
kept on a level set of the distance with the paper's node update (Eq. PRM_node_update).

A sampling planner's path, even after OMPL's shortcutting, detours: in 16-D the shortcuts only join
states already on the path, while the shortest path runs along the obstacles' distance level set,
through states no planner sampled. :func:`tighten_path` pulls any valid path there. Per iteration
every interior waypoint moves ``step`` of the way to the midpoint of its neighbours (the discrete
curve-shortening flow; the ends stay), and a waypoint below ``d_safe + margin`` — now, or after
the move on the distance linearised at it — is put back on that level set by one Newton step along
its gradient (:func:`~.sliding.node_update`): one batched query with gradients per iteration, the
next query correcting what the linearisation missed. The band runs coarse to fine (``levels``: 9,
17 then 33 waypoints, resampled by arc length; a coarser first level let the chords of sparse point
clouds' paths cut between the points, and the band could not be repaired there), a level ending
when no waypoint moves more than ``tol``.

Then the waypoints left below the level set are pushed onto it (``settle`` steps) and the path is
checked as the planner's edges are (``edges_valid``); a segment that fails (a chord sagging across
a bulge of the obstacles) gets its midpoint inserted and the band goes on (``repairs`` rounds). A
path still invalid, or not shorter, is dropped: the original one is returned.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..validation import as_configurations
from .sliding import node_update
from .verify import path_length

__all__ = ["LEVELS", "TightenResult", "resample", "tighten_path"]

#: ``(waypoints, iterations)`` per level of the band, coarse to fine
LEVELS: tuple[tuple[int, int], ...] = ((9, 20), (17, 10), (33, 6))


@dataclass
class TightenResult:
    """Result of :func:`tighten_path`."""

    path: np.ndarray  # (K, dim) rad: the tightened path, or the original one where ``tightened`` is False
    tightened: bool  # the tightened path was valid and shorter, and is the one returned
    length_before: float  # rad
    length_after: float  # rad, of ``path``
    queries: int  # states queried (with gradients) on the learned model


def resample(P: np.ndarray, K: int) -> np.ndarray:
    """``K`` states equally spaced by arc length along the polyline ``P`` ``(n, dim)``, ends kept."""
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    if s[-1] <= 0.0:
        return np.repeat(P[:1], K, axis=0)
    t = np.linspace(0.0, s[-1], K)
    j = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(P) - 2)  # segment of each new state
    w = ((t - s[j]) / np.maximum(s[j + 1] - s[j], 1e-300))[:, None]
    out = P[j] + w * (P[j + 1] - P[j])
    out[[0, -1]] = P[[0, -1]]
    return out


def tighten_path(path: np.ndarray, checker, edges_valid: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None, *,
                 margin: float = 0.002, levels=LEVELS, step: float = 0.8, tol: float = 1e-3, settle: int = 3,
                 repairs: int = 4,
                 stop: Callable[[], bool] = lambda: False) -> TightenResult:
    """Tighten a valid path (module docstring).

    Parameters
    ----------
    path : (K, dim) array
        Reduced states (rad) of ``checker.space``, a valid path from its first to its last state
        (a wrong shape, NaN or inf is a ``ValueError``).
    checker
        The planner's validity checker (``own_distances_and_gradients``, ``d_safe`` (m), ``space``).
    edges_valid : callable, optional
        ``(A (n, dim), B (n, dim)) -> (n,) bool``: whether each straight segment is valid (default:
        :func:`~.validity.segments_valid` on ``checker``, the motion validator's states, as a
        planner's :meth:`~.planners.base.HandPlanner.edges_valid`).
    margin : float
        m above ``d_safe`` the band's waypoints are put at.
    levels : sequence of (int, int)
        ``(waypoints, iterations)`` per level, coarse to fine.
    step : float
        Fraction (0, 1] of the way to the neighbours' midpoint a waypoint moves per iteration.
    tol : float
        rad: a level ends once no waypoint moved more than this (per joint) in an iteration.
    settle : int
        Newton steps at most, after the last level, for waypoints still ``margin / 2`` or more below
        the level set.
    repairs : int
        Rounds of midpoint insertion for segments that fail ``edges_valid``.
    stop : callable
        Polled once per iteration; when it holds the original path is returned.
    """
    if edges_valid is None:
        from .validity import segments_valid

        def edges_valid(A, B):
            return segments_valid(checker, A, B)

    lo, hi = checker.space.lower, checker.space.upper
    P0 = as_configurations(path, len(lo), "path")[0]  # (K, dim), finite: a ValueError names what is wrong
    before = path_length(P0)
    keep = TightenResult(P0, False, before, before, 0)
    if len(P0) < 2 or before <= 0.0:
        return keep
    target = checker.d_safe + margin
    queries = 0

    def band(P: np.ndarray, iterations: int, shorten: bool = True) -> np.ndarray | None:
        """``iterations`` of the band on ``P`` (None once ``stop()`` holds); without ``shorten`` only
        waypoints ``margin / 2`` or more below the level set move, and it ends when there are none."""
        nonlocal queries
        for _ in range(iterations):
            if stop():
                return None
            X = P[1:-1]
            d, g = checker.own_distances_and_gradients(X)
            queries += len(X)
            if not shorten and not (d < target - 0.5 * margin).any():
                break
            # the shortening move, then the level set linearised at the waypoints: a waypoint below it
            # now (or that the move would take below it) is put back on it by one Newton step; one
            # query per iteration, and the next one's query corrects what the linearisation missed
            Y = X + step * (0.5 * (P[:-2] + P[2:]) - X) if shorten else X.copy()
            lin = d + np.einsum("bi,bi->b", g, Y - X)
            low = lin < target
            if low.any():
                Y[low] = np.clip(node_update(Y[low], lin[low], g[low], target, beta1=1.0, max_step=0.2), lo, hi)
            moved = float(np.abs(Y - X).max(initial=0.0))
            P = np.concatenate([P[:1], Y, P[-1:]])
            if shorten and moved < tol:
                break
        return P

    P = P0
    for K, iterations in levels:
        P = band(resample(P, max(int(K), 3)), iterations)
        if P is None:
            return keep
    for r in range(repairs + 1):
        P = band(P, settle, shorten=False)  # the last moves were linearised
        if P is None:
            return keep
        bad = ~np.asarray(edges_valid(P[:-1], P[1:]), dtype=bool)
        if not bad.any():
            break
        if r == repairs:
            return TightenResult(P0, False, before, before, queries)
        # a failing segment is a chord sagging across a bulge of the obstacles (the band spreads its
        # waypoints apart where it wraps around one): its midpoint joins the band, which goes on
        P = band(np.insert(P, np.flatnonzero(bad) + 1, 0.5 * (P[:-1][bad] + P[1:][bad]), axis=0), levels[-1][1])
        if P is None:
            return keep
    after = path_length(P)
    if after >= before:
        return TightenResult(P0, False, before, before, queries)
    return TightenResult(P, True, before, after, queries)
