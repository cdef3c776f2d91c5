"""The hand's distances as OMPL validity checkers, clearance(-gradient) providers and a batched
motion validator.

- :class:`HandValidityChecker`: the learned :class:`~ompl_handnet.learn.DistanceModel`.
- :class:`ExactValidityChecker`: the same interface on :class:`~ompl_handnet.groundtruth.GroundTruth`
  (verification, and the baseline a user would otherwise write).
- :class:`RefinedValidityChecker`: the learned model where it is sure, the exact ground truth for the
  states whose learned distance lies within ``band`` of ``d_safe`` (where the model's error could flip
  the answer).

A state is valid iff ``d_min(q, X) > d_safe``; ``clearance = d_min - d_safe`` (m). Batched
``distances(S)`` / ``gradients(S)`` / ``valid(S)`` take reduced states ``(B, dim)`` of the
:class:`~ompl_handnet.planning.space.HandSpace`, for Python planners: no OMPL round trip per state.

Exceptions inside callbacks that OMPL's C++ code calls (``isValid``, ``clearance``, ``checkMotion``)
are caught and logged, and the state or motion is treated as invalid: an exception escaping into
OMPL would abort a solve or a whole benchmark. ``KeyboardInterrupt``/``SystemExit`` there become a
pending interrupt (:mod:`ompl_handnet.interrupts`) that terminates the solve; while one is pending
the callbacks answer "invalid" at once.
"""
from __future__ import annotations

import logging
import math

import numpy as np
from ompl import base as ob

from ..validation import as_configurations, as_margin, as_number
from .. import interrupts
from .scene import Scene
from .space import HandSpace, StateBuffer

__all__ = ["DistanceChecker", "HandValidityChecker", "ExactValidityChecker", "RefinedValidityChecker", "BatchMotionValidator"]

log = logging.getLogger("ompl_handnet")


class DistanceChecker(ob.StateValidityChecker):
    """Base of the distance-based validity checkers (the batched API of reduced states below, OMPL's
    ``isValid`` / ``clearance``); subclasses provide ``_min_distance(Q_full)`` and ``_gradient(Q_full)``."""

    def __init__(self, si, space: HandSpace | None, scene: Scene | None, d_safe: float, hand, source: str):
        super().__init__(si)
        if space is None:
            raise ValueError(f"{type(self).__name__} needs the HandSpace the SpaceInformation was built from")
        if hand.name != space.hand.name:
            raise ValueError(f"{source} is for hand {hand.name!r}, the space for {space.hand.name!r}")
        space.check_si(si)
        if scene is not None and not isinstance(scene, Scene):
            raise ValueError(f"scene must be a Scene (or None), got {type(scene).__name__}")
        self.space = space
        self.scene = scene if scene is not None else Scene()
        self.d_safe = as_margin(d_safe, "d_safe")
        self._buf = StateBuffer(space.space, space.dim)
        self.state_checks = 0  # states evaluated (single and batched)
        self.errors = 0

    # -------------------------------------------------------------- batched API (reduced states)
    def distances(self, S) -> np.ndarray:
        """``d_min`` ``(B,)`` (m) of reduced states ``S`` ``(B, dim)`` (or ``(dim,)`` -> float)."""
        return self._batched(S, self._min_distance)

    def _batched(self, S, fn):
        """``fn`` (full configurations -> (B,) distances) on reduced states, counted; float for one."""
        interrupts.check()  # a pending interrupt surfaces in the first batched query after a solve
        s, single = self.space.check(S)
        self.state_checks += len(s)
        d = fn(self.space.expand(s))
        return float(d[0]) if single else d

    def gradients(self, S) -> np.ndarray:
        """∂d_min/∂s ``(B, dim)`` (m/rad) of reduced states (the active joints' columns)."""
        s, single = self.space.check(S)
        self.state_checks += len(s)
        g = self._gradient(self.space.expand(s))[:, self.space.joints]
        return g[0] if single else g

    def distances_and_gradients(self, S) -> tuple[np.ndarray, np.ndarray]:
        """Both at once (one model call): ``(B,)`` m and ``(B, dim)`` m/rad."""
        s, single = self.space.check(S)
        d, g = self.own_distances_and_gradients(s)
        return (float(d[0]), g[0]) if single else (d, g)

    def own_distances_and_gradients(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`distances_and_gradients` of states a planner made itself: float64 ``(B, dim)``,
        finite by construction (tree nodes, which were checked, and their clipped DS steps), so not
        validated again (a fifth of a one-state query: 31 against 43 µs). Always ``(B,)``, ``(B, dim)``."""
        self.state_checks += len(s)
        d, g = self._distance_gradient(self.space.expand(s))
        return np.atleast_1d(d), np.atleast_2d(g)[:, self.space.joints]

    def screen(self, S) -> np.ndarray:
        """:meth:`distances` for screening: to discard candidates (edges, samples), never to accept
        them. The learned checker answers in the model's fastest arithmetic (bfloat16 for large
        batches where the CPU has it: 99 % of 60,000 random 16-D states within 0.33 mm of float32, all
        within 0.8 mm); the exact one as :meth:`distances`."""
        return self._batched(S, self._screen_distance)

    def _screen_distance(self, Q: np.ndarray) -> np.ndarray:
        return self._min_distance(Q)

    def screen_free(self, S) -> np.ndarray:
        """:meth:`valid` for screening (discarding candidates, never accepting them): in the
        arithmetic of :meth:`screen`, bool ``(B,)``."""
        return self._batched(np.atleast_2d(S), self._screen_free)

    def _screen_free(self, Q: np.ndarray) -> np.ndarray:
        return self._free(Q)

    def valid(self, S) -> np.ndarray:
        """``d_min > d_safe`` for each reduced state, bool ``(B,)`` (the learned checker decides it with
        early exits: :meth:`DistanceModel.is_free <ompl_handnet.learn.model.DistanceModel.is_free>`)."""
        return self._batched(np.atleast_2d(S), self._free)

    def _free(self, Q: np.ndarray) -> np.ndarray:
        """``d_min > d_safe`` of full configurations ``(B, dof)``: bool ``(B,)``."""
        return self._min_distance(Q) > self.d_safe

    def decides_exactly(self, S) -> np.ndarray:
        """Which reduced states ``S`` ``(B, dim)`` :meth:`valid` decides on the exact geometry where
        their distance is at most ``d_safe``: bool ``(B,)``. None here; the learned checker's are those
        near a start or goal the model refuses (``decide_endpoints_exactly``)."""
        return np.zeros(len(np.atleast_2d(S)), dtype=bool)

    def _one_free(self, q: np.ndarray) -> bool:
        """:meth:`_free` of one full configuration ``(dof,)`` (OMPL's one-state ``isValid``)."""
        return bool(self._free(q[None])[0])

    # -------------------------------------------------------------- OMPL callbacks (one state)
    def _read(self, state) -> np.ndarray | None:
        s = self._buf.read(state)
        return s.copy() if np.isfinite(s).all() else None

    def _state_distance(self, state) -> float | None:
        """d_min (m) of one OMPL state, None if it holds NaN or inf: OMPL's per-state callbacks, with
        as few numpy operations as possible (they are most of a state's cost)."""
        s = self._buf.read(state)
        if not math.isfinite(s.sum()):  # a sum is finite only if every term is (or it overflowed: invalid too)
            return None
        self.state_checks += 1
        q = self.space.expand(s.copy()[None])  # a new array: the queries release the GIL
        return float(self._min_distance(q)[0])

    def isValid(self, state) -> bool:
        if interrupts.requested():  # a pending Ctrl-C: answer at once, the solve is terminating
            return False
        try:
            s = self._buf.read(state)
            if not math.isfinite(s.sum()):  # NaN or inf in the state
                return False
            self.state_checks += 1
            q = s.copy() if self.space.is_identity else self.space.expand(s[None])[0]  # the queries release the GIL
            return bool(self._one_free(q))  # a Python bool for OMPL
        except Exception:  # never let an exception reach OMPL's C++ code
            self.errors += 1
            log.exception("isValid failed; the state is treated as invalid")
            return False
        except BaseException as e:  # KeyboardInterrupt/SystemExit: terminate the solve instead
            interrupts.request(e)
            return False

    def clearance(self, state) -> float:
        if interrupts.requested():
            return -np.inf
        try:
            d = self._state_distance(state)
            return -np.inf if d is None else d - self.d_safe
        except Exception:
            self.errors += 1
            log.exception("clearance failed")
            return -np.inf
        except BaseException as e:
            interrupts.request(e)
            return -np.inf

    def clearance_gradient(self, state) -> np.ndarray:
        """∂clearance/∂s ``(dim,)`` at an OMPL state (m/rad)."""
        s = self._read(state)
        if s is None:
            raise ValueError("state contains NaN or inf")
        return self.gradients(s[None])[0]

    def rows_per_state(self) -> int:
        """Network rows one state's query costs in the current scene: the self-collision row and one
        per group and obstacle point (the unit of the planners' ``eager_rows`` budgets)."""
        return 1 + len(self.space.hand.groups) * len(self.scene)

    def set_scene(self, scene: Scene) -> None:
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a Scene, got {type(scene).__name__}")
        self.scene = scene


class HandValidityChecker(DistanceChecker):
    """Validity from the learned :class:`DistanceModel`.

    Parameters
    ----------
    si : ompl.base.SpaceInformation of ``space.space``
    model : DistanceModel
    scene : Scene, optional (None or empty: self-collision only)
    d_safe : float
        Safety margin (m): valid iff d_min > d_safe.
    space : HandSpace
        The joint space ``si`` was built on.
    precision : str
        Arithmetic of every query (default "float32"): one precision for single states, edges and
        whole paths, so that a state never changes validity with the size of the batch it is in
        (the model's "auto" would switch large batches to bfloat16).
    """

    def __init__(self, si, model, scene: Scene | None = None, d_safe: float = 0.005, space: HandSpace | None = None,
                 precision: str = "float32"):
        super().__init__(si, space, scene, d_safe, model.hand, "the model")
        from ..learn.model import check_precision

        self.model = model
        self._model = model  # what the queries ask: the model, or its view without the frozen rows
        self.precision = check_precision(precision)

    def _pts(self):
        sc = self.scene
        return (None, None) if sc.empty else (sc.points, sc.radii)

    def compiled_query_args(self, batch: int) -> tuple | None:
        """The arguments, after the states, of one compiled distance-and-gradient query
        (``learn.compiled._field``) of up to ``batch`` of this checker's own reduced states, giving what
        :meth:`own_distances_and_gradients` gives; None where its queries take another path (a
        subclass that refines the model's answers, rows decided exactly, bfloat16, a batch too big for
        one compiled call). ``(f32, i64, f64, header, X3 (1, N, 3) m, radii (N,) m, has_radii, prune,
        limit_tolerance rad, fixed (dof,) rad, joints (dim,))``: for loops compiled around the query
        (``DSRun``: one compiled call for many DS steps)."""
        m = self._model
        if type(self) is not HandValidityChecker or self.frozen_groups or self.precision == "bfloat16":
            return None
        X, r = self._pts()
        N = 0 if X is None else len(X)
        if not m.fits_one_compiled_call(batch, N):
            return None
        prune, f = m._compiled_rows(N)[0], m._packed
        if X is None:
            X3, radii, has_radii = np.zeros((1, 0, 3)), np.zeros(0), False
        else:
            X3, radii, has_radii = np.require(X, np.float64, "CAW")[None], np.require(r, np.float64, "CAW"), True
        sp = self.space
        return (f.f32, f.i64, f.f64, f.header, X3, radii, has_radii, prune and f.n_bodies > 0, float(m.limit_tolerance),
                np.ascontiguousarray(sp.fixed, dtype=np.float64), np.ascontiguousarray(sp.joints, dtype=np.int64))

    def _min_distance(self, Q: np.ndarray) -> np.ndarray:
        X, r = self._pts()
        return self._with_frozen(np.atleast_1d(self._model.min_distance(Q, X, radii=r, precision=self.precision)))

    # ------------------------------------------------------------------ exact frozen rows
    frozen_groups: tuple[str, ...] = ()  #: groups decided on the exact geometry (:meth:`decide_frozen_exactly`)
    _frozen_truth = None  # the GroundTruth that measures them
    _frozen_columns = None  # (P + G,) bool: the distance columns (pairs, then groups) of the frozen rows
    _frozen_scene = None  # (scene, version, points, radii) the frozen distance was measured for
    _frozen_d = np.inf  # ... and that distance (m)

    def decide_frozen_exactly(self, groundtruth) -> None:
        """The rows no active joint moves are decided on the exact geometry, once per scene.

        In a joint subspace (the other joints fixed), the groups without an active joint (the palm
        and the fixed fingers) keep one pose: their self pairs with each other and their distances
        to the obstacles are constants of the problem, and the model's error on them is the same at
        every state. regrasp8_s1_0003: the fixed fingers' learned distance to the held object is
        4.59 mm, the exact 5.11 mm, d_safe 5 mm, so the model refused every state of the space. Here
        the exact geometry measures them (at the space's fixed configuration, at each new scene) and
        the model (:meth:`DistanceModel.excluding
        <ompl_handnet.learn.model.DistanceModel.excluding>`) answers the rows that move. Only where
        a finger is frozen: with the palm alone (the 16-D spaces) an exact query per scene update
        (2.5-3.6 ms for 4-48 points) would add to every replanning step of a dynamic scene.
        ``groundtruth``: a GroundTruth of the same hand, or a callable returning one."""
        h, active = self.space.hand, set(self.space.joints.tolist())
        frozen = tuple(g for g in h.groups if not active.intersection(np.asarray(h.group_joints[g]).tolist()))
        if not any(len(h.group_joints[g]) for g in frozen):  # no finger frozen: nothing to do
            return
        gt = groundtruth() if callable(groundtruth) and not hasattr(groundtruth, "min_distance") else groundtruth
        if gt.hand.name != h.name:
            raise ValueError(f"the ground truth is for hand {gt.hand.name!r}, the model for {h.name!r}")
        self._frozen_columns = np.array([a in frozen and b in frozen for a, b in h.group_pairs]
                                        + [g in frozen for g in h.groups])
        self._frozen_truth = gt
        self._frozen_scene = None
        self.frozen_groups = frozen
        self._model = self.model.excluding(frozen)
        self._prepared = None

    def _frozen(self) -> float:
        """The frozen rows' exact smallest distance (m) in the current scene (+inf: none frozen)."""
        if not self.frozen_groups:
            return np.inf
        sc, seen = self.scene, self._frozen_scene
        if seen is None or seen[0] is not sc or seen[1] != sc.version or seen[2] is not sc.points \
                or seen[3] is not sc.radii:  # a new scene, or this one moved
            # the frozen columns measured, the others only bounded (at_least -inf: never measured)
            need = np.where(self._frozen_columns, np.inf, -np.inf)[None]
            X, r = self._pts()
            D = self._frozen_truth.distance_columns(self.space.fixed, X, r, at_least=need)[0]
            self._frozen_d, self._frozen_scene = float(D[self._frozen_columns].min()), (sc, sc.version, sc.points, sc.radii)
        return self._frozen_d

    def _with_frozen(self, d: np.ndarray) -> np.ndarray:
        return d if not self.frozen_groups else np.minimum(d, self._frozen())

    def _frozen_free(self) -> bool:
        """Whether the frozen rows leave the states free (True when none are frozen)."""
        return not self.frozen_groups or self._frozen() > self.d_safe

    # ------------------------------------------------------------------ exact near the start and goal
    endpoint_radius = 0.0  #: rad; 0: no exact decisions (see :meth:`decide_endpoints_exactly`)
    _endpoints = None  # (k, dof) full configurations
    _endpoint_truth = None  # a GroundTruth, or a callable that loads one
    endpoint_exact = 0  #: states decided by the ground truth near the endpoints

    def decide_endpoints_exactly(self, endpoints, groundtruth, radius: float = 0.25) -> None:
        """Where the model refuses a state within ``radius`` rad (L2, full configuration) of one of
        ``endpoints`` ``(k, dof)`` (the problem's start and goal, full configurations, rad), the exact
        geometry decides it. The model errs low by up to ~3 mm near ``d_safe`` (docs/models.md), and a
        start or goal free by less than that on the exact geometry was refused by every learned
        planner (regrasp8_s1_0003; random16 train problem 5: start learned 3.9 mm, exact 5.8 mm, d_safe
        5 mm); 0.25 rad is about what a finger needs to gain 3 mm where ``|∂d/∂q|`` is 0.012 m/rad.
        Only the endpoints the model itself refuses (in the scene set now) are taken, and only refused
        states near them cost an exact query; the model's answers elsewhere, its distances and
        gradients stay as they are. ``groundtruth``: a GroundTruth of the same
        hand, or a callable returning one (loaded at the first such state)."""
        r = as_number(radius, "radius")
        if r < 0:
            raise ValueError(f"radius must be >= 0 (rad), got {r}")
        E, _ = as_configurations(endpoints, self.space.hand.dof, "endpoints")
        h, tol = self.space.hand, self.model.limit_tolerance
        inside = np.all((E >= h.lower - tol) & (E <= h.upper + tol), axis=1)  # outside: refused by the planners
        E = E[inside]
        refused = ~self._learned_free(E, self.precision) if len(E) else np.zeros(0, dtype=bool)
        self.endpoint_radius = r
        # only around the endpoints the model refuses in the scene of now: near accepted ones the exact
        # queries bought nothing and cost (random16 train problem 4: 785 states, 1.6 s of a 1.75 s solve)
        self._endpoints = E[refused].copy() if refused.any() else None
        self._endpoint_truth = groundtruth

    def decides_exactly(self, S) -> np.ndarray:
        S = np.atleast_2d(np.asarray(S, dtype=float))
        return self._near_endpoints(self.space.expand(S)) if len(S) else np.zeros(0, dtype=bool)

    def _near_endpoints(self, Q: np.ndarray) -> np.ndarray:
        """Which full configurations ``Q`` ``(B, dof)`` lie within ``endpoint_radius`` of an endpoint
        the model refuses: bool ``(B,)``."""
        if self._endpoints is None or self.endpoint_radius <= 0:
            return np.zeros(len(Q), dtype=bool)
        return np.linalg.norm(Q[:, None] - self._endpoints[None], axis=2).min(axis=1) <= self.endpoint_radius

    def _near_endpoints_exact(self, Q: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """``ok`` ``(B,)`` with the refused states near an endpoint decided on the exact geometry."""
        if self._endpoints is None or self.endpoint_radius <= 0 or ok.all():
            return ok
        no = np.flatnonzero(~ok)
        near = no[self._near_endpoints(Q[no])]
        if len(near) == 0:
            return ok
        gt = self._endpoint_truth
        if callable(gt) and not hasattr(gt, "min_distance"):
            gt = self._endpoint_truth = gt()
        X, r = self._pts()
        ok = np.array(ok, dtype=bool)
        ok[near] = np.atleast_1d(gt.is_free(Q[near], X, r, self.d_safe))
        self.endpoint_exact += len(near)
        return ok

    def _learned_free(self, Q: np.ndarray, precision: str) -> np.ndarray:
        """The model's decision ``(B,)`` bool (with the frozen rows' exact one)."""
        if not self._frozen_free():
            return np.zeros(len(Q), dtype=bool)
        X, r = self._pts()
        return np.atleast_1d(self._model.is_free(Q, X, self.d_safe, radii=r, precision=precision))

    def _free(self, Q: np.ndarray) -> np.ndarray:
        return self._near_endpoints_exact(Q, self._learned_free(Q, self.precision))

    def _one_free(self, q: np.ndarray) -> bool:
        out = self._one_free_learned(q)
        if out or self._endpoints is None:
            return bool(out)
        return bool(self._near_endpoints_exact(q[None], np.zeros(1, dtype=bool))[0])

    def _one_free_learned(self, q: np.ndarray) -> bool:
        sc = self.scene
        if self.frozen_groups and not self._frozen_free():
            return False
        fast = self._prepared
        if fast is None or fast[0] is not sc.points or fast[1] is not sc.radii:
            fast = self._prepared = self._prepare(sc)
        if fast[2]:
            out = self._model._free_one(q, fast[3], fast[4], self.d_safe)
            if out is not None:
                return out
        if sc.empty:
            return self._model.is_free(q, None, self.d_safe, precision=self.precision)
        return self._model.is_free(q, sc.points, self.d_safe, radii=sc.radii, precision=self.precision)

    _prepared = None  # (points, radii, usable, X3, radii) of the scene the one-state call last saw

    def _prepare(self, sc: Scene) -> tuple:
        """The scene's arrays as the model's one-state decision takes them, checked once per scene
        update (a third of isValid's time went to per-call argument checks). Only views: a scene whose
        arrays are edited in place is seen as it is now."""
        plain = lambda a: isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.carray
        if sc.empty:
            return sc.points, sc.radii, self.precision != "bfloat16", None, None
        usable = self.precision != "bfloat16" and plain(sc.points) and plain(sc.radii) and sc.points.ndim == 2 \
            and sc.radii.shape == (len(sc.points),)
        return sc.points, sc.radii, usable, sc.points[None] if usable else None, sc.radii if usable else None

    def _screen_distance(self, Q: np.ndarray) -> np.ndarray:
        X, r = self._pts()
        return self._with_frozen(np.atleast_1d(self._model.min_distance(Q, X, radii=r, precision="auto")))

    def _screen_free(self, Q: np.ndarray) -> np.ndarray:
        return self._near_endpoints_exact(Q, self._learned_free(Q, "auto"))

    def _grad_query(self, Q: np.ndarray):
        """``(d, ∂d/∂q, ∂d/∂x or None)`` of full configurations: where the frozen rows' exact
        distance is the smallest, ``d`` is it and the gradients are the whole model's (they steer;
        the frozen rows do not depend on the active joints, but on the points)."""
        X, r = self._pts()
        d, g, gx = self._model.min_distance(Q, X, grad=True, radii=r, precision=self.precision)
        d, g = np.atleast_1d(d), np.atleast_2d(g)
        if not self.frozen_groups:
            return d, g, gx
        f = self._frozen()
        won = d > f
        if won.any():
            d = np.where(won, f, d)
            _, g_all, gx_all = self.model.min_distance(Q[won], X, grad=True, radii=r, precision=self.precision)
            g = g.copy()
            g[won] = g_all
            if gx is not None:
                gx = np.array(gx).reshape(len(Q), -1, 3)
                gx[won] = np.asarray(gx_all).reshape(int(won.sum()), -1, 3)
        return d, g, gx

    def _distance_gradient(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, g, _ = self._grad_query(Q)
        return d, g

    def _gradient(self, Q: np.ndarray) -> np.ndarray:
        return self._distance_gradient(Q)[1]

    def distances_and_point_gradients(self, S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """d_min ``(B,)`` (m), ∂d_min/∂s ``(B, dim)`` (m/rad) and ∂d_min/∂x ``(B, N, 3)`` (m/m, zero
        except at the nearest point) for reduced states ``S`` ``(B, dim)``: what moving-obstacle
        terms need (one model call)."""
        s, _ = self.space.check(S)
        self.state_checks += len(s)
        d, g, gx = self._grad_query(self.space.expand(s))
        gx = np.zeros((len(s), 0, 3)) if gx is None else np.asarray(gx).reshape(len(s), -1, 3)
        return np.atleast_1d(d), np.atleast_2d(g)[:, self.space.joints], gx


class RefinedValidityChecker(HandValidityChecker):
    """The learned checker, exact where the model is unsure.

    A state whose learned ``d_min`` lies within ``band`` of ``d_safe`` gets its exact distance from
    the ground truth instead (distances, validity, screening and the distance returned with
    gradients; the gradients stay the model's: they only steer). With ``band`` above the model's
    error near the boundary, validity is the exact geometry's: no start or goal that is free with the
    margin on the exact geometry is refused because the model is off by a millimetre, and no state
    the model wrongly believes free by less than ``band`` is accepted. Far from the boundary (most
    states) a query costs what the learned one costs.

    Parameters
    ----------
    si, model, scene, d_safe, space, precision : as :class:`HandValidityChecker`
    groundtruth : GroundTruth of the same hand
    band : float
        m (default 3 mm: above the learned model's error at 99 % of near-boundary states, see
        docs/suite.md); 0 makes this the learned checker.
    """

    def __init__(self, si, model, groundtruth, scene: Scene | None = None, d_safe: float = 0.005,
                 space: HandSpace | None = None, band: float = 0.003, precision: str = "float32"):
        super().__init__(si, model, scene, d_safe, space, precision)
        if groundtruth.hand.name != model.hand.name:
            raise ValueError(f"the ground truth is for hand {groundtruth.hand.name!r}, the model for {model.hand.name!r}")
        self.groundtruth = groundtruth
        self.band = as_margin(band, "band")
        self.refined = 0  # states answered by the ground truth

    def _refine(self, Q: np.ndarray, d: np.ndarray) -> np.ndarray:
        near = np.abs(d - self.d_safe) < self.band
        if not near.any():
            return d
        sc, d = self.scene, np.array(d, dtype=float)
        d[near] = np.atleast_1d(self.groundtruth.min_distance(Q[near], None if sc.empty else sc.points,
                                                             None if sc.empty else sc.radii))
        self.refined += int(near.sum())
        return d

    def _min_distance(self, Q: np.ndarray) -> np.ndarray:
        return self._refine(Q, super()._min_distance(Q))

    # validity from the refined distances, not the learned decision
    _free = DistanceChecker._free
    _one_free = DistanceChecker._one_free

    def _screen_distance(self, Q: np.ndarray) -> np.ndarray:
        return self._refine(Q, super()._screen_distance(Q))

    def _screen_free(self, Q: np.ndarray) -> np.ndarray:
        return self._screen_distance(Q) > self.d_safe

    def _distance_gradient(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, g = super()._distance_gradient(Q)
        return self._refine(Q, d), g

    def distances_and_point_gradients(self, S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, g, gx = super().distances_and_point_gradients(S)
        s, _ = self.space.check(S)
        return self._refine(self.space.expand(s), d), g, gx


class ExactValidityChecker(DistanceChecker):
    """Validity from the exact :class:`GroundTruth` (same interface as :class:`HandValidityChecker`).

    Gradients are central finite differences of the exact distance (step ``fd_step`` rad): 2 x dim
    extra evaluations per state.
    """

    def __init__(self, si, groundtruth, scene: Scene | None = None, d_safe: float = 0.005,
                 space: HandSpace | None = None, fd_step: float = 1e-4):
        super().__init__(si, space, scene, d_safe, groundtruth.hand, "the ground truth")
        self.groundtruth = groundtruth
        self.fd_step = fd_step

    def _min_distance(self, Q: np.ndarray) -> np.ndarray:
        sc = self.scene
        return np.atleast_1d(self.groundtruth.min_distance(Q, None if sc.empty else sc.points,
                                                           None if sc.empty else sc.radii))

    def _free(self, Q: np.ndarray) -> np.ndarray:
        sc = self.scene
        return np.atleast_1d(self.groundtruth.is_free(Q, None if sc.empty else sc.points,
                                                      None if sc.empty else sc.radii, self.d_safe))

    def _distance_gradient(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._min_distance(Q), self._gradient(Q)

    def _gradient(self, Q: np.ndarray) -> np.ndarray:
        B, n = Q.shape
        E = np.eye(n) * self.fd_step
        Qp = (Q[:, None, :] + E[None]).reshape(-1, n)
        Qm = (Q[:, None, :] - E[None]).reshape(-1, n)
        d = self._min_distance(np.concatenate([Qp, Qm]))
        return ((d[: B * n] - d[B * n:]) / (2 * self.fd_step)).reshape(B, n)


#: coarse states of a long edge: every COARSE_STRIDE-th (and its last), checked before the others
COARSE_STRIDE = 8


def coarse_states(counts: np.ndarray) -> np.ndarray:
    """Which of the stacked states of edges with ``counts`` ``(E,)`` states each are checked first: of
    the edges longer than ``2 COARSE_STRIDE`` states, every ``COARSE_STRIDE``-th state and the last (a
    collision on an edge mostly spans several states, so these find it at an eighth of the cost).
    Returns a bool mask ``(counts.sum(),)``."""
    counts = np.asarray(counts, dtype=np.int64)
    first = np.cumsum(counts) - counts
    n = np.repeat(counts, counts)
    local = np.arange(len(n)) - np.repeat(first, counts)
    return (n > 2 * COARSE_STRIDE) & (((local + 1) % COARSE_STRIDE == 0) | (local == n - 1))


def segment_states(space: HandSpace, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The states the motion validator checks on every straight segment ``A[i] -> B[i]`` (reduced
    states ``(M, dim)``, rad; start excluded, at least one per segment), stacked, and each segment's
    first row in the stack ``(M,)``."""
    counts = np.maximum(space.segment_count(A, B), 1)
    idx = np.repeat(np.arange(len(A)), counts)
    first = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - np.repeat(first, counts) + 1) / np.repeat(counts, counts)
    return A[idx] + t[:, None] * (B[idx] - A[idx]), first


def segments_valid(checker, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(M,)`` validity of every straight segment ``A[i] -> B[i]`` (all the states
    :func:`segment_states` gives, decided by ``checker`` on its space) in at most two batched calls,
    coarse to fine as the motion validator checks one edge: :func:`coarse_states` first, then the
    other states of the segments still valid. The same answer as checking every state; an invalid
    segment mostly costs its coarse states only (DynamicPRMstar's lazy search: 5-11 % less time a
    16-D solve on the train splits, the same paths)."""
    if len(A) == 0:
        return np.zeros(0, dtype=bool)
    S, first = segment_states(checker.space, np.atleast_2d(A), np.atleast_2d(B))
    counts = np.diff(np.r_[first, len(S)])
    edge = np.repeat(np.arange(len(first)), counts)
    coarse = coarse_states(counts)
    ok = np.ones(len(first), dtype=bool)
    if coarse.any():
        np.logical_and.at(ok, edge[coarse], np.asarray(checker.valid(S[coarse]), dtype=bool))
    rest = ~coarse & ok[edge]
    if rest.any():
        np.logical_and.at(ok, edge[rest], np.asarray(checker.valid(S[rest]), dtype=bool))
    return ok


class BatchMotionValidator(ob.MotionValidator):
    """Checks all states of an edge in one batched call, the same states as OMPL's default
    discrete validator at the space's resolution (``validSegmentCount`` equal steps, start excluded).

    Set with ``si.setMotionValidator(BatchMotionValidator(si, checker))``. Long edges are checked
    coarse to fine (:func:`coarse_states` first, like OMPL's bisection order finds collisions
    early): the answer is the same, invalid edges cost less.
    """

    def __init__(self, si, checker: DistanceChecker):
        if not isinstance(checker, DistanceChecker):
            raise ValueError(f"BatchMotionValidator needs an ompl_handnet validity checker, got {type(checker).__name__}")
        checker.space.check_si(si, "motion validator's space information")
        super().__init__(si)
        self.checker = checker  # holds the HandSpace, not si (a reference to si would make a cycle)
        self._a = StateBuffer(checker.space.space, checker.space.dim)
        self._b = StateBuffer(checker.space.space, checker.space.dim)
        self.motions = 0
        self.states = 0

    def checkMotion(self, s1, s2) -> bool:
        if interrupts.requested():
            return False
        try:
            a, b = self._a.read(s1).copy(), self._b.read(s2).copy()
            if not (np.isfinite(a).all() and np.isfinite(b).all()):
                return False
            S = self.checker.space.motion_states(a, b)
            self.motions += 1
            coarse = coarse_states([len(S)])
            if coarse.any():
                self.states += int(coarse.sum())
                if not self.checker.valid(S[coarse]).all():
                    return False
                S = S[~coarse]
            self.states += len(S)
            return bool(self.checker.valid(S).all())
        except Exception:
            self.checker.errors += 1
            log.exception("checkMotion failed; the motion is treated as invalid")
            return False
        except BaseException as e:
            interrupts.request(e)
            return False
