"""One call from start and goal to a verified path: :func:`plan`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..hand import Hand
from .scene import Scene
from .space import make_space
from .validity import BatchMotionValidator, ExactValidityChecker, HandValidityChecker, RefinedValidityChecker
from .verify import METHODS, path_length, verify_path

__all__ = ["PlanResult", "plan", "make_setup", "seed_ompl", "CHECKERS"]

#: the validity checkers :func:`make_setup` builds by name
CHECKERS = ("learned", "exact", "refined", "spheres:coarse", "spheres:covering")


@dataclass
class PlanResult:
    """What :func:`plan` found.

    solved : an exact solution under the learned checker
    exact_valid : the path verified on the exact ground truth (``verify``): the continuous path certified
        collision-free (or, with ``verify="sample"``, every state 0.01 rad apart) and inside the joint
        limits; None when not verified (``verify=False``)
    path : (K, dof) full configurations, canonical joint order (rad)
    time : planning time (s)
    length : path length (rad, sum of segment L2 norms)
    planner : planner name
    min_exact_distance : smallest exact distance at the states verification evaluated (m)
    clearance_bound : certified lower bound of the exact clearance along the whole path (m; NaN unless certified)
    status : OMPL's planner status as text
    verify_time : seconds the exact verification took (after the solve)
    simplify_time : seconds OMPL's path simplification took (``simplify``; after the solve, before verifying)
    """

    solved: bool
    exact_valid: bool | None
    path: np.ndarray
    time: float
    length: float
    planner: str
    min_exact_distance: float = float("nan")
    status: str = ""
    counters: dict = field(default_factory=dict)
    clearance_bound: float = float("nan")
    verify_time: float = 0.0
    simplify_time: float = 0.0


def seed_ompl(seed: int) -> None:
    """Seed OMPL's random generators created from now on: every planner's samplers, made anew by its
    ``setup()`` / ``clear()``, so a new planner (or a run of ``ompl.tools.Benchmark``) after this call
    repeats its random numbers. OMPL warns that sampling already started when the process had drawn
    random numbers before; the seed takes effect all the same, and the warning is not shown."""
    from ompl import util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) + 1)  # OMPL ignores a seed of 0
    finally:
        ou.setLogLevel(level)


@lru_cache(maxsize=8)
def _load_hand(path: str, mtime_ns: int) -> Hand:
    return Hand.load(path)


def _hand(name_or_path) -> Hand:
    """The hand by name or file, loaded once per process (again if its description file changed)."""
    from ..resources import find_hand_file

    f = Path(find_hand_file(name_or_path)).resolve()
    return _load_hand(str(f), f.stat().st_mtime_ns)


@lru_cache(maxsize=4)
def _default_model(hand: str):
    from ..learn.model import DistanceModel

    return DistanceModel.load(hand)


@lru_cache(maxsize=4)
def _ground_truth(hand: str):
    from ..groundtruth import GroundTruth

    return GroundTruth(hand)


def make_setup(hand: Hand, start, goal, scene: Scene, d_safe: float, joints=None, model=None, resolution: float = 0.03,
               *, checker: str = "learned", groundtruth=None):
    """``(ss, space, chk)``: an ``og.SimpleSetup`` over ``joints`` (the others fixed at ``start``) with our
    checker (``"learned"``: the model, exact on the rows no active joint moves
    (:meth:`~.validity.HandValidityChecker.decide_frozen_exactly`) and where it refuses a state within 0.25 rad
    of a start or goal it refuses (:meth:`~.validity.HandValidityChecker.decide_endpoints_exactly`); ``"exact"``: the ground truth; ``"refined"``: the model, exact within
    3 mm of ``d_safe`` (:class:`~.validity.RefinedValidityChecker`); ``"spheres:coarse"`` /
    ``"spheres:covering"``: a sphere model, :class:`~.spheres.SphereValidityChecker`) and the batched motion validator,
    start and goal (full configurations, rad) set with a 1e-3 goal threshold."""
    from ompl import geometric as og

    space = make_space(hand, joints=joints, fixed=start, resolution=resolution)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    if checker == "exact":
        chk = ExactValidityChecker(si, groundtruth or _ground_truth(hand.name), scene, d_safe, space=space)
    elif checker == "learned":
        chk = HandValidityChecker(si, model or _default_model(hand.name), scene, d_safe, space=space)
        truth = groundtruth or (lambda: _ground_truth(hand.name))
        chk.decide_frozen_exactly(truth)  # first: the endpoints' decision below includes the frozen rows
        ends = space.expand(np.stack([space.from_full(start), space.from_full(goal)]))
        chk.decide_endpoints_exactly(ends, truth)
    elif checker == "refined":
        chk = RefinedValidityChecker(si, model or _default_model(hand.name), groundtruth or _ground_truth(hand.name),
                                     scene, d_safe, space=space)
    elif checker in ("spheres:coarse", "spheres:covering"):
        from .spheres import SphereValidityChecker

        chk = SphereValidityChecker(si, hand, scene, d_safe, space=space, spheres=checker.split(":", 1)[1])
    else:
        raise ValueError(f"checker must be one of {', '.join(CHECKERS)}, got {checker!r}")
    ss.setStateValidityChecker(chk)
    si.setMotionValidator(BatchMotionValidator(si, chk))
    ss.setStartAndGoalStates(space.new_state(si, space.from_full(start)), space.new_state(si, space.from_full(goal)), 1e-3)
    return ss, space, chk


def _one_configuration(hand: Hand, q, name: str) -> np.ndarray:
    """One full configuration ``(dof,)`` inside the joint limits, or a ``ValueError`` naming the joint."""
    a, single = hand.check_q(q, name, limits_tol=0.0)
    if not single:
        raise ValueError(f"{name} must be one configuration of shape ({hand.dof},), got {np.shape(q)}")
    return a[0]


def plan(start, goal, obstacles=None, planner: str = "DSRRTstar", time_limit: float = 1.0, d_safe: float = 0.005,
         joints=None, seed: int | None = None, model=None, hand: str | Hand = "allegro_left",
         resolution: float = 0.03, checker: str = "learned", verify: str | bool = "certify",
         simplify: bool | float = False, **planner_params) -> PlanResult:
    """Plan a collision-free motion of the hand from ``start`` to ``goal``.

    Parameters
    ----------
    start, goal : (dof,) full configurations (rad, canonical order)
    obstacles : Scene, (N, 3) points (m, hand frame), or None (self-collision only)
    planner : a name from :func:`planner_names` (ours or OMPL's)
    time_limit : seconds
    d_safe : safety margin (m)
    joints : active joints (names or indices); the others stay at ``start``'s values
    seed : seeds the planner (ours, or OMPL's random generators: :func:`seed_ompl`); the same seed, the same path
    model : a DistanceModel (default: the shipped one for ``hand``)
    resolution : rad between states checked on an edge while planning
    checker : one of :data:`CHECKERS` (default ``"learned"``; ``"refined"``: the model, with the exact
        distance wherever the model's lies within 3 mm of ``d_safe``: slower near obstacles, but it
        never refuses a start or goal that is free on the exact geometry because of the model's error)
    verify : how the result is checked on the exact geometry (:func:`~.verify.verify_path`):
        ``"certify"`` (default; the continuous path, nothing can hide between checked states),
        ``"sample"`` (states every 0.01 rad) or False (not checked: ``exact_valid`` is None)
    simplify : OMPL's path simplification of an exact solution (``og.SimpleSetup.simplifySolution``:
        shortcuts, vertex reduction and B-spline smoothing, every state and motion checked by the
        planning checker) before it is verified: False (default: the planner's path), True (until it
        stops improving) or a number of seconds (OMPL's termination condition for it, polled between
        its passes: it can run over by a pass, tens of ms in 16-D). The benchmarks' ``simplify = true`` does the
        same. On 16d_static with 48 points (seed 1) it shortened OMPL RRTConnect's 14.2-rad path to
        6.5 rad in 97 ms; the certificate of a shorter path costs less.
    planner_params : passed to the planner (ours: keyword arguments; OMPL's: setter names)

    Raises
    ------
    ValueError
        Bad input, named: ``start`` or ``goal`` of the wrong shape, non-finite or outside the joint
        limits; a non-positive or non-finite ``time_limit`` or ``resolution``; negative ``d_safe`` or
        ``seed``; ``simplify`` neither a bool nor a positive number of seconds; unknown joints, planner
        or planner parameters; a model for another hand.
        A start or goal in collision is not an error: the result is unsolved with OMPL's status
        ("Invalid start" / "Invalid goal").
    """
    from ompl import geometric as og

    from .planners import PYTHON_PLANNERS, make_planner

    from ..validation import as_margin, as_number, as_seed

    hand = hand if isinstance(hand, Hand) else _hand(hand)
    if verify is not False and verify not in METHODS:
        raise ValueError(f"verify must be one of {', '.join(map(repr, METHODS))} or False, got {verify!r}")
    q0, q1 = (_one_configuration(hand, q, name) for q, name in ((start, "start"), (goal, "goal")))
    time_limit = as_number(time_limit, "time_limit", positive=True)
    simplify = bool(simplify) if isinstance(simplify, (bool, np.bool_)) else as_number(simplify, "simplify", positive=True)
    d_safe = as_margin(d_safe, "d_safe")
    seed = as_seed(seed)
    if model is not None and model.hand.name != hand.name:
        raise ValueError(f"the model is for hand {model.hand.name!r}, not {hand.name!r}")
    model = model or _default_model(hand.name)
    scene = obstacles if isinstance(obstacles, Scene) else (Scene() if obstacles is None else Scene(obstacles))
    ss, space, chk = make_setup(hand, q0, q1, scene, d_safe, joints, model, resolution, checker=checker,
                                groundtruth=_ground_truth(hand.name) if checker in ("exact", "refined") else None)
    si = ss.getSpaceInformation()
    if planner in PYTHON_PLANNERS and seed is not None:
        planner_params.setdefault("seed", seed)
    elif seed is not None:
        seed_ompl(seed)
    p = make_planner(planner, si, **planner_params)
    ss.setPlanner(p)
    t = time.perf_counter()
    from .. import interrupts

    status = interrupts.solve(ss, time_limit)  # Ctrl-C ends the solve at once, then raises here
    elapsed = time.perf_counter() - t
    solved = bool(ss.haveExactSolutionPath())
    simplify_time = 0.0
    if solved and simplify is not False:
        t = time.perf_counter()
        ss.simplifySolution(0.0 if simplify is True else float(simplify))  # 0: until no improvement
        simplify_time = time.perf_counter() - t
    if ss.haveSolutionPath():
        sol = og.PathGeometric(ss.getSolutionPath())  # a copy: the setup's path dies with it
        path = space.to_full(np.array([space.read(sol.getState(i)) for i in range(sol.getStateCount())]))
    else:
        path = q0[None].copy()
    length = path_length(path)
    counters = dict(getattr(p, "counters", {}) or {})
    if verify is False:
        return PlanResult(solved=solved, exact_valid=None, path=path, time=elapsed, length=length, planner=planner,
                          status=status.asString(), counters=counters, simplify_time=simplify_time)
    t = time.perf_counter()
    check = verify_path(path, _ground_truth(hand.name), scene, method=verify)
    return PlanResult(solved=solved, exact_valid=solved and check.valid, path=path, time=elapsed,
                      length=length, planner=planner, min_exact_distance=check.min_distance,
                      status=status.asString(), counters=counters, clearance_bound=check.clearance_bound,
                      verify_time=time.perf_counter() - t, simplify_time=simplify_time)
