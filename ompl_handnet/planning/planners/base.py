"""Common anatomy of ompl_handnet's Python planners (OMPL's ``setup``/``solve``/``clear``).

A planner gets the batched distance API from the space information's validity checker, which must
be a :class:`~ompl_handnet.planning.validity.HandValidityChecker` (or the exact one): that is where
the hand space, the scene and d_safe live. ``solve`` never raises into OMPL: any exception is
logged and reported as ``PlannerStatus.CRASH``; ``KeyboardInterrupt``/``SystemExit`` become a pending
interrupt (:mod:`ompl_handnet.interrupts`) and ``PlannerStatus.ABORT``.
"""
from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from ompl import base as ob
from ompl import geometric as og

from ... import interrupts
from ..validity import segment_states, segments_valid
from ...hand import CONTROL_RATE_HZ
from .settings import PlannerSettings

__all__ = ["CONTROL_PERIOD_S", "HandPlanner", "OnlinePlanner", "StepResult", "status", "follow_path"]

log = logging.getLogger("ompl_handnet")

#: s, the online planners' default control period (``step``'s ``dt``): 1 / the hand's controller rate
CONTROL_PERIOD_S = 1.0 / CONTROL_RATE_HZ

#: :meth:`HandPlanner.escape_edges_from`: edge length in units of the checker's exact-decision radius
#: around a refused endpoint (:data:`ESCAPE_RADIUS` rad where it has none), directions per fan, fans at most
ESCAPE_REACH, ESCAPE_RADIUS, ESCAPE_FAN, ESCAPE_ROUNDS = 1.5, 0.25, 32, 8


def status(kind: str) -> "ob.PlannerStatus":
    return ob.PlannerStatus(getattr(ob.PlannerStatus, kind))


@dataclass
class StepResult:
    """One control step of an online planner (``DSRRTstar.step``, ``DynamicPRMstar.step``).

    feasible : a collision-free path to the goal is known
    waypoint : (dim,) the next commanded state (rad): ``q_actual + velocity * dt``
    velocity : (dim,) rad/s; when no path is known, the evasive command of
        :func:`~ompl_handnet.planning.ds.evasive_velocity` (zero unless an obstacle is near or
        approaching; Algorithm 3 would stay)
    path : (K, dim) from ``q_actual`` to the goal, or None; every segment of it, the first one from
        ``q_actual`` included, valid on the planner's (learned) checker in this step's scene
    latency : s spent in this call (scene update and replanning included)
    replanned : the previous path was invalid (or there was none) and a new one was searched
    """

    feasible: bool
    waypoint: np.ndarray
    velocity: np.ndarray
    path: np.ndarray | None
    latency: float
    replanned: bool


def follow_path(s: np.ndarray, path: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` (rad) along the polyline ``path`` ``(K, dim)`` from its start (its end
    if shorter); ``s`` if the path has one point."""
    if len(path) < 2:
        return s.copy()
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    along = min(distance, seg.sum())
    i = min(int(np.searchsorted(np.cumsum(seg), along)), len(seg) - 1)
    before = np.r_[0.0, np.cumsum(seg)][i]
    return path[i] + (path[i + 1] - path[i]) * (along - before) / max(seg[i], 1e-12)


@runtime_checkable
class OnlinePlanner(Protocol):
    """What an online planner offers after its ``solve`` (both paper planners; the replanning
    benchmark and the simulator drive any such planner the same way)."""

    def update(self, scene) -> dict:
        """Re-evaluate the planner's graph under a changed ``scene``; returns counts."""

    def step(self, q_actual, scene=None, dt: float = CONTROL_PERIOD_S) -> StepResult:
        """One control step from the robot's state ``q_actual`` ``(dim,)`` (rad): the scene update
        when ``scene`` changed, the path, the next command."""


class HandPlanner(ob.Planner):
    """Base class. Subclasses implement :meth:`_solve` (numpy in, numpy out), may extend
    :meth:`setup` / :meth:`clear`, and declare their parameters once in :attr:`Settings` (a frozen
    :class:`~.settings.PlannerSettings` dataclass; OMPL's parameter interface cannot be declared from
    Python). The constructor's keyword arguments are checked against it into :attr:`settings`."""

    #: the planner's parameters (overridden per subclass)
    Settings: type[PlannerSettings] = PlannerSettings
    #: the running solve's termination condition (OMPL's ptc) while :meth:`_solve` runs, for subclasses
    #: to poll inside an iteration too (one iteration's batched work can outlast the time left);
    #: never true outside a solve (OMPL's ptc does not outlive it)
    _stop = staticmethod(lambda: False)
    #: whether every segment of an exact path :meth:`_solve` returns was already checked by the
    #: planner's checker at the motion validator's states in that solve (the lazy search's and the
    #: tree's full edge checks, the DS curve's check). Where False, :meth:`solve` checks the path
    #: again (:meth:`path_valid`) before it reports an exact solution; where True that second
    #: check is skipped: on dynamic16 it was ~1.5 ms of a 13 ms DynamicPRMstar solve.
    #: ``tests/test_planners.py`` holds the planners that set it to their word.
    checks_own_paths: bool = False

    def __init__(self, si, name: str | None = None, **params):
        super().__init__(si, name or type(self).__name__)
        #: the checked parameters (also readable and settable as attributes: ``planner.dq_u = 0.4``)
        self.settings = self.Settings.from_params(params, type(self).__name__)
        self.counters: dict = {}
        self._si = si

    def __getattr__(self, name: str):
        # a parameter reads and writes as an attribute (``planner.dq_u``), like OMPL's getters and
        # setters: the value lives in (and is checked by) the settings. Only reached when ordinary
        # lookup failed
        settings = self.__dict__.get("settings")
        if settings is not None and name in type(settings).names():
            return getattr(settings, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value) -> None:
        if name != "settings" and name in self.Settings.names():
            self.settings = self.settings.replace(**{name: value})  # checked; a ValueError names it
            return
        super().__setattr__(name, value)

    # -------------------------------------------------------------- online commands
    def command(self, s: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(velocity, next state)`` actually commanded from reduced state ``s`` for the planner's
        velocity ``v`` over ``dt``: through the safety filter (:class:`~ompl_handnet.planning.safety.SafetyFilter`)
        when the planner's ``safety_filter`` is on, else ``v`` and the step clipped to the joint limits."""
        if not getattr(self.settings, "safety_filter", False):
            return v, np.clip(s + v * dt, self.space.lower, self.space.upper)
        from ..safety import SafetyFilter

        f = getattr(self, "_safety", None)
        if f is None or f.checker is not self.checker or f.rate != self.settings.barrier_rate:
            f = self._safety = SafetyFilter(self.checker, rate=self.settings.barrier_rate)
        v, w = f(s, v, dt)
        self.counters["safety_filtered"] = f.engaged
        return v, w

    # -------------------------------------------------------------- OMPL anatomy
    def setup(self):
        super().setup()

    def clear(self):
        super().clear()
        self.counters = {}
        self.online = False

    def _bind(self) -> None:
        """Take the checker (scene, d_safe, hand space) from the space information."""
        chk = self._si.getStateValidityChecker()
        if not hasattr(chk, "distances_and_gradients"):
            raise ValueError(f"{self.getName()} needs an ompl_handnet validity checker on the space information")
        self.checker = chk
        self.space = chk.space

    def solve(self, ptc):
        try:
            self._bind()
            pdef = self.getProblemDefinition()
            pis = self.getPlannerInputStates()
            starts = []
            while (s := pis.nextStart()) is not None:  # OMPL skips starts out of bounds or invalid
                starts.append(self.space.read(s))
            if not starts or not self._admissible(np.asarray(starts[0])):
                return status("INVALID_START")
            goal = pdef.getGoal()
            try:
                q_goal = self.space.read(goal.getState())
            except AttributeError:
                return status("UNRECOGNIZED_GOAL_TYPE")
            if not self._admissible(q_goal):  # as OMPL's own planners: no path to a goal out of bounds or in collision
                return status("INVALID_GOAL")
            tol = float(goal.getThreshold()) if hasattr(goal, "getThreshold") else 1e-3
            t0 = time.perf_counter()
            self._stop = ptc
            self.online = False  # a static solve: edges by decision (see edge_bounds)
            try:
                path, exact = self._solve(np.asarray(starts[0]), q_goal, tol, ptc)
                ok = (path is not None and exact and np.linalg.norm(path[-1] - q_goal) <= tol + 1e-12
                      and (self.checks_own_paths or self.path_valid(path)))
                if ok and self.settings.tighten:
                    path = self._tighten(path)
            finally:
                del self._stop
            self.counters["time_s"] = time.perf_counter() - t0
            if path is None:
                return status("TIMEOUT")
            self._publish(path, approximate=not ok, q_goal=q_goal)
            return status("EXACT_SOLUTION" if ok else "APPROXIMATE_SOLUTION")
        except Exception:
            log.exception("%s.solve failed", self.getName())
            return status("CRASH")
        except BaseException as e:  # KeyboardInterrupt/SystemExit must not unwind through C++
            interrupts.request(e)  # pending: raised again in Python once the C++ solve returned
            return status("ABORT")

    # -------------------------------------------------------------- helpers
    @contextlib.contextmanager
    def deadline(self, t_end: float):
        """Within the block, :attr:`_stop` holds once ``time.perf_counter() >= t_end`` (s): the online
        loops' time budgets, polled where a solve polls its termination condition."""
        before = self.__dict__.get("_stop")
        self._stop = lambda: time.perf_counter() >= t_end
        try:
            yield
        finally:
            if before is None:
                del self._stop
            else:
                self._stop = before

    def _admissible(self, s: np.ndarray) -> bool:
        """A reduced state inside the joint limits (the space's bounds) and valid for the checker."""
        inside = bool(np.all((s >= self.space.lower) & (s <= self.space.upper)))
        return inside and bool(self.checker.valid(s[None])[0])

    def snapshot_scene(self, scene) -> None:
        """Remember the obstacles as last evaluated (for :meth:`scene_shift`)."""
        self._scene_points = (scene.points.copy(), scene.radii.copy())

    def scene_shift(self, scene) -> float:
        """Largest motion (m) of any obstacle sphere's surface since the last :meth:`snapshot_scene`
        (inf if the cloud changed size): the bound by which any learned clearance can have moved
        (times the planners' ``lipschitz`` slack)."""
        X0, r0 = self._scene_points
        if len(X0) != len(scene.points):
            return np.inf
        if len(X0) == 0:
            return 0.0
        return float(np.max(np.linalg.norm(scene.points - X0, axis=1) + np.abs(scene.radii - r0)))

    def edge_counts(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``(M,)`` the states the motion validator checks on each edge A[i] -> B[i] (start excluded)."""
        return np.maximum(self.space.segment_count(A, B), 1)

    def edge_states(self, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The states the motion validator checks on every edge A[i] -> B[i] (start excluded), stacked,
        and each edge's first row in the stack (:func:`~..validity.segment_states`)."""
        return segment_states(self.space, A, B)

    def edge_rows(self, A: np.ndarray, B: np.ndarray) -> int:
        """Network rows a check of the edges A[i] -> B[i] costs: the checked states times the rows per
        state in the current scene (the budget ``eager_rows`` is in these)."""
        return int(self.edge_counts(A, B).sum()) * self.checker.rows_per_state()

    def edge_clearance(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Smallest learned distance (m) over the checked states of every edge A[i] -> B[i] ``(M,)``
        (one batched query), with the states the checker decides on the exact geometry admitted as
        :meth:`admit` does (the next float above ``d_safe``): online, every edge to a goal the model
        refuses and the exact geometry admits was invalid, and the robot never left its start
        (dynamic16 train 40: learned 4.64 mm at the goal, exact 5.31, d_safe 5)."""
        if len(A) == 0:
            return np.zeros(0)
        S, first = self.edge_states(np.atleast_2d(A), np.atleast_2d(B))
        d = np.atleast_1d(self.checker.distances(S))
        low = np.flatnonzero(d <= self.checker.d_safe)
        if len(low):
            near = low[self.checker.decides_exactly(S[low])]
            if len(near):
                d = np.array(d, dtype=float)
                d[near] = self.admit(S[near], d[near])[1]
        return np.minimum.reduceat(d, first)

    def admit(self, Q: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validity of reduced states ``Q`` ``(B, dim)`` whose learned distances ``d`` ``(B,)`` (m) the
        planner has: ``d > d_safe``, and where not, the checker's decision (:meth:`valid`), which
        admits a state whose exact bounds prove clear the rows the network puts within ``d_safe``
        (``is_free``) -- so the planners judge states as OMPL's own do through ``isValid``. Returns
        ``(ok (B,), d)`` with the admitted distances raised to the next float above ``d_safe``."""
        d_safe = self.checker.d_safe
        ok = d > d_safe
        low = np.flatnonzero(~ok)
        if len(low):
            yes = low[np.asarray(self.checker.valid(Q[low]), dtype=bool)]
            if len(yes):
                ok[yes] = True
                d = np.array(d, dtype=float)
                d[yes] = np.nextafter(d_safe, np.inf)
        return ok, d

    #: set by the online planners' ``update``/``step`` and cleared by ``solve``: while False (a static
    #: solve) :meth:`edge_bounds` decides edges with the checker's early exits instead of measuring
    #: their clearance, which only a changing scene needs
    online: bool = False

    def edge_bounds(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """What the planners store per edge A[i] -> B[i] ``(M,)`` (m): a lower bound of its learned
        clearance where it is valid (above ``d_safe``), an upper bound at most ``d_safe`` where not.

        Online (:attr:`online`) the clearance itself (:meth:`edge_clearance`): a scene change then
        re-checks only the edges whose bound it can push across ``d_safe``. In a static solve the
        decision (:meth:`edges_valid`, 1.5-3x faster on point clouds: a state's work ends at its first
        value at or below ``d_safe``, and point rows whose exact bound is above it never run) and the
        loosest bounds, the next float above ``d_safe`` or ``d_safe``: the first scene change re-checks
        every edge a plan uses."""
        if self.online:
            return self.edge_clearance(A, B)
        d_safe = self.checker.d_safe
        return np.where(self.edges_valid(A, B), np.nextafter(d_safe, np.inf), d_safe)

    def screen_edges(self, A: np.ndarray, B: np.ndarray, points: int) -> np.ndarray:
        """An upper bound (m) of each edge A[i] -> B[i]'s clearance ``(M,)`` from ``points`` evenly
        spaced interior states (one batched screening query, see ``checker.screen``): to discard
        edges, never to accept them (a passed edge is checked in full before a path uses it). Online
        the smallest screened distance; in a static solve the decision (``screen_free``) and ``d_safe``
        or inf, the bounds :meth:`edge_bounds` explains."""
        t = np.arange(1, points + 1) / (points + 1)
        S = (A[:, None, :] + t[None, :, None] * (B - A)[:, None, :]).reshape(-1, A.shape[1])
        if not self.online:
            free = np.atleast_1d(self.checker.screen_free(S)).reshape(len(A), -1).all(axis=1)
            return np.where(free, np.inf, self.checker.d_safe)
        return np.atleast_1d(self.checker.screen(S)).reshape(len(A), -1).min(axis=1)

    def edges_valid(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Validity of every straight edge A[i] -> B[i] (all interpolated states) in at most two batched
        calls, coarse to fine as the motion validator checks one edge (:func:`~..validity.segments_valid`)."""
        return segments_valid(self.checker, A, B)

    def escape_edges_from(self, q0: np.ndarray, want: int, q_toward: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Up to ``want`` valid edges out of the region the checker decides exactly around an endpoint
        ``q0`` ``(dim,)`` the model refuses: edges of :data:`ESCAPE_REACH` times the checker's
        exact-decision radius (``endpoint_radius``; :data:`ESCAPE_RADIUS` rad where it has none) in
        random directions (``rng``; towards ``q_toward`` first), in fans of :data:`ESCAPE_FAN`, at most
        :data:`ESCAPE_ROUNDS` fans or until the termination condition holds; each is checked in full
        (:meth:`edges_valid`, as many at a time as are still wanted) where the model accepts its far
        end, so a planner can go on from there on the model alone. Returns their ends ``(m, dim)`` (rad), learned distances ``(m,)`` (m) and
        gradients ``(m, dim)``.

        Why: near such an endpoint the model refuses most states (it errs low by up to ~3 mm near
        d_safe), each then decided on the exact geometry (2-4 ms on a point cloud), and most edges
        leaving it fail there: a planner that tries its usual edges spends its time on exact
        decisions of edges that fail (cloud16 train problem 19, start learned 4.58 mm, exact 5.04 mm:
        55-60 % of DSRRTstar's solve, 1,622 exact states in 2.65 s). One edge in five of 0.1-1 rad
        from that start is valid."""
        chk, d_safe = self.checker, self.checker.d_safe
        reach = ESCAPE_REACH * (getattr(chk, "endpoint_radius", 0.0) or ESCAPE_RADIUS)
        lo, hi = self.space.lower, self.space.upper
        out: list[tuple] = []
        found = 0
        for r in range(ESCAPE_ROUNDS):
            if found >= want or self._stop():
                break
            U = rng.normal(size=(ESCAPE_FAN, len(q0)))
            if r == 0 and np.linalg.norm(q_toward - q0) > 0:
                U[0] = q_toward - q0
            U /= np.linalg.norm(U, axis=1, keepdims=True)
            B = np.clip(q0 + reach * U, lo, hi)
            d, g = chk.distances_and_gradients(B)
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            k = np.flatnonzero(d > d_safe)  # the planner goes on from states the model accepts
            while len(k) and found < want and not self._stop():  # as many edges as still wanted at a time:
                c, k = k[: want - found], k[want - found :]  # each costs exact decisions near q0
                c = c[self.edges_valid(np.repeat(q0[None], len(c), axis=0), B[c])]
                out.append((B[c], d[c], g[c]))
                found += len(c)
        if not out:
            return np.zeros((0, len(q0))), np.zeros(0), np.zeros((0, len(q0)))
        return tuple(np.concatenate(c) for c in zip(*out))

    def path_valid(self, path: np.ndarray) -> bool:
        """Every state the motion validator would check on every segment is valid (one batched call)."""
        S = path[:1] if len(path) < 2 else np.concatenate([path[:1], self.edge_states(path[:-1], path[1:])[0]])
        return bool(self.checker.valid(S).all())

    def _tighten(self, path: np.ndarray) -> np.ndarray:
        """``path`` tightened (:func:`~ompl_handnet.planning.tighten.tighten_path`, its segments checked
        by :meth:`edges_valid`), or ``path`` itself where that found no valid shorter one or the
        termination condition came first; the counters record the lengths and time."""
        from ..tighten import tighten_path

        t = time.perf_counter()
        r = tighten_path(path, self.checker, self.edges_valid, stop=self._stop)
        self.counters.update(tighten_time_s=time.perf_counter() - t, tightened=r.tightened, length_untightened=r.length_before,
                             tighten_queries=r.queries)
        return r.path

    def _publish(self, path: np.ndarray, approximate: bool, q_goal: np.ndarray) -> None:
        si = self._si
        p = og.PathGeometric(si)
        s = si.allocState()
        for row in path:
            self.space.write(s, row)
            p.append(s)  # append copies the state
        diff = float(np.linalg.norm(path[-1] - q_goal))
        self.getProblemDefinition().addSolutionPath(p, approximate, diff, self.getName())

    def _solve(self, q_start: np.ndarray, q_goal: np.ndarray, tol: float, ptc):
        """Return ``(path (K, dim), exact)`` or ``(None, False)`` if nothing was found."""
        raise NotImplementedError
