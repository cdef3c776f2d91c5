"""DS-guided RRT* (the paper's Algorithms 1-3): :class:`DSRRTstar`, static planning through OMPL's
``solve``, and :class:`TreeExecutor`, its online loop on the same tree.

The tree grows as in :mod:`~ompl_handnet.planning.planners.rrtstar` (batched samples, the variable
step, choose-parent and rewiring). Before any sampling the modulated DS is integrated from the start
(:meth:`DSRRTstar.root_check`) and, where it stalls, from the goal towards the start
(:meth:`DSRRTstar.reverse_root_check`); then the solution check integrates it from the new nodes nearest the
goal for ``K`` steps of ``dt``; a node whose DS trajectory stays valid and ends within ``ds_connect`` of
the goal (then joined by a checked straight segment) yields a path: tree path to the node, DS
curve, goal.

Dynamic loop (Algorithm 1, lines 2-8) and execution (Algorithm 3), online after ``solve``
(:meth:`DSRRTstar.update`, :meth:`DSRRTstar.step`, carried out by :class:`TreeExecutor`): every node
the obstacles' motion can have invalidated is re-evaluated in one batch, as are the edges, invalid
edges are cut and the detached subtrees reconnected (and a cut edge re-checked once the obstacles
have moved far enough to have freed it); ``step`` takes the robot's joints and the
current scene and returns the next waypoint and velocity: along the modulated DS when the best DS
node is the root, else towards the next tree node, re-rooting the tree as the robot reaches it.
Online work keeps the step's budget ``replan_time`` (a DS integration that needs more goes on at the
next step; the tree grows by at least one iteration), the plan followed is shortened by random
shortcuts for ``shortcut_time`` a step, the tree at its node budget drops the subtrees
cut off from the root, the robot waits up to ``wait_time`` before it takes a detour, and while no path
is known it goes on along the last plan up to the obstacle that blocks it (``approach``).

Which edges are re-checked: an edge's stored clearance (its smallest distance over the checked
states) is a lower bound that the obstacles' motion lowers by at most their largest displacement (a
distance to a point set is 1-Lipschitz in the points; ``lipschitz`` = 1.5 leaves room for the
learned model). Edges whose bound stays above ``d_safe`` need no query; the others are re-checked
in one batch. Bounds of unchecked edges are lowered, so the test stays sound over many updates.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...bounds import point_segment_distances
from ...jit import numba
from ...learn.compiled import _field
from ...validation import as_number
from ..ds import evasive_velocity, modulated_row, modulated_velocity
from ..verify import densify
from .base import CONTROL_PERIOD_S, StepResult, follow_path
from .rrtstar import ESCAPE_EDGES_HELP, LAZY_POINTS_HELP, VariableStepRRTstar, VariableStepRRTstarSettings
from .settings import TIGHTEN_HELP, OnlineSettings, param
from .tree import distance_matrix

__all__ = ["DSRRTstar", "DSRRTstarSettings", "DSRun", "TreeExecutor", "StepResult"]

_STALL_WINDOW = 10  # DS steps over which a trajectory must come ds_stall closer to the goal
_DETOUR = 1.5  # a new plan this many times the length of the one followed is a detour (wait_time)
_DS_SHARE = 0.5  # of the online replanning budget for the DS integration (TreeExecutor._find_plan)
_APPROACH_RES = 0.02  # rad between the states of a blocked plan checked before the robot goes on along it
_APPROACH_BAND = 0.003  # m above d_safe the robot keeps while it goes on (3 control steps of a 0.2 m/s obstacle)
_SHORTCUT_NODES = 6  # nodes of a plan's tree path (farthest along first) the root tries to see straight
_SHORTCUT_REACH = 1.5  # rad, the longest such edge (at 0.03 rad: 50 states)
_SHORTCUT_TRIES = 4  # random shortcuts of the followed plan checked per batch (TreeExecutor._improve)
_SHORTCUT_MIN = 1e-3  # rad, the least saving a shortcut is worth checking for
# of the gap to the goal the robot's DS closes per control step at most (its gain: this / dt); at 0.5
# the modulation's tangential gain, at most 2, cannot overshoot the goal
_GOAL_STEP = 0.5


@dataclass(frozen=True, kw_only=True)
class DSRRTstarSettings(OnlineSettings, VariableStepRRTstarSettings):
    """DSRRTstar's parameters (the paper's values where it gives them).

    ``batch`` 0 (default) is the dimension rule, 16 samples per iteration up to 8-D, 64 above,
    chosen on the suites' train splits (``benchmarks/suite_sweep.py``, tables in
    benchmarks/results/sweep_dsrrtstar.md; 8 problems per family, 5 s): on finger2 and regrasp8
    batch 16 solved 12 of 12 (64: 7 of 12, regrasp8 1 of 6) and was the fastest of 8-32; on fist16
    (16-D) 64 solved 8 of 8 (16: 6 of 8); on dynamic16's 16-D problems at step 0 both solved 7 of 8,
    64 3x slower. ``rewire_radius`` 0.7 rad is 17-20 % faster than 1.0 in 16-D with 9.5 % longer
    unsimplified paths (train splits, docs/planners.md "The rewiring radius"): 1.0 stays, the paper's
    RRT*. Online the reattachment of detached subtrees has its own radius, ``reattach_radius`` (1.0:
    2-D, an oscillating obstacle on the path, the goal was not reached in 600 steps with 0.5, reached
    in 254 with 1.0).

    ``lazy_points`` 1: in 16-D a solution's tree path holds 3-20 of the tree's hundreds of edges,
    so the others are only screened at their midpoint (as DynamicPRMstar's ``coarse_points``): on
    the 16-D train splits (25 problems per family, ``benchmarks/results/sweep_dsrrtstar_lazy.md``)
    the median solve 0.116 -> 0.071 s (fist16 0.159 -> 0.093, cloud16 0.318 -> 0.166), success 99 ->
    100 %; of the edges confirmed 0-25 % were invalid and cut.

    ``dq_u`` 1.0 rad (the paper: 0.5), the step where the sample direction does not lower the
    distance: on the 16-D train splits (25 problems per family x 2 runs,
    ``benchmarks/results/sweep_dsrrtstar_dq.md``) 0.5 / 1.0 / 1.5 took paired 1.000 / 0.799 / 0.833,
    fist16 0.051 / 0.024 / 0.028 s at the median; on 50 problems per family 0.75 / 1.0 / 1.25 took
    1.082 / 1.000 / 0.996, every run solved; 8-D and 2-D 0.96 (finger2 0.044 -> 0.031 s). In 16-D
    the tree reaches around the obstacles sooner: fist16 train problem 31, which no seed of 1-3
    solved in 5 s with 0.5, took 0.28-1.2 s.

    Online (the dynamic16 train split, 50 problems, ``benchmarks/online_split.py``; docs/planners.md
    "Session 26"): ``online_speed`` 6 rad/s (the goal in 44 / 47 / 48 / 49 of 50 runs at 4 / 5 / 6 /
    7 rad/s; 7 is the Allegro's joint velocity limit, which the safety filter and the evasive command
    need room above) and ``shortcut_time`` 4 ms a control step (48 of 50 against 45 without, at 6
    rad/s; latency median 6.5 against 2.8 ms, p90 20.0 against 11.4 ms).

    The DS check: ``K`` 50 steps (the paper's value) of ``dt`` 0.02 s (the paper: 0.01); ``ds_gain`` 10
    (f = -ds_gain (q - q_g)) and ``ds_speed`` 4 rad/s (cap): the DS then moves at constant speed
    until 0.4 rad from the goal, so one check reaches up to 4 rad (0.08 rad a step; the curve's
    segments are checked at the space's resolution like any edge). On the train splits (25 problems
    per family, ``benchmarks/results/sweep_dsrrtstar_dt.md``) dt 0.01 took 1.28x the time of 0.02 in
    16-D (paired), 1.09x in 2-D and 8-D, every family 100 % both ways; 0.03 and 0.04 were faster again
    but missed one cloud16 problem each; online (dynamic16 train) the goal counts were within the
    runs' spread and the median replanning latency fell from 3.1 to 2.5 ms. (With the authors' gain
    2 and cap 2 the exponential approach covers only ~0.3 rad in K dt = 0.5 s, and 4 of 6 seeds of
    the 16-D problem exhausted 1,000 nodes; with gain 10 and cap 4, 9 of 9 solved.) ``ds_probability`` 0.3
    (the paper: 10 %): the check runs in that fraction of iterations, from the ``ds_nodes`` (16)
    nodes nearest the goal among those added since the last one; ``ds_margin`` (1 mm) and
    ``ds_stall`` (0.05 rad per 10 steps) keep the integration off d_safe and drop stalled
    trajectories (ds_check). These three were chosen on the train splits (docs/planners.md).

    ``reverse_check`` true: where the DS from the start stalls, the DS from the goal towards the start
    is integrated once before any sampling (dynamic16 train: 30 -> 37 of 50 problems solved so;
    docs/planners.md "DS from the start").

    ``tighten`` true: a static solve's exact path is tightened on the learned distance before it is
    published (:func:`~ompl_handnet.planning.tighten.tighten_path`; on the 16-D train splits 1.05-1.06x
    the straight line against RRTConnect's simplified 1.5x, 10-32 ms more a solve; docs/planners.md
    "Path tightening"). The online loop follows the tree, not that path.

    The safety filter (``safety_filter``, ``barrier_rate``): no distance of the hand (each self pair,
    each group to each obstacle point) may fall faster than the rate allows, whichever distance is the
    smallest (on dynamic16 the hand was otherwise hit where two distances competed).
    """

    batch: int = param(0, "samples per iteration; 0: by the problem's dimension (16 up to 8-D, 64 above)", low=0)
    tighten: bool = param(True, TIGHTEN_HELP)
    dq_u: float = param(1.0, "rad, the largest extension step (the paper: 0.5; chosen on the train splits)", low=0.0,
                        open_low=True)
    lazy_points: int = param(1, LAZY_POINTS_HELP, low=0)
    escape_edges: int = param(4, ESCAPE_EDGES_HELP, low=0)
    bidirectional_dim: int = param(8, "problems of at most this many dimensions also grow a tree from the goal, "
                                   "joined to the start tree (VariableStepRRTstarSettings; 0: never)", low=0)
    ds_probability: float = param(0.3, "probability of running the DS solution check in an iteration", low=0.0, high=1.0)
    reverse_check: bool = param(True, "where the DS from the start does not reach the goal, the DS from the goal "
                                "towards the start is integrated once before any sampling (reverse_root_check)")
    K: int = param(50, "DS integration steps of the solution check", low=0)
    dt: float = param(0.02, "s per DS integration step (the paper: 0.01; chosen on the train splits)", low=0.0)
    ds_gain: float = param(10.0, "nominal DS gain (1/s): f = -ds_gain (q - q_goal)", low=0.0)
    ds_speed: float = param(4.0, "rad/s, the DS speed cap of the solution check", low=0.0)
    alpha1: float = param(100.0, "1/m, the modulation's Γ scale: Γ = alpha1 (d - d_safe) + 1", low=0.0)
    rho: float = param(1.0, "the modulation's reactivity exponent", low=0.0, open_low=True)
    ds_nodes: int = param(16, "most nodes (those nearest the goal) a solution check integrates from; 0: all new "
                          "nodes", low=0)
    ds_margin: float = param(0.001, "m, the DS integration aims this far outside d_safe", low=0.0)
    ds_stall: float = param(0.05, "rad, a DS trajectory that comes less than this closer to the goal over 10 "
                            "steps is dropped (0: never)", low=0.0)
    ds_connect: float = param(0.1, "rad, distance to the goal at which a DS trajectory is joined to it straight",
                              low=0.0)
    replan_time: float = param(0.02, "s a control step works online at most (beyond one tree iteration): the scene "
                               "update, replanning when a scene change left no path, the shortcuts", low=0.0)
    replan_nodes: int = param(32, "connected nodes (closest to the goal) whose DS is re-integrated on replanning",
                              low=0)
    eager_rows: int = param(5_000, "network rows (states x (1 + 5 points)) up to which edges that may have become "
                            "invalid are re-checked at once after a scene change, else lazily (when a plan uses "
                            "them)", low=0)
    wait_time: float = param(0.25, "s the robot holds (evading) before it takes a detour 1.5x as long as the plan "
                             "a moving obstacle blocked", low=0.0)
    approach: float = param(0.5, "rad along the last plan, once a moving obstacle blocked it, that are checked "
                            "for the robot to go on up to the obstacle (0: it holds where the plan was lost)",
                            low=0.0)
    reroot_tol: float = param(0.02, "rad, the robot has reached the next tree node", low=0.0)
    shortcut_time: float = param(0.004, "s per control step spent shortening the plan the robot follows (random "
                                 "shortcuts of its tree path and DS curve, checked on the learned model; 0: none)",
                                 low=0.0)
    reattach_radius: float = param(1.0, "rad, online: how far from a connected node a subtree the obstacles cut "
                                   "off is reattached (and searched near nodes that became free again)", low=0.0,
                                   open_low=True)


class DSRRTstar(VariableStepRRTstar):
    """DS-guided RRT*. Parameters: :class:`DSRRTstarSettings`; online: :meth:`update`, :meth:`step`
    (the :class:`~ompl_handnet.planning.planners.base.OnlinePlanner` protocol)."""

    Settings = DSRRTstarSettings
    #: a solution's tree edges are confirmed in full (confirm_path), its DS curve and the straight
    #: segment to the goal checked by DSRun.finish, a goal tree's join edge by _join
    checks_own_paths = True

    def clear(self):
        super().clear()
        self.executor = None

    def setup(self):
        super().setup()
        # compiled (or loaded from the disk cache) here, not in the first timed solve
        warm_up_kernels(self._si.getStateValidityChecker())

    executor: "TreeExecutor | None" = None

    @property
    def _reattach_radius(self) -> float:
        return self.settings.reattach_radius

    # -------------------------------------------------------------- DS solution check (Algorithm 2)
    def _init_tree(self, q0: np.ndarray) -> None:
        super()._init_tree(q0)
        self.curves: dict[int, np.ndarray] = {}  # verified DS curves: node -> (k, dim), ending at the goal

    def ds_check(self, idx: np.ndarray, q_goal: np.ndarray, steps=None, tree=None):
        """Integrate the modulated DS from nodes ``idx`` for ``steps`` (default ``K``; an int or one
        per node) steps, all trajectories in one batched query per step; return (node, trajectory)
        of the cheapest one that reaches the goal and verifies, or None. ``idx`` are nodes of ``tree``
        (default the planner's; another one, such as :meth:`reverse_root_check`'s goal-rooted tree,
        stores no curve). A state is valid as for the tree (``admit``). The integration is a :class:`DSRun` (the online loop spreads one over
        several control steps); it stops early when the planner's ``_stop`` holds.

        The integration aims ``ds_margin`` outside d_safe (Γ = alpha1 (d - d_safe - ds_margin) + 1:
        the modulated flow slides along its Γ = 1 surface, and explicit Euler steps on it cross d_safe
        by rounding: on cloud16 most DS trajectories from the start died at 4.9-5.0 mm); a trajectory
        that comes less than ``ds_stall`` rad closer to the goal over :data:`_STALL_WINDOW` steps has
        stalled at a local minimum of the flow and is dropped (it would never reach the goal).
        """
        if len(idx) == 0:
            return None
        run = DSRun(self, idx, q_goal, self.settings.K if steps is None else steps, tree)
        run.advance(self._stop)
        return run.finish()

    def ds_velocity(self, Q: np.ndarray, d: np.ndarray, g: np.ndarray, q_goal: np.ndarray,
                    gain: float | None = None, speed: float | None = None) -> np.ndarray:
        """``(B, dim)`` rad/s, the modulated DS at states ``Q`` ``(B, dim)`` with learned distances ``d``
        ``(B,)`` (m) and gradients ``g`` ``(B, dim)`` (m/rad): the nominal DS to ``q_goal`` (gain
        ``gain``, default ``ds_gain``) modulated with Γ = alpha1 (d - d_safe - ds_margin) + 1 (what the
        DS check integrates and the robot follows)."""
        s = self.settings
        return modulated_velocity(Q, q_goal, s.ds_gain if gain is None else gain,
                                  s.ds_speed if speed is None else speed, d, g, s.alpha1,
                                  self.checker.d_safe + s.ds_margin, s.rho)

    def root_check(self, q_goal: np.ndarray, tol: float):
        """The DS from the start, before any sampling: where the modulated DS alone reaches the goal
        (half of regrasp8's and dynamic16's train problems), that is the path, in one integration.
        Its horizon is :meth:`ds_horizon` (``K`` steps reach 4 rad; starts are up to 4 rad from their
        goals). Where it does not, and ``reverse_check`` holds, the DS from the goal towards the start
        (:meth:`reverse_root_check`)."""
        root = np.array([self.tree.root])
        hit = self.ds_check(root, q_goal, self.ds_horizon(root, q_goal))
        if hit is None and self.settings.reverse_check and not self.online:
            hit = self.reverse_root_check(q_goal)
        return hit

    def reverse_root_check(self, q_goal: np.ndarray):
        """The modulated DS integrated from the goal towards the start (the start its attractor): the
        flow stalls in front of an obstacle from one side and not from the other, so where the DS
        from the start stalled this one can reach it (dynamic16 train split: the forward check
        reached the goal on 30 of 50 problems, either of the two on 37). Its trajectory, reversed,
        joins the tree as a chain of nodes from the root (edges checked by the DS check;
        their stored clearance just above d_safe, so that any obstacle motion re-checks them online);
        returns the hit ``(node, curve)``: the chain's last node and the goal, or None."""
        t, d_safe = self.tree, self.checker.d_safe
        q_start = t.q[t.root].copy()
        gt = self._rooted_tree(q_goal)
        if not self._admit_root(gt):
            return None
        root = np.array([gt.root])
        hit = self.ds_check(root, q_start, self.ds_horizon(root, q_start, gt), gt)
        if hit is None:
            return None
        # hit[1]: the DS states after the goal, ending at the start; reversed, without the start: the
        # chain's last node is joined to the goal by the trajectory's first (checked) segment
        chain = hit[1][:-1][::-1]
        if len(chain) == 0:
            return t.root, q_goal[None].copy()
        d, g = self.checker.own_distances_and_gradients(chain)
        cost = np.cumsum(np.linalg.norm(np.diff(np.vstack([q_start[None], chain]), axis=0), axis=1))
        idx = t.add(chain, np.r_[t.root, len(t) + np.arange(len(chain) - 1)], cost, d, g,
                    np.full(len(chain), np.nextafter(d_safe, np.inf)))
        self.counters["reverse_root"] = 1
        self.curves[int(idx[-1])] = q_goal[None].copy()
        return int(idx[-1]), q_goal[None].copy()

    def ds_horizon(self, idx: np.ndarray, q_goal: np.ndarray, tree=None) -> np.ndarray:
        """``(n,)`` DS steps for a check from nodes ``idx`` that must reach the goal however far they
        are: ``K`` more than each one's straight line takes at ``ds_speed``."""
        s = self.settings
        gap = np.linalg.norm((self.tree if tree is None else tree).q[idx] - q_goal, axis=1)
        return s.K + np.ceil(gap / max(s.ds_speed * s.dt, 1e-9)).astype(np.int64)

    def solution_check(self, new_idx: np.ndarray, q_goal: np.ndarray, tol: float, rng):
        """Algorithm 2, with probability ``ds_probability`` per iteration, from the ``ds_nodes`` nodes
        nearest the goal among those added since the last check. (Earlier DS candidates are not re-integrated here: in a static scene their DS
        trajectories are the same; after a scene change the executor re-checks them.)"""
        self._pending = np.r_[self._pending, new_idx].astype(np.int64)
        if rng.random() >= self.settings.ds_probability:
            return None
        idx, self._pending = self._pending, np.zeros(0, dtype=np.int64)
        if self.settings.ds_nodes and len(idx) > self.settings.ds_nodes:  # the nodes nearest the goal
            gap = np.linalg.norm(self.tree.q[idx] - q_goal, axis=1)
            idx = idx[np.argsort(gap, kind="stable")[: self.settings.ds_nodes]]
        return self.ds_check(idx, q_goal)

    def _solve(self, q_start, q_goal, tol, ptc):
        self.executor = None
        path, exact = super()._solve(q_start, q_goal, tol, ptc)
        if self.hit is not None:  # a join with the goal tree: the plan's "curve" is the goal itself
            self.curves.setdefault(int(self.hit[0]), self.hit[1])
        self.executor = TreeExecutor(self, self.hit)
        return path, exact

    # -------------------------------------------------------------- online (the OnlinePlanner protocol)
    def _require_executor(self) -> "TreeExecutor":
        if self.executor is None:
            raise RuntimeError(f"{self.getName()}: call solve() first (it builds the tree the online loop works on)")
        return self.executor

    def update(self, scene) -> dict:
        """Re-evaluate the tree under a changed ``scene`` (:meth:`TreeExecutor.update`)."""
        return self._require_executor().update(scene)

    def step(self, q_actual, scene=None, dt: float = CONTROL_PERIOD_S) -> StepResult:
        """One control step from ``q_actual`` ``(dim,)`` (rad) (:meth:`TreeExecutor.step`)."""
        return self._require_executor().step(q_actual, scene, dt)


class DSRun:
    """One batched integration of the modulated DS from tree nodes ``idx`` towards ``q_goal``, for
    ``steps`` (an int or ``(n,)``, one horizon per node) steps of ``dt``: :meth:`advance` integrates
    until every trajectory has reached the goal, died or run out of steps, or until ``stop()``
    holds, and can be called again to go on (the online loop spreads one integration over several
    control steps: the states integrated before a scene change are checked again by
    :meth:`finish`); :meth:`finish` verifies the trajectories that reached the goal, cheapest first.
    See :meth:`DSRRTstar.ds_check`."""

    def __init__(self, planner: "DSRRTstar", idx: np.ndarray, q_goal: np.ndarray, steps, tree=None):
        self.planner, self.q_goal = planner, np.ascontiguousarray(q_goal, dtype=np.float64)
        self.tree = planner.tree if tree is None else tree  # whose nodes ``idx`` are
        self.idx = np.asarray(idx, dtype=np.int64)
        n = len(self.idx)
        self.steps = np.broadcast_to(np.asarray(steps, dtype=np.int64), (n,)).copy()
        self.T = np.empty((n, int(self.steps.max(initial=0)) + 1, len(q_goal)))  # T[i, :pos[i] + 1]: accepted states
        self.T[:, 0] = self.tree.q[self.idx]
        self.pos = np.zeros(n, dtype=np.int64)
        self.alive = np.ones(n, dtype=bool)
        self.reached = np.zeros(n, dtype=bool)

    @property
    def done(self) -> bool:
        """Every trajectory has reached the goal, died or run out of steps."""
        return not np.any(self.alive & ~self.reached & (self.pos < self.steps))

    def advance(self, stop, min_steps: int = 0) -> bool:
        """Integrate until :attr:`done` or ``stop()`` (polled after the first ``min_steps`` steps; in a
        static solve every :data:`_DS_CHUNK` steps); returns :attr:`done`.

        In a static solve the steps run in compiled chunks (:func:`_ds_advance`: the query, the step
        and the trajectories' bookkeeping in one call) where the checker's queries are the model's
        compiled ones (``checker.compiled_query_args``); a step where a state is not clear of d_safe (the
        checker's decision then: :meth:`~.base.HandPlanner.admit`) or where that query would not
        answer runs here. The same trajectories either way; one state's DS step cost ~100 µs in the
        Python loop against a ~30 µs query (dynamic16 train: 30 steps, 2.8 ms of a 5.6 ms solve)."""
        p, T, pos, alive, reached = self.planner, self.T, self.pos, self.alive, self.reached
        s, q_goal, chk = p.settings, self.q_goal, p.checker
        lo, hi = (np.ascontiguousarray(b, dtype=np.float64) for b in (p.space.lower, p.space.upper))
        # static solves only: online, the control step's budget is polled at every step, as measured
        fast = None if p.online or not hasattr(chk, "compiled_query_args") else chk.compiled_query_args(len(self.idx))
        if fast is not None:
            d_left, g_left = np.empty(len(self.idx)), np.empty((len(self.idx), T.shape[2]))
        taken = 0
        while True:
            live = np.flatnonzero(alive & ~reached & (pos < self.steps))
            if len(live) == 0 or (taken >= min_steps and stop()):
                return len(live) == 0
            known = None
            if fast is not None:
                n, queried, status = _ds_advance(*fast, chk.d_safe, T, pos, alive, reached, self.steps, q_goal, lo, hi,
                                                 s.ds_gain, s.ds_speed, s.alpha1, chk.d_safe + s.ds_margin, s.rho,
                                                 s.dt, s.ds_connect, s.ds_stall, _STALL_WINDOW,
                                                 min_steps - taken if taken < min_steps else _DS_CHUNK, d_left, g_left)
                taken += n
                p.counters["ds_steps"] = p.counters.get("ds_steps", 0) + queried
                chk.state_checks += queried
                if status in (_DS_DONE, _DS_CHUNK_END):
                    continue
                live = np.flatnonzero(alive & ~reached & (pos < self.steps))
                if status == _DS_LEFT:  # queried (and counted) already: the checker decides the low states
                    known = d_left[: len(live)].copy(), g_left[: len(live)].copy()
            self._python_step(live, lo, hi, known)
            taken += 1

    def _python_step(self, live: np.ndarray, lo: np.ndarray, hi: np.ndarray, known=None) -> None:
        """One DS step of the trajectories ``live`` through the checker (every state decided as the
        tree's: :meth:`~.base.HandPlanner.admit`); ``lo``, ``hi``: the joint limits (rad); ``known``:
        their states' distances and gradients, where already queried."""
        p, s = self.planner, self.planner.settings
        Q = self.T[live, self.pos[live]]
        if known is None:
            d, g = p.checker.own_distances_and_gradients(Q)
            p.counters["ds_steps"] = p.counters.get("ds_steps", 0) + len(live)
        else:
            d, g = known
        ok, d = p.admit(Q, d)
        _ds_step(self.T, self.pos, self.alive, self.reached, live, np.asarray(ok, dtype=bool),
                 np.asarray(d, dtype=np.float64), np.ascontiguousarray(g, dtype=np.float64), self.q_goal, lo, hi,
                 s.ds_gain, s.ds_speed, s.alpha1, p.checker.d_safe + s.ds_margin, s.rho, s.dt, s.ds_connect, s.ds_stall,
                 _STALL_WINDOW)

    def finish(self):
        """``(node, curve)`` of the cheapest trajectory that reached the goal and whose states and
        segments (then a straight one to the goal) are valid now, or None; stored in the planner's
        ``curves`` where the run is from the planner's tree. Nodes cut off from the root since the
        start are skipped."""
        p, q_goal, s = self.planner, self.q_goal, self.planner.settings
        t = self.tree
        cand = np.flatnonzero(self.reached & self.alive)
        cand = cand[np.isfinite(t.cost[self.idx[cand]])]
        for c in cand[np.argsort(t.cost[self.idx[cand]], kind="stable")]:  # cheapest first; the first verified one
            Tc = self.T[c, : self.pos[c] + 1]
            k = int(np.argmax(np.linalg.norm(Tc - q_goal, axis=1) <= s.ds_connect))
            curve = np.concatenate([Tc[1 : k + 1], q_goal[None]])
            if p.edges_valid(np.concatenate([Tc[:1], curve[:-1]]), curve).all():
                node = int(self.idx[c])
                if t is p.tree:
                    p.curves[node] = curve
                return node, curve
        return None


_DS_CHUNK = 4  # compiled DS steps between two polls of the termination condition (~0.15 ms for one trajectory)
_DS_DONE, _DS_CHUNK_END, _DS_LEFT, _DS_REFUSED = 0, 1, 2, 3  # what _ds_advance returns


@numba.njit(cache=True, nogil=True)
def _ds_advance(f32, i64, f64, header, X3, radii, has_radii, prune, tol, fixed, joints, d_safe, T, pos, alive, reached,
                steps, q_goal, lo, hi, gain, speed, alpha1, d_ref, rho, dt, connect, stall, window, max_steps,
                d_left, g_left):  # pragma: no cover (compiled)
    """Up to ``max_steps`` steps of :meth:`DSRun.advance` in one call: each the live trajectories'
    states queried with gradients (``learn.compiled._field``, the arguments of
    ``checker.compiled_query_args``), then :func:`_ds_step`. Returns ``(steps taken, states queried,
    status)``: :data:`_DS_DONE` (no live trajectory left), :data:`_DS_CHUNK_END`, :data:`_DS_LEFT`
    where a state is at or below ``d_safe`` (m): that step is left to the Python loop (the checker
    decides such states) with its live states' distances and gradients in ``d_left`` ``(n,)`` and
    ``g_left`` ``(n, dim)`` (their first rows, in the order of the live trajectories; counted in the
    states queried), or :data:`_DS_REFUSED` where the query refused a value (the Python loop's query
    names it). Nothing of a step left is written to the trajectories."""
    n_traj, dim, dof, N = T.shape[0], T.shape[2], fixed.shape[0], X3.shape[1]
    buf = np.empty(n_traj, np.int64)
    grad, no_stop = n_traj >= 0, np.inf  # typed as the Python callers' (a literal would compile _field again)
    queried = 0
    for taken in range(max_steps):
        B = 0
        for i in range(n_traj):
            if alive[i] and not reached[i] and pos[i] < steps[i]:
                buf[B] = i
                B += 1
        if B == 0:
            return taken, queried, 0
        live = buf[:B].copy()
        Q = np.empty((B, dof))
        for j in range(B):
            Q[j] = fixed
            for c in range(dim):
                Q[j, joints[c]] = T[live[j], pos[live[j]], c]
        d, gq, gx = np.empty(B), np.zeros((B, dof)), np.zeros((B, N, 3))
        if _field(f32, i64, f64, header, Q, X3, radii, has_radii, grad, prune, tol, no_stop, d, gq, gx) != 0:
            return taken, queried, 3
        queried += B
        g = np.empty((B, dim))
        for j in range(B):
            for c in range(dim):
                g[j, c] = gq[j, joints[c]]
        for j in range(B):
            if not d[j] > d_safe:
                d_left[:B] = d
                g_left[:B] = g
                return taken, queried, 2
        _ds_step(T, pos, alive, reached, live, np.ones(B, np.bool_), d, g, q_goal, lo, hi, gain, speed, alpha1, d_ref,
                 rho, dt, connect, stall, window)
    return max_steps, queried, 1


@numba.njit(cache=True, nogil=True)
def _ds_step(T, pos, alive, reached, live, ok, d, g, q_goal, lo, hi, gain, speed, alpha1, d_ref, rho, dt, connect,
             stall, window):  # pragma: no cover (compiled)
    """One Euler step of :class:`DSRun`'s live trajectories ``live`` from their states ``T[live,
    pos[live]]`` (distances ``d``, gradients ``g``; ``ok``: admitted): a refused state ends its
    trajectory; the others step along :meth:`DSRRTstar.ds_velocity` (clipped to the limits) and
    have reached the goal within ``connect`` rad, or stalled (``stall`` rad closer over ``window``
    steps), or go on. In place; one compiled call instead of ~20 numpy operations a step."""
    n = T.shape[2]
    v = np.empty(n)
    for j in range(live.shape[0]):
        i = live[j]
        if not ok[j]:
            alive[i] = False
            continue
        k = pos[i]
        modulated_row(T[i, k], q_goal, gain, speed, d[j], g[j], alpha1, d_ref, rho, v)
        gap = 0.0
        for c in range(n):
            x = min(max(T[i, k, c] + v[c] * dt, lo[c]), hi[c])
            T[i, k + 1, c] = x
            gap += (x - q_goal[c]) ** 2
        gap = np.sqrt(gap)
        pos[i] = k + 1
        reached[i] = gap <= connect
        if stall > 0 and k + 1 >= window and not reached[i]:
            before = 0.0
            for c in range(n):
                before += (T[i, k + 1 - window, c] - q_goal[c]) ** 2
            if np.sqrt(before) - gap < stall:
                alive[i] = False


def _on_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether ``x`` lies on the straight segment ``a`` -> ``b`` (all ``(dim,)``, rad; ``tol`` rad)."""
    return bool(point_segment_distances(x[None], a, b)[0] <= tol)


def warm_up_kernels(checker=None) -> None:
    """Call the DS kernels once with the argument types :class:`DSRun` passes, so that numba compiles
    them (or loads them from its cache) before a solve is timed: a cold compile took 1-2 s of the
    first benchmark problem. With ``checker`` (the planner's), also the compiled DS loop
    (:func:`_ds_advance`, for no step) where its queries take it."""
    args = checker.compiled_query_args(1) if hasattr(checker, "compiled_query_args") else None
    if args is not None:
        n = len(args[-1])  # the reduced dimension
        T = np.zeros((1, 2, n))
        _ds_advance(*args, 0.0, T, np.zeros(1, dtype=np.int64), np.ones(1, dtype=bool), np.zeros(1, dtype=bool),
                    np.ones(1, dtype=np.int64), np.zeros(n), np.zeros(n), np.ones(n), 1.0, 1.0, 1.0, 0.0, 1.0, 0.01, 0.1,
                    0.05, 10, 0, np.empty(1), np.empty((1, n)))
    dim = 2
    T = np.zeros((1, 2, dim))
    one = np.zeros(1, dtype=np.int64)
    _ds_step(T, one.copy(), np.ones(1, dtype=bool), np.zeros(1, dtype=bool), one, np.ones(1, dtype=bool),
             np.ones(1), np.zeros((1, dim)), np.ones(dim), -np.ones(dim), np.ones(dim), 1.0, 1.0, 1.0, 0.0, 1.0,
             0.01, 0.1, 0.05, 10)
    modulated_velocity(np.zeros((1, dim)), np.ones(dim), 1.0, 1.0, np.ones(1), np.zeros((1, dim)), 1.0, 0.0)


class TreeExecutor:
    """The online loop of :class:`DSRRTstar` on its tree (Algorithm 1, lines 2-8, and Algorithm 3):
    scene updates, replanning (stored DS curves, the DS from the nodes nearest the goal, then tree
    expansion for ``replan_time``) and the commands. Made by the planner's solve; it shares the
    planner's tree, settings and checker."""

    def __init__(self, planner: DSRRTstar, plan=None):
        self.planner = planner
        self.tree = planner.tree
        self.checker = planner.checker
        self.space = planner.space
        self.q_goal = planner.q_goal
        self.plan = plan  # (node, DS curve) or None
        self._scene_version = self.checker.scene.version
        self._ds_run: DSRun | None = None  # an online DS integration that goes on at the next replanning
        self._cost, self._waited = np.inf, 0.0  # the plan followed (its length, rad) and s waited for it
        # the last plan followed, ahead of the robot: (K, dim) states and their tree nodes (-1: a DS
        # curve's state, or a node since dropped); the robot goes on along it while it is blocked
        self._held: tuple[np.ndarray, np.ndarray] | None = None
        # the held path's first segment, from the robot, as last checked: (from (dim,), to (dim,), a
        # lower bound of its learned clearance (m), lowered by the obstacles' motion at each update)
        self._segment: tuple[np.ndarray, np.ndarray, float] | None = None
        self._s_per_state = 2e-5  # s per state of an edge check, measured by _improve as it goes
        planner.snapshot_scene(self.checker.scene)

    @property
    def counters(self) -> dict:
        return self.planner.counters

    @property
    def settings(self):
        """The planner's settings, as they are now (a parameter set between steps applies at once)."""
        return self.planner.settings

    # -------------------------------------------------------------- scene changes
    def update(self, scene) -> dict:
        """Re-evaluate the tree under a changed ``scene`` (:meth:`_update`, with ``replan_time`` from now
        for the reconnection). Returns counts: nodes that changed state, edges marked unknown, cut,
        restored, reconnected."""
        return self._update(scene, None)

    def _update(self, scene, deadline: float | None) -> dict:
        """Re-evaluate the tree under a changed ``scene``: the nodes the motion can have invalidated in
        one batch (every node keeps a lower bound of its distance, like the edges); edges that may have
        become invalid are checked at once when cheap (``eager_rows``), else marked unknown and checked
        lazily when a plan's tree path uses them; edges at invalid nodes are cut, cut edges the
        motion may have freed re-checked (:meth:`_restore_cut_edges`) and the detached subtrees
        reconnected to the cheapest valid parents (batched, up to 3 rounds, until ``deadline``, a
        ``time.perf_counter`` time; default ``replan_time`` from now). The current plan is dropped
        (:meth:`step` re-checks its curve and tree path before searching anew). Returns counts:
        nodes that changed state, edges marked unknown, cut, restored, reconnected."""
        t0 = time.perf_counter()
        t, s, p = self.tree, self.settings, self.planner
        chk, d_safe = self.checker, self.checker.d_safe
        p.online = True  # from now on edges keep their clearances (HandPlanner.edge_bounds)
        shift = p.scene_shift(scene)
        chk.set_scene(scene)
        p.snapshot_scene(scene)
        was_free = t.d > d_safe
        # nodes: the same bound; only those that may have become invalid are queried (distances only:
        # the stored gradients only steer the variable step of later expansions)
        t.d[:] = t.d - s.lipschitz * shift
        risky_nodes = np.flatnonzero(~(t.d > d_safe))
        if len(risky_nodes):
            t.d[risky_nodes] = np.atleast_1d(chk.distances(t.q[risky_nodes]))
        free = t.d > d_safe
        child = np.flatnonzero(t.parent >= 0)
        ends = free[child] & free[t.parent[child]]
        t.edge_d[child] -= s.lipschitz * shift  # still a lower bound after the motion
        t.cut_ub[t.cut_parent >= 0] += s.lipschitz * shift  # and the cut edges' upper bounds rise
        if self._segment is not None:
            a, b, e = self._segment
            self._segment = a, b, e - s.lipschitz * shift
        risky = child[ends & (t.edge_d[child] <= d_safe)]
        if len(risky):
            A, B = t.q[t.parent[risky]], t.q[risky]
            if p.edge_rows(A, B) <= s.eager_rows:  # cheap enough: check them all now
                t.edge_d[risky] = p.edge_clearance(A, B)
            else:
                t.edge_d[risky] = np.nan  # unknown: checked lazily when a plan's tree path uses it
        cut = child[~ends | (t.edge_d[child] <= d_safe)]
        # the cut edge's clearance is at most its invalid end's distance, or its own (checked) one
        t.cut(cut, np.where(ends[np.searchsorted(child, cut)], t.edge_d[cut],
                            np.minimum(t.d[cut], t.d[t.parent[cut]])))
        t.recompute_costs()
        restored = self._restore_cut_edges(free)
        flipped = np.flatnonzero(was_free != free)
        # subtree roots to reconnect: the nodes whose edge was just cut, and the detached subtrees near
        # nodes that became free again (they may be reachable through them now)
        back = flipped[free[flipped]]
        detached = np.flatnonzero((t.parent < 0) & free)
        detached = detached[detached != t.root]
        if len(back) and len(detached):
            near = distance_matrix(t.q[detached], t.q[back]).min(axis=1)
            detached = detached[near <= s.reattach_radius]
        else:
            detached = detached[:0]
        # the reconnection's later rounds wait for a later update (step: the control step's deadline)
        with p.deadline(t0 + s.replan_time if deadline is None else deadline):
            rec = p._reconnect(np.unique(np.r_[cut, back, detached]))
        self.plan = None  # the curves of detached nodes stay: a restored edge makes them plans again
        info = dict(flipped=int(len(flipped)), unknown=int(len(risky)), cut=int(len(cut)), restored=restored,
                    reconnected=rec)
        for k, v in info.items():
            self.counters["update_" + k] = self.counters.get("update_" + k, 0) + v
        return info

    def _restore_cut_edges(self, free: np.ndarray) -> int:
        """Re-check the cut edges the obstacles' motion may have freed (their upper bound
        ``cut_ub`` rose above d_safe) whose parent is connected and free, cheapest parents first,
        up to ``eager_rows`` rows in all (a few passes: a restored subtree's own cut edges come
        next); the valid ones hang their subtrees back. Returns how many. Why: a moving obstacle
        that crosses an edge between two free nodes cuts it, and nothing else re-tried the edge once
        it had passed (only nodes that became free again were searched near), so each pass of a
        periodic obstacle took a part of the tree away."""
        t, p, d_safe = self.tree, self.planner, self.checker.d_safe
        rows_left, done = self.settings.eager_rows, 0
        for _ in range(3):
            cand = np.flatnonzero((t.parent < 0) & (t.cut_parent >= 0) & free & (t.cut_ub > d_safe))
            cand = cand[cand != t.root]
            par = t.cut_parent[cand]
            keep = np.isfinite(t.cost[par]) & free[par]
            cand, par = cand[keep], par[keep]
            if len(cand) == 0 or rows_left <= 0:
                break
            order = np.argsort(t.cost[par], kind="stable")
            cand, par = cand[order], par[order]
            rows = p.edge_counts(t.q[par], t.q[cand]) * self.checker.rows_per_state()
            n = max(1, int(np.searchsorted(np.cumsum(rows), rows_left, side="right")))
            cand, par = cand[:n], par[:n]
            rows_left -= int(rows[:n].sum())
            e = p.edge_clearance(t.q[par], t.q[cand])
            ok = e > d_safe
            t.cut_ub[cand[~ok]] = e[~ok]
            if not ok.any():
                break
            t.parent[cand[ok]], t.edge_d[cand[ok]], t.cut_parent[cand[ok]] = par[ok], e[ok], -1
            t.recompute_costs()
            done += int(ok.sum())
        return done

    # -------------------------------------------------------------- replanning
    def _find_plan(self, budget: float):
        """A (node, DS curve) pair whose tree path and curve are valid: the stored curves first (one
        batched check), then the DS from the robot and the connected nodes nearest the goal, then tree
        expansion until ``budget`` seconds have passed (at least one iteration). The DS integration
        gets :data:`_DS_SHARE` of the budget per call; one that needs more goes on at the next call
        (on dynamic16 every trajectory from the tree's nodes can run into the same moving obstacle, and
        an integration of 30 ms at every control step left no time to grow the tree past it)."""
        t0 = time.perf_counter()
        t, p, d_safe = self.tree, self.planner, self.checker.d_safe
        if not (t.d[t.root] > d_safe):
            return None
        curves = p.curves
        keys = [k for k in curves if np.isfinite(t.cost[k]) and t.d[k] > d_safe]
        total = {k: self._plan_cost(k, curves[k]) for k in keys}
        keys.sort(key=total.get)
        for c0 in range(0, len(keys), 4):  # cheapest first, 4 curves per batched check
            chunk = keys[c0 : c0 + 4]
            A = np.concatenate([np.concatenate([t.q[k][None], curves[k][:-1]]) for k in chunk])
            B = np.concatenate([curves[k] for k in chunk])
            ok = np.split(p.edges_valid(A, B), np.cumsum([len(curves[k]) for k in chunk])[:-1])
            for k, v in zip(chunk, ok):
                if not v.all():
                    del curves[k]
                elif np.isfinite(t.cost[k]) and p.confirm_path(k):
                    return k, curves[k]
        if self._ds_run is None:  # from the robot (the root) and the connected nodes nearest the goal
            conn = np.flatnonzero((t.d > d_safe) & np.isfinite(t.cost) & (np.arange(len(t)) != t.root))
            near = conn[np.argsort(np.linalg.norm(t.q[conn] - self.q_goal, axis=1))[: self.settings.replan_nodes]]
            near = np.r_[t.root, near]
            self._ds_run = DSRun(p, near, self.q_goal, p.ds_horizon(near, self.q_goal))
        hit = None
        with p.deadline(t0 + _DS_SHARE * budget):
            if self._ds_run.advance(p._stop, min_steps=1):  # it progresses at every call
                hit, self._ds_run = self._ds_run.finish(), None
        with p.deadline(t0 + budget):
            iterated = False
            while True:
                if hit is not None and p.confirm_path(hit[0]):
                    return hit
                if iterated and p._stop():  # at least one iteration, whatever the DS took
                    return None
                if len(t) >= p._node_budget:
                    self._make_room()
                hit, iterated = p.iterate(p._rng, self.q_goal, p.tol), True

    def _make_room(self) -> None:
        """Online, at the node budget: drop the subtrees cut off from the root (they are what the
        obstacles' motion left behind); where that frees less than a quarter of the budget, the budget
        doubles (the issue's rule: a budget never ends the search)."""
        t, p = self.tree, self.planner
        remap = t.keep(np.isfinite(t.cost))
        p.curves = {int(remap[k]): c for k, c in p.curves.items() if remap[k] >= 0}
        p._pending = remap[p._pending][remap[p._pending] >= 0]
        if self._held is not None:
            pts, ids = self._held
            self._held = pts, np.where(ids >= 0, remap[np.maximum(ids, 0)], -1)
        self._ds_run = None
        if len(t) > 0.75 * p._node_budget:
            p._node_budget *= 2
        self.counters["online_prunes"] = self.counters.get("online_prunes", 0) + 1

    def _plan_cost(self, node: int, curve: np.ndarray) -> float:
        """rad, the length of a plan: the tree path to ``node``, then ``curve``."""
        q = np.concatenate([self.tree.q[node][None], curve])
        return float(self.tree.cost[node] + np.linalg.norm(np.diff(q, axis=0), axis=1).sum())

    # -------------------------------------------------------------- execution (Algorithm 3)
    def step(self, q_actual, scene=None, dt: float = CONTROL_PERIOD_S) -> StepResult:
        """One control step (Algorithm 3) from the robot's state ``q_actual`` ``(dim,)`` (rad).

        ``scene`` (a :class:`Scene`, optional): the current obstacles; when it changed since the last
        call, the tree is updated first (:meth:`update`). ``dt`` (s): the control period (the
        Allegro's 200 Hz: 0.005). The robot follows the modulated DS when the best DS node is the root,
        else moves at up to ``online_speed`` towards the next node of the tree path; when it is within
        ``reroot_tol`` of that node, the node becomes the root.
        """
        t0 = time.perf_counter()
        t, s, p = self.tree, self.settings, self.planner
        dt = as_number(dt, "dt", positive=True)
        p.online = True
        x, single = self.space.check(q_actual, "q_actual")
        if not single:
            raise ValueError(f"q_actual must be one state of shape ({self.space.dim},)")
        x = x[0]
        t_end = t0 + s.replan_time  # the step's work: the update, the search and the shortcuts
        if scene is not None and (scene is not self.checker.scene or scene.version != self._scene_version):
            self._update(scene, t_end)
        self._scene_version = self.checker.scene.version
        replanned = self.plan is None
        if replanned and not (t.d[t.root] > self.checker.d_safe):
            self._root_to_robot(x, t_end)
        if replanned:
            self.plan = self._find_plan(t_end - time.perf_counter())
            if self.plan is not None:
                cost = self._plan_cost(*self.plan)
                if cost > _DETOUR * self._cost and self._waited < s.wait_time:  # wait for the obstacle to pass
                    self.plan, self._waited = None, self._waited + dt
                else:
                    self._cost, self._waited = cost, 0.0
                    self._shortcut(self.plan[0])
        if self.plan is not None and not self._robot_segment_valid(x):
            # the plan's first segment, from the robot, is blocked: plan again from the robot
            self.counters["robot_segment_blocked"] = self.counters.get("robot_segment_blocked", 0) + 1
            self.plan = None
            if self._root_to_robot(x, t_end):
                self.plan = self._find_plan(t_end - time.perf_counter())
            replanned = True
            if self.plan is not None:
                self._cost, self._waited = self._plan_cost(*self.plan), 0.0
        if self.plan is None:  # no feasible path: go on up to the obstacle, else evade (Algorithm 3 stays)
            out = self._approach(x, dt)
            if out is None:
                out = p.command(x, evasive_velocity(x[None], self.checker)[0], dt)  # up to the joints' velocity limits
            return StepResult(False, out[1], out[0], None, time.perf_counter() - t0, replanned)
        node, curve = self.plan
        idx = t.path_indices(node)
        if len(idx) == 1:  # the DS node is the root: follow the modulated DS from where the robot is
            d, g = self.checker.distances_and_gradients(x[None])
            # the DS the check integrated, at ds_speed up to the goal: the modulation is linear in the
            # nominal velocity, so the gain changes the flow's speed, not its path; the linear DS's
            # exponential tail (0.2 s from 0.4 to 0.05 rad at gain 10) was time the robot lost
            gain = max(s.ds_gain, _GOAL_STEP / dt)
            v = p.ds_velocity(x[None], np.atleast_1d(d), np.atleast_2d(g), self.q_goal, gain, s.online_speed)[0]
            path = np.concatenate([x[None], curve])
            self._held = curve, np.full(len(curve), -1)
        else:
            e = t.q[idx[1]] - x
            dist = float(np.linalg.norm(e))
            v = e / max(dist, 1e-12) * min(s.online_speed, dist / dt)
            path = np.concatenate([x[None], t.q[idx[1:]], curve])
            self._held = path[1:], np.r_[idx[1:], np.full(len(curve), -1)]
            if dist <= s.reroot_tol:
                t.reroot(idx[1])
                self._shortcut(node)
        v, w = p.command(x, v, dt)
        if len(idx) == 1:
            self._root_follows(w)
        if s.shortcut_time > 0:
            self._improve(min(time.perf_counter() + s.shortcut_time, t_end))
        return StepResult(True, w, v, path, time.perf_counter() - t0, replanned)

    def _improve(self, t_end: float) -> None:
        """Shorten the plan until ``t_end`` (s, ``time.perf_counter``): random shortcuts, as OMPL's
        ``PathSimplifier::shortcutPath`` takes them, made tree rewirings.

        Each round draws :data:`_SHORTCUT_TRIES` pairs of points ``a`` before ``b`` along the plan by arc
        length (``a`` on its tree path, ``b`` on the tree path or a state of its DS curve before the
        goal), checks their straight edges in one batch and takes the valid one that saves the most:
        a point inside a tree edge becomes a node splitting it (both halves keep the edge's clearance,
        a lower bound of theirs), ``b`` (or the node after it) hangs from ``a`` (an ancestor: the
        costs below it only fall), and a curve state becomes a node whose curve is the rest of the DS
        curve (the DS is autonomous: from that state it is the same curve). Why: the first solution's
        tree path wanders (dynamic16 train: 8.6-10.9 rad plans where OMPL's simplifier finds 4.9-5.8),
        and online the robot follows it at ``online_speed``; a moving obstacle leaves no time for more
        iterations, but a few ms per control step of shortcuts shorten the plan ahead of the robot."""
        t, p, chk = self.tree, self.planner, self.checker
        d_safe, rng = chk.d_safe, p._rng
        while self.plan is not None and time.perf_counter() < t_end:
            node, curve = self.plan
            idx = np.asarray(t.path_indices(node), dtype=np.int64)
            if idx[0] != t.root or len(curve) < 2:
                return
            n = len(idx)
            P = np.concatenate([t.q[idx], curve])
            arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
            sa = rng.uniform(0.0, arc[n - 1], _SHORTCUT_TRIES)
            sb = rng.uniform(sa, arc[-2])
            ia, qa, fa = self._plan_point(P, arc, n, sa)
            ib, qb, fb = self._plan_point(P, arc, n, sb)
            on_curve = (ib >= n) | ((ib == n - 1) & (fb > 0))  # segment n - 1: the plan's node -> the curve
            ib = np.where(on_curve, np.searchsorted(arc, sb).clip(n, len(P) - 2), ib)  # there: its states only
            qb = np.where(on_curve[:, None], P[ib], qb)
            fb = np.where(on_curve, 0.0, fb)
            sb = np.where(on_curve, arc[ib], sb)
            saving = sb - sa - np.linalg.norm(qb - qa, axis=1)
            # a point inside a tree edge splits it: only a known-valid edge (online: its clearance)
            e_ab = np.where(fa > 0, t.edge_d[idx[np.minimum(ia + 1, n - 1)]], np.inf)
            e_bb = np.where((ib < n - 1) & (fb > 0), t.edge_d[idx[np.minimum(ib + 1, n - 1)]], np.inf)
            ok = (saving > _SHORTCUT_MIN) & (e_ab > d_safe) & (e_bb > d_safe)
            if not ok.any():
                continue
            # as many as the time left pays for, at the cost per checked state measured so far
            cand = np.flatnonzero(ok)
            states = p.edge_counts(qa[cand], qb[cand])
            left = t_end - time.perf_counter()
            one = states * self._s_per_state <= left
            if not one.any():
                return
            cand, states = cand[one], states[one]
            fits = np.cumsum(states) * self._s_per_state <= left
            cand, states = cand[fits], states[fits]
            t1 = time.perf_counter()
            e = p.edge_bounds(qa[cand], qb[cand])
            self._s_per_state = 0.5 * self._s_per_state + 0.5 * (time.perf_counter() - t1) / states.sum()
            self.counters["shortcut_tries"] = self.counters.get("shortcut_tries", 0) + len(cand)
            good = cand[e > d_safe]
            if len(good) == 0:
                continue
            k = good[np.argmax(saving[good])]
            self._apply_shortcut(idx, curve, int(ia[k]), qa[k], float(fa[k]), int(ib[k]), qb[k], float(fb[k]),
                                 float(e[cand == k][0]))

    @staticmethod
    def _plan_point(P: np.ndarray, arc: np.ndarray, n: int, s: np.ndarray):
        """The points at arc lengths ``s`` ``(K,)`` (rad) along the plan's states ``P``: their segments
        ``i`` (the point lies on ``P[i] -> P[i + 1]``), states ``(K, dim)`` and fractions of the segment
        (0: the segment's first state). ``n``: the tree path's states (the first ``n`` of ``P``)."""
        i = (np.searchsorted(arc, s, side="right") - 1).clip(0, len(P) - 2)
        L = arc[i + 1] - arc[i]
        f = np.where(L > 0, (s - arc[i]) / np.where(L > 0, L, 1.0), 0.0).clip(0.0, 1.0)
        f = np.where(f < 1e-6, 0.0, f)
        i = np.where(f > 1.0 - 1e-6, np.minimum(i + 1, len(P) - 1), i)  # at the segment's end: its last state
        f = np.where(f > 1.0 - 1e-6, 0.0, f)
        q = P[i] + f[:, None] * (P[np.minimum(i + 1, len(P) - 1)] - P[i])
        return i, q, f

    def _apply_shortcut(self, idx, curve, ia, qa, fa, ib, qb, fb, e_new) -> None:
        """Make the valid straight edge ``qa -> qb`` (clearance ``e_new`` m) part of the plan (see
        :meth:`_improve`): ``ia``/``ib`` the plan segments the points lie on at fractions ``fa``/``fb``
        (0: the state ``P[i]`` itself; ``ib >= len(idx)``: a state of the curve)."""
        t, p, n = self.tree, self.planner, len(idx)
        new_q = [qa] if fa > 0 else []
        new_q += [qb] if (ib >= n or fb > 0) else []
        if new_q:
            d, g = self.checker.distances_and_gradients(np.asarray(new_q))
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            if not np.all(d > self.checker.d_safe):
                return
        def node(k: int, q: np.ndarray, parent: int, edge_d: float) -> int:  # k: its row of (d, g)
            return int(t.add(q[None], np.array([parent]), np.array([np.inf]), d[k : k + 1], g[k : k + 1],
                             np.array([edge_d]))[0])

        if fa > 0:  # a splits the edge idx[ia] -> idx[ia + 1]
            a = node(0, qa, idx[ia], t.edge_d[idx[ia + 1]])
            t.parent[idx[ia + 1]] = a
        else:
            a = int(idx[ia])
        r = int(fa > 0)
        if ib >= n:  # a state of the curve: a node whose curve is the rest of it
            b = node(r, qb, a, e_new)
            p.curves[b] = curve[ib - n + 1 :]
            self.plan = b, p.curves[b]
        elif fb > 0:  # b splits the edge idx[ib] -> idx[ib + 1]
            b = node(r, qb, a, e_new)
            t.parent[idx[ib + 1]] = b
        else:
            t.parent[idx[ib]], t.edge_d[idx[ib]] = a, e_new
        t.recompute_costs()
        self._cost = self._plan_cost(*self.plan)
        self.counters["shortcuts"] = self.counters.get("shortcuts", 0) + 1

    def _shortcut(self, node: int) -> None:
        """Hang the farthest node of the tree path to ``node`` that the root sees straight (a valid
        edge; one batched check of up to :data:`_SHORTCUT_NODES` of the path's nodes within
        :data:`_SHORTCUT_REACH` rad, farthest along first) from the root: the robot skips the nodes
        between. Run when a plan is taken and at every re-rooting, so the plan is shortened greedily as
        the robot goes. An RRT* tree's path in 16-D is long: on dynamic16 (test) the robot 1.4 rad from
        the goal took a 6.8 rad plan around a moving sphere and followed it node by node past the
        run's 400 steps."""
        t, d_safe = self.tree, self.checker.d_safe
        idx = np.asarray(t.path_indices(node)[2:], dtype=np.int64)[::-1]  # the root's child needs none
        if len(idx) == 0:
            return
        idx = idx[np.linalg.norm(t.q[idx] - t.q[t.root], axis=1) <= _SHORTCUT_REACH][:_SHORTCUT_NODES]
        if len(idx) == 0:
            return
        e = self.planner.edge_bounds(np.repeat(t.q[[t.root]], len(idx), axis=0), t.q[idx])
        ok = np.flatnonzero(e > d_safe)
        if len(ok):
            t.parent[idx[ok[0]]], t.edge_d[idx[ok[0]]] = t.root, e[ok[0]]
            t.recompute_costs()
            self.counters["shortcuts"] = self.counters.get("shortcuts", 0) + 1

    def _robot_segment_valid(self, x: np.ndarray) -> bool:
        """Whether the plan's first segment, from the robot ``x`` ``(dim,)`` to the plan's next state,
        is valid. The tree edge it lies on is checked, but the robot leaves the edge: it stops within
        ``reroot_tol`` of a node and heads for the next one, a shortcut re-hangs the next node from the
        root, the safety filter bends its command. So the segment itself is checked (one edge, learned,
        as every tree edge), and the check holds while the robot goes along it and the obstacles'
        motion (``lipschitz`` × their displacement) leaves its clearance above d_safe. Why: on dynamic16
        4 of 844 held paths failed their exact check, each on this segment, 6.7-13.5 mm inside an
        obstacle on the learned model too."""
        t, d_safe = self.tree, self.checker.d_safe
        node, curve = self.plan
        idx = t.path_indices(node)
        if len(idx) > 1:
            target = t.q[idx[1]]
            if t.edge_d[idx[1]] > d_safe and _on_segment(x, t.q[t.root], target):
                return True  # on the tree edge itself
        elif len(curve):
            target = curve[0]
        else:
            return True  # at the goal
        seg = self._segment
        if seg is not None and seg[2] > d_safe and np.array_equal(seg[1], target) and _on_segment(x, seg[0], target):
            return True
        e = float(self.planner.edge_clearance(x[None], target[None])[0])
        self._segment = x.copy(), target.copy(), e
        return e > d_safe

    def _root_to_robot(self, x: np.ndarray, t_end: float) -> bool:
        """Plans start at the robot: the root moves to ``x``, its edges become unknown (checked when a
        plan uses them), and the detached subtrees nearest it are reattached
        (:meth:`~.rrtstar.VariableStepRRTstar._reconnect`, until ``t_end``). Used where the root's state
        is in collision while the robot, on its way to the next node, is not (a moving obstacle took
        the state it left; then no plan can start there), and where the plan's first segment from the
        robot is blocked (:meth:`_robot_segment_valid`). Returns False, changing nothing, where the
        robot's own state is not valid."""
        t, d_safe = self.tree, self.checker.d_safe
        d = float(np.atleast_1d(self.checker.distances(x[None]))[0])
        if not d > d_safe:
            return False
        t.q[t.root], t.d[t.root] = x, d
        t.edge_d[t.parent == t.root] = np.nan  # not -inf (_root_follows): this step's update is done, a plan comes next
        detached = np.flatnonzero((t.parent < 0) & (t.d > d_safe) & (np.arange(len(t)) != t.root))
        near = detached[np.argsort(np.linalg.norm(t.q[detached] - x, axis=1))[: self.settings.replan_nodes]]
        with self.planner.deadline(t_end):
            self.planner._reconnect(near)
        self.counters["root_moves"] = self.counters.get("root_moves", 0) + 1
        return True

    def _approach(self, x: np.ndarray, dt: float):
        """``(velocity, next state)`` along the last plan while no path is known, or None (hold).

        A moving obstacle that blocks the plan for part of its period blocks every plan part of the
        time: waiting where the plan was lost, the robot never gets past it (dynamic16: a sphere
        oscillating 2 cm across the path). So it goes on along the plan, at ``online_speed``, as far as
        the plan's states ``approach`` rad ahead (every :data:`_APPROACH_RES` rad, one batched query)
        keep :data:`_APPROACH_BAND` above d_safe, holds there, and passes the obstacle when it has
        moved away; where an obstacle near the hand approaches (the evasive command with that band
        is not zero) it evades instead (None). Tree nodes it passes become the root
        (:meth:`Tree.reroot`), as when it follows a plan; between DS states the root moves with it."""
        s, t, p, chk = self.settings, self.tree, self.planner, self.checker
        if self._held is None or s.approach <= 0:
            return None
        if np.any(evasive_velocity(x[None], chk, band=_APPROACH_BAND)[0]):
            return None
        pts, ids = self._held
        P = np.concatenate([x[None], pts])
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
        ahead = min(arc[-1], s.approach)  # the plan's first `approach` rad, every _APPROACH_RES rad
        S = densify(np.concatenate([P[arc < ahead], follow_path(x, P, ahead)[None]]), _APPROACH_RES)
        a = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(S, axis=0), axis=1))]  # their arc lengths
        bad = np.flatnonzero(~(np.atleast_1d(chk.distances(S)) > chk.d_safe + _APPROACH_BAND))
        reach = a[-1] if len(bad) == 0 else a[bad[0] - 1] if bad[0] > 0 else 0.0
        if reach <= 1e-9:  # at the obstacle: hold there (the evasive command's band would pull it back)
            return np.zeros_like(x), x.copy()
        target = follow_path(x, P, min(s.online_speed * dt, reach))
        v, w = p.command(x, (target - x) / dt, dt)
        # the states passed: the last tree node among them becomes the root
        passed = np.flatnonzero(arc[1:] <= np.linalg.norm(w - x) + s.reroot_tol)
        nodes = ids[passed]
        nodes = nodes[(nodes >= 0) & (t.d[np.maximum(nodes, 0)] > chk.d_safe)]
        if len(nodes):
            t.reroot(int(nodes[-1]))
        pts, ids = pts[len(passed):], ids[len(passed):]
        self._held = (pts, ids) if len(pts) else None
        if not len(ids) or ids[0] < 0:  # heading for a DS state
            self._root_follows(w)
        return v, w

    def _root_follows(self, w: np.ndarray) -> None:
        """Along a DS curve the root moves with the robot to ``w`` ``(dim,)``; its edges are
        re-checked at the next update."""
        t = self.tree
        t.q[t.root] = w
        t.edge_d[t.parent == t.root] = -np.inf
