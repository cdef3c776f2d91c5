"""A safety filter for online commands: a discrete control barrier function on the hand's distances.

An online planner's command (a path's next waypoint, the modulated DS, an evasive velocity) is
chosen for one distance at a time; near a moving obstacle that is not enough. On dynamic16 a sphere
pushed the index finger against its abduction limit and towards the middle finger: the evasive
command followed the gradient of whichever distance was smallest at the step, alternating between the
obstacle and the middle finger, and the hand was hit 11.7 mm deep. The filter keeps *every* distance
at once (ḋ_i = g_i · v + ∂d_i/∂x · ẋ, the barrier condition of Ames et al., "Control barrier functions:
theory and applications", ECC 2019, in its discrete form):

    d_i(q + v dt, t + dt) >= d_safe + (1 - rate dt) (d_i(q, t) - d_safe)   for every constraint i

with the constraints the group-pair self distances and each group's distance to each obstacle point
(not to the nearest one: a finger between three spheres on dynamic16 followed whichever was nearest at
the step, stepped into another at 8-10 rad/s and was hit 7.3 mm deep; with a row per point the same
run kept 4.6 mm). It
first checks the command on d_min alone (one compiled query of two states: now, and after the step
with the obstacles moved by their velocity estimate); only when that fails does it solve

    min ‖v - v_cmd‖² + w Σ δ_i²   s.t.  g_i · v + ḋx_i + δ_i >= -rate (d_i - d_safe),  δ >= 0,
                                         joint velocity limits, joint position limits after dt

(:func:`barrier_qp`; gradients by forward differences of the distance field in one batch of
``dim + 1`` states, the obstacles' rates by one more with the points moved). The slacks keep it
solvable when the hand is trapped: the least violation is commanded, never nothing.
"""
from __future__ import annotations

import numpy as np

__all__ = ["SafetyFilter", "barrier_qp"]


class SafetyFilter:
    """Filter an online command so that no distance of the hand falls faster than the barrier allows.

    Parameters
    ----------
    checker : the planner's validity checker (learned, refined or exact): its distance field
        (``model`` or ``groundtruth``: ``self_distances``, ``point_distances``, ``min_distance``),
        space, scene and d_safe are used
    rate : float, 1/s (default 50): how fast a distance may approach d_safe (the barrier's class-K
        gain). At 50/s a distance 10 mm above d_safe may close at 0.5 m/s, 1 mm above at 0.05 m/s.
        Lower is more cautious and can stall progress: at 20/s DSRRTstar stalled at a joint limit in
        front of the 2-D scene's oscillating sphere; at 50/s it passed (5.4 mm exact clearance; it
        hit the sphere 1.6 mm deep without the filter).
    slack_weight : float (default 1e6): cost of violating a constraint by 1 m/s, against 1 per
        (rad/s)² of deviation from the command
    fd_step : float, rad (default 1e-4): forward-difference step of the gradients
    """

    def __init__(self, checker, rate: float = 50.0, slack_weight: float = 1e6, fd_step: float = 1e-4):
        self.checker = checker
        self.rate = float(rate)
        self.slack_weight = float(slack_weight)
        self.fd_step = float(fd_step)
        self.field = getattr(checker, "model", None) or checker.groundtruth
        space = checker.space
        self.vmax = space.hand.velocity_limit[space.joints]
        self.engaged = 0  # steps the QP ran on

    # ------------------------------------------------------------------ the barrier on d_min
    def _next_min(self, s: np.ndarray, w: np.ndarray, dt: float) -> tuple[float, float]:
        """d_min at ``s`` now and at ``w`` after ``dt`` with the obstacles moved by their velocity."""
        sp, sc = self.checker.space, self.checker.scene
        Q = sp.expand(np.stack([s, w]))
        if sc.empty:
            d = self.field.min_distance(Q)
        else:
            X = np.stack([sc.points, sc.points + sc.displacement(dt)])
            d = self.field.min_distance(Q, X, radii=sc.radii)
        return float(d[0]), float(d[1])

    def admits(self, s: np.ndarray, w: np.ndarray, dt: float) -> bool:
        """Whether moving from ``s`` to ``w`` in ``dt`` keeps d_min within the barrier."""
        now, nxt = self._next_min(s, w, dt)
        d_safe = self.checker.d_safe
        return nxt >= d_safe + (1.0 - self.rate * dt) * (now - d_safe)

    # ------------------------------------------------------------------ every constraint
    def _values(self, Q: np.ndarray, X: np.ndarray | None) -> np.ndarray:
        """Constraint distances ``(B, C)``: the self pairs, then each group's distance to each obstacle
        point (minus its radius; ``X`` ``(B, N, 3)``), point-major: ``C = pairs + N * groups``."""
        d = np.asarray(self.field.self_distances(Q), dtype=float).reshape(len(Q), -1)
        if X is None:
            return d
        sc = self.checker.scene
        p = np.asarray(self.field.point_distances(Q, X), dtype=float).reshape(len(Q), X.shape[1], -1)
        return np.concatenate([d, (p - sc.radii[None, :, None]).reshape(len(Q), -1)], axis=1)

    def constraints(self, s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At reduced state ``s`` ``(dim,)``: the constraint distances ``c`` ``(C,)`` (m), their
        gradients ``G`` ``(C, dim)`` (m/rad) and the rate the obstacles' motion changes them ``(C,)``
        (m/s; 0 for self pairs). One batched query of ``dim + 2`` states."""
        sp, sc = self.checker.space, self.checker.scene
        dim, h = len(s), self.fd_step
        S = np.vstack([s, s + h * np.eye(dim), s])
        X = None
        tau = max(dt, 1e-3)
        if not sc.empty:
            X = np.broadcast_to(sc.points, (len(S), *sc.points.shape)).copy()
            X[-1] += sc.displacement(tau)  # the last state sees the obstacles moved
        c = self._values(sp.expand(S), X)
        G = ((c[1 : dim + 1] - c[0]) / h).T
        return c[0], G, (c[-1] - c[0]) / tau

    def __call__(self, s: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(v, w)``: the filtered velocity ``(dim,)`` (rad/s) and the state it reaches after ``dt``
        (inside the joint limits); ``v`` itself where the command already keeps the barrier."""
        sp = self.checker.space
        (s, one_s), (v, one_v) = sp.check(s, "s"), sp.check(v, "v")  # the space's check: shape, NaN, inf
        if not (one_s and one_v):
            raise ValueError(f"the state and the command must be single vectors of shape ({sp.dim},)")
        s, v = s[0], v[0]
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        w = np.clip(s + v * dt, sp.lower, sp.upper)
        if self.admits(s, w, dt):
            return (w - s) / dt, w
        c, G, cx = self.constraints(s, dt)
        d_safe = self.checker.d_safe
        b = -self.rate * (c - d_safe) - cx  # g_i . v >= b_i
        lo = np.maximum(-self.vmax, (sp.lower - s) / dt)
        hi = np.minimum(self.vmax, (sp.upper - s) / dt)
        # a row no velocity in the box can violate (b_i below the least G_i . u over it) never binds:
        # dropped exactly, so a cloud of hundreds of points keeps only the rows near the hand
        reach = np.abs(G) @ np.maximum(np.abs(lo), np.abs(hi))
        keep = b > -reach
        u = barrier_qp(v, G[keep], b[keep], lo, hi, self.slack_weight)
        self.engaged += 1
        w = np.clip(s + u * dt, sp.lower, sp.upper)
        return (w - s) / dt, w


def barrier_qp(v: np.ndarray, G: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, weight: float,
               tol: float = 1e-10, max_iter: int = 50) -> np.ndarray:
    """``argmin ½‖u − v‖² + ½ weight Σ δ_i²`` over ``lo <= u <= hi`` with ``G u + δ >= b``, ``δ >= 0``.

    The optimal slack is ``δ = max(0, b − G u)``, so this is a box-constrained, piecewise quadratic,
    convex problem in ``u`` alone, solved by projected Newton steps (the pieces' Hessian
    ``I + weight G_A^T G_A`` over the violated rows ``A`` and the free variables) with backtracking:
    a few iterations of ``(dim, dim)`` solves (tens of µs), no solver to build.

    Shapes: ``v``, ``lo``, ``hi`` ``(n,)``; ``G`` ``(m, n)``; ``b`` ``(m,)``.
    """
    n = len(v)
    f = lambda x: 0.5 * float((x - v) @ (x - v)) + 0.5 * weight * float(np.square(np.maximum(b - G @ x, 0.0)).sum())
    u = np.clip(v, lo, hi)
    fu = f(u)
    for _ in range(max_iter):
        r = b - G @ u
        A = r > 0
        grad = (u - v) - weight * G[A].T @ r[A]
        held = ((u <= lo) & (grad > 0)) | ((u >= hi) & (grad < 0))
        pg = np.where(held, 0.0, grad)
        if float(pg @ pg) <= tol:
            break
        free = ~held
        H = np.eye(n) + weight * G[A].T @ G[A]
        step = np.zeros(n)
        step[free] = np.linalg.solve(H[np.ix_(free, free)], -grad[free])
        t = 1.0
        while True:  # backtracking on the projected step (Armijo)
            x = np.clip(u + t * step, lo, hi)
            fx = f(x)
            if fx <= fu + 1e-4 * float(grad @ (x - u)) or t < 1e-8:
                break
            t *= 0.5
        if fx >= fu:
            break
        u, fu = x, fx
    return u
