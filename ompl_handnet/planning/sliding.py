"""Node updates towards a distance level set (the paper's Eq. PRM_node_update) and sliding paths.

The update moves a state along the distance gradient until the distance equals a target,

    q <- q - beta1 (d(q) - target - ∂d/∂x · δx) ∇_q d / ‖∇_q d‖²,

a damped Newton step on the level set (the paper writes the division by the gradient
component-wise; this is its well-defined form). With ``target = beta2 * d_safe`` it pulls PRM nodes
towards the collision boundary; with ``target = 0`` it puts a path on the boundary itself: a sliding
motion along an object's surface.
"""
from __future__ import annotations

import numpy as np

__all__ = ["node_update", "project_to_boundary"]


def node_update(S: np.ndarray, d: np.ndarray, g: np.ndarray, target: float, beta1: float = 0.5,
                dx_term: np.ndarray | None = None, max_step: float | None = None) -> np.ndarray:
    """One batched update of states ``S`` ``(B, dim)`` given their distances ``d`` ``(B,)`` and
    gradients ``g`` ``(B, dim)``; ``dx_term`` ``(B,)`` is ∂d/∂x·δx for moving obstacles.
    ``max_step`` (rad) caps each state's move: where the distance is nearly flat (tiny gradient) the
    Newton step would throw the state across the space."""
    if not 0 < beta1 <= 1:
        raise ValueError("beta1 must be in (0, 1]")
    err = d - target - (0.0 if dx_term is None else dx_term)
    gg = np.einsum("bi,bi->b", g, g)
    step = np.where(gg > 1e-16, beta1 * err / np.maximum(gg, 1e-16), 0.0)
    if max_step is not None:
        step = np.clip(step, -max_step / np.sqrt(np.maximum(gg, 1e-32)), max_step / np.sqrt(np.maximum(gg, 1e-32)))
    return S - step[:, None] * g


def project_to_boundary(path, checker, iterations: int = 20, beta1: float = 0.7, keep_ends: bool = True,
                        tol: float = 2e-4, within: float = 0.015):
    """Move the waypoints of ``path`` ``(K, dim)`` (reduced states of ``checker.space``) that are
    within ``within`` (m) of contact onto d_min = 0, with repeated node updates (one batched query
    per iteration). Waypoints farther away are transit, not sliding, and stay as they are.

    Returns ``(sliding_path (K, dim), max_abs_distance)``: the largest learned |d_min| over the
    projected waypoints after the last update (m). Ends stay put with ``keep_ends`` (the given grasps).
    """
    P = np.array(path, dtype=float, copy=True)
    if P.ndim != 2 or P.shape[1] != checker.space.dim:
        raise ValueError(f"path must be (K, {checker.space.dim}), got {P.shape}")
    lo, hi = checker.space.lower, checker.space.upper
    move = np.abs(np.atleast_1d(checker.distances(P))) < within
    if keep_ends:
        move[[0, -1]] = False
    for _ in range(iterations):
        d, g = checker.distances_and_gradients(P[move])
        d, g = np.atleast_1d(d), np.atleast_2d(g)
        if np.abs(d).max(initial=0.0) < tol:
            break
        P[move] = np.clip(node_update(P[move], d, g, 0.0, beta1), lo, hi)
    d = np.atleast_1d(checker.distances(P[move])) if move.any() else np.zeros(0)
    return P, float(np.abs(d).max(initial=0.0))
