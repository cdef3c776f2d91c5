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

from ..validation import as_count, as_number, as_seed

__all__ = ["SafetyFilter", "barrier_qp"]

_SQP_ITERATIONS = 3  # QPs per filtered step at most (each after the first linearised where the last ended)
_ROW_POINTS = 8  # obstacle points per group with barrier rows on a large cloud (SafetyFilter.rows_points)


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
    samples : int (default 256): velocities sampled where no QP step keeps the barrier (0: none)
    seed : int (default 0): seed of those samples
    """

    def __init__(self, checker, rate: float = 50.0, slack_weight: float = 1e6, fd_step: float = 1e-4,
                 samples: int = 256, seed: int = 0):
        self.checker = checker
        self.rate = as_number(rate, "rate")
        if self.rate < 0:
            raise ValueError(f"rate must be >= 0 (1/s), got {self.rate}")
        self.slack_weight = as_number(slack_weight, "slack_weight", positive=True)
        self.fd_step = as_number(fd_step, "fd_step", positive=True)
        self.field = getattr(checker, "model", None) or checker.groundtruth
        space = checker.space
        self.vmax = space.hand.velocity_limit[space.joints]
        self.engaged = 0  # steps the QP ran on
        self.relinearized = 0  # QPs solved again, linearised where the previous one's step ended
        self.samples = as_count(samples, "samples")
        self.sampled = 0  # steps no QP step kept the barrier on, decided by sampled velocities
        self._rng = np.random.default_rng(as_seed(seed))

    # ------------------------------------------------------------------ the barrier on d_min
    def _next_min(self, s: np.ndarray, W: np.ndarray, dt: float) -> tuple[float, np.ndarray]:
        """d_min at ``s`` now, and ``(K,)`` at each of the states ``W`` ``(K, dim)`` after ``dt`` with
        the obstacles moved by their velocity (one query of ``K + 1`` states)."""
        sp, sc = self.checker.space, self.checker.scene
        Q = sp.expand(np.vstack([s, W]))
        if sc.empty:
            d = self.field.min_distance(Q)
        else:
            X = np.concatenate([sc.points[None], np.broadcast_to(sc.points + sc.displacement(dt), (len(W), *sc.points.shape))])
            d = self.field.min_distance(Q, X, radii=sc.radii)
        d = np.asarray(d, dtype=float).reshape(-1)
        return float(d[0]), d[1:]

    def _floor(self, now, dt: float):
        """The barrier: the least distance allowed after ``dt`` from ``now`` (m; a float or an array)."""
        d_safe = self.checker.d_safe
        return d_safe + (1.0 - self.rate * dt) * (now - d_safe)

    def admits(self, s: np.ndarray, w: np.ndarray, dt: float) -> bool:
        """Whether moving from ``s`` to ``w`` in ``dt`` keeps d_min within the barrier."""
        now, nxt = self._next_min(s, w[None], dt)
        return bool(nxt[0] >= self._floor(now, dt))

    # ------------------------------------------------------------------ every constraint
    def rows_points(self, s: np.ndarray) -> np.ndarray:
        """Indices of the obstacle points that get barrier rows at reduced state ``s``: all of them up
        to :data:`_ROW_POINTS` per group; on a larger cloud the :data:`_ROW_POINTS` nearest to each
        group (one query of the state against every point). The rest are far behind those: the check
        of every step on d_min (all points) still guards them, and the forward differences, which
        cost 30 ms on a 249-point cloud through every point, stay cheap."""
        sc = self.checker.scene
        N, G = len(sc.points), len(self.field.groups)
        if N <= _ROW_POINTS * G:
            return np.arange(N)
        p = np.asarray(self.field.point_distances(self.checker.space.expand(s[None]), sc.points[None]),
                       dtype=float).reshape(N, G) - sc.radii[:, None]
        return np.unique(np.argpartition(p, _ROW_POINTS - 1, axis=0)[:_ROW_POINTS].ravel())

    def _values(self, Q: np.ndarray, X: np.ndarray | None, radii: np.ndarray | None = None) -> np.ndarray:
        """Constraint distances ``(B, C)``: the self pairs, then each group's distance to each obstacle
        point (minus its radius ``radii`` ``(N,)``, default the scene's; ``X`` ``(B, N, 3)``),
        point-major: ``C = pairs + N * groups``."""
        d = np.asarray(self.field.self_distances(Q), dtype=float).reshape(len(Q), -1)
        if X is None:
            return d
        radii = self.checker.scene.radii if radii is None else radii
        p = np.asarray(self.field.point_distances(Q, X), dtype=float).reshape(len(Q), X.shape[1], -1)
        return np.concatenate([d, (p - radii[None, :, None]).reshape(len(Q), -1)], axis=1)

    def _linearise(self, x: np.ndarray, X: np.ndarray | None, r: np.ndarray | None, moved: np.ndarray | None = None):
        """Rows ``(C,)`` at reduced state ``x`` against points ``X`` ``(N, 3)`` (radii ``r``), their
        forward-difference gradients ``(C, dim)``, and with ``moved`` ``(N, 3)`` also the rows at
        ``x`` against those points. One batched query of ``dim + 1`` (+ 1) states."""
        dim, h = len(x), self.fd_step
        S = np.vstack([x, x + h * np.eye(dim)] + ([x[None]] if moved is not None else []))
        P = None
        if X is not None:
            P = np.broadcast_to(X, (len(S), *X.shape)).copy()
            if moved is not None:
                P[-1] = moved
        c = self._values(self.checker.space.expand(S), P, r)
        return c[0], ((c[1 : dim + 1] - c[0]) / h).T, (c[-1] if moved is not None else None)

    def _points(self, dt: float, points: np.ndarray | None):
        """``(now, after dt, radii)`` of the scene's points ``points`` (indices; None: all), or Nones."""
        sc = self.checker.scene
        if sc.empty:
            return None, None, None
        k = slice(None) if points is None else points
        return sc.points[k], (sc.points + sc.displacement(dt))[k], sc.radii[k]

    def constraints(self, s: np.ndarray, dt: float, points: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At reduced state ``s`` ``(dim,)``: the constraint distances ``c`` ``(C,)`` (m), their
        gradients ``G`` ``(C, dim)`` (m/rad) and the rate the obstacles' motion changes them ``(C,)``
        (m/s; 0 for self pairs), with rows for the obstacle points ``points`` (indices; default all).
        One batched query of ``dim + 2`` states (``dim + 1`` without obstacles)."""
        tau = max(dt, 1e-3)
        X, Xm, r = self._points(tau, points)
        c, G, cm = self._linearise(s, X, r, moved=Xm)
        return c, G, np.zeros_like(c) if cm is None else (cm - c) / tau

    def constraints_after(self, w: np.ndarray, dt: float, points: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
        """At reduced state ``w`` ``(dim,)`` with the obstacles moved by their velocity over ``dt``:
        the constraint distances ``(C,)`` (m) and their gradients ``(C, dim)`` (m/rad), rows for
        ``points`` as in :meth:`constraints`. One batched query of ``dim + 1`` states."""
        _, Xm, r = self._points(dt, points)
        c, G, _ = self._linearise(w, Xm, r)
        return c, G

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
        now, nxt = self._next_min(s, w[None], dt)
        floor = self._floor(now, dt)
        if nxt[0] >= floor:
            return (w - s) / dt, w
        rows = None if self.checker.scene.empty else self.rows_points(s)
        c, G, cx = self.constraints(s, dt, rows)
        d_safe = self.checker.d_safe
        rows_floor = self._floor(c, dt)  # each row's barrier after dt
        b = -self.rate * (c - d_safe) - cx  # g_i . v >= b_i
        lo = np.maximum(-self.vmax, (sp.lower - s) / dt)
        hi = np.minimum(self.vmax, (sp.upper - s) / dt)
        span = np.maximum(np.abs(lo), np.abs(hi))
        self.engaged += 1
        # the QP's step is taken where d_min after it keeps d_safe (or, inside d_safe, the barrier):
        # asking the barrier's rate of the nonlinear d_min too held the hand still in front of a
        # valid path whose distance falls a little faster than the rate (DynamicPRMstar on
        # dynamic16_s1_0004 stood 300 steps 6.1 mm from a sphere at rest)
        enough = min(floor, d_safe)
        best = None
        for it in range(_SQP_ITERATIONS):
            # a row no velocity in the box can violate (b_i below the least G_i . u over it) never
            # binds: dropped exactly, so a cloud of hundreds of points keeps only the rows near the hand
            keep = b > -(np.abs(G) @ span)
            u = barrier_qp(v, G[keep], b[keep], lo, hi, self.slack_weight)
            w = np.clip(s + u * dt, sp.lower, sp.upper)
            nxt = self._next_min(s, w[None], dt)[1][0]
            if best is None or nxt > best[0]:
                best = (nxt, w)
            if nxt >= enough or it + 1 == _SQP_ITERATIONS:
                break
            # the QP is linear in the distances over a step of up to the velocity limits (0.06 rad at
            # 200 Hz) and its step broke the barrier on d_min: linearised again where it ended (the
            # obstacles moved), the rows ask c_w + G_w (u' - u) dt >= their barrier (sequential QP).
            # On dynamic16 (train 13) a hand trapped by four spheres at 0.10-0.17 m/s was hit 2.2 mm
            # deep by single-linearisation steps
            self.relinearized += 1
            c_w, G = self.constraints_after(w, dt, rows)
            b = (rows_floor - c_w) / dt + G @ ((w - s) / dt)
        if best[0] < enough and self.samples:
            best = self._sampled(s, v, dt, lo, hi, enough, best[1])
        w = best[1]
        return (w - s) / dt, w

    def _sampled(self, s, v, dt, lo, hi, floor, w_qp) -> tuple[float, np.ndarray]:
        """Where no QP step keeps d_min above ``floor`` (m; d_safe, or inside it the barrier) after
        the step (a hand the obstacles close in on from several sides, where every linearisation is
        wrong over a full step): ``samples`` velocities uniform in the box ``[lo, hi]`` (rad/s) plus
        the QP's step, the command and standing still, in one query; of those that keep ``floor`` the
        one nearest the command, else the one that keeps d_min highest. Returns ``(predicted d_min,
        next state)``."""
        sp = self.checker.space
        U = np.vstack([self._rng.uniform(lo, hi, size=(self.samples, len(s))), (w_qp - s) / dt,
                       np.clip(v, lo, hi), np.zeros_like(s)])
        W = np.clip(s + U * dt, sp.lower, sp.upper)
        nxt = self._next_min(s, W, dt)[1]
        ok = np.flatnonzero(nxt >= floor)
        k = ok[np.argmin(np.linalg.norm(U[ok] - v, axis=1))] if len(ok) else int(np.argmax(nxt))
        self.sampled += 1
        return float(nxt[k]), W[k]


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
