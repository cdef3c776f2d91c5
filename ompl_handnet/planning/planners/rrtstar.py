"""Batched RRT* over the learned distances: the variable-step RRT* and P-RRT* baselines, and the tree
growth DS-guided RRT* (:mod:`~ompl_handnet.planning.planners.dsrrtstar`) builds on.

Each iteration draws a batch of samples (goal-biased), extends the nearest tree nodes by the
variable step of the paper's Eq. (rrt::step) — the full step ``dq_u`` when the sample direction
increases the distance, otherwise the step at which the first-order distance model keeps
``alpha2 * d + dq * n·∇d > d_safe``, bounded to ``[dq_l, dq_u]`` — chooses RRT*-style the cheapest
collision-free parent among the near nodes, and rewires. Distances and gradients of all candidate
nodes and edges are batched model queries. A subclass decides what a solution is
(:meth:`VariableStepRRTstar.solution_check`): here a tree node within the goal tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import HandPlanner
from .settings import PlannerSettings, param
from .tree import Tree, distance_matrix

__all__ = ["VariableStepRRTstar", "VariableStepRRTstarSettings", "PRRTstar", "PRRTstarSettings", "TreeSettings"]


LAZY_POINTS_HELP = ("static solves without a goal tree: a new tree edge is screened at this many evenly spaced "
                    "states and checked in full only when a solution's tree path uses it (confirm_path; invalid "
                    "edges are cut there and their subtrees reattached); 0: every edge in full at once")

ESCAPE_EDGES_HELP = ("static solves without a goal tree, from a start the model refuses (admitted on the exact "
                     "geometry): the tree grows from up to this many edges out of the region decided exactly, each "
                     "checked in full and ending where the model accepts the state, never from the start itself "
                     "(none found: from the start); 0: from the start")


@dataclass(frozen=True, kw_only=True)
class TreeSettings(PlannerSettings):
    """What every batched RRT* here shares (the paper's values where it gives them)."""

    dq_u: float = param(0.5, "rad, the largest (and P-RRT*'s fixed) extension step", low=0.0, open_low=True)
    i_max: int = param(1000, "tree nodes, the paper's budget; a solve that reaches it without a solution goes on "
                       "with the budget doubled, so only the termination condition ends a solve", low=1)
    batch: int = param(8, "samples per iteration (one batched query extends them all; duplicates dropped)", low=0)
    goal_bias: float = param(0.1, "probability that a sample is the goal", low=0.0, high=1.0)
    rewire_radius: float = param(1.0, "rad, near-node radius for choose-parent, rewiring and the goal tree's joins",
                                 low=0.0, open_low=True)
    max_parents: int = param(24, "candidate parents checked (cheapest first) before a new node is dropped", low=1)
    bidirectional_dim: int = param(0, "problems of at most this many dimensions also grow a tree from the goal (the "
                                   "same batched growth, biased towards the start) and join new nodes of either tree "
                                   "to the other's nearest ones; on a join the goal tree is grafted onto the start "
                                   "tree (0: never)", low=0)
    connect_edges: int = param(8, "most joining edges (shortest first, each at most rewire_radius) checked per "
                               "iteration to the goal tree (bidirectional_dim)", low=1)
    lazy_points: int = param(0, LAZY_POINTS_HELP, low=0)
    escape_edges: int = param(0, ESCAPE_EDGES_HELP, low=0)


@dataclass(frozen=True, kw_only=True)
class VariableStepRRTstarSettings(TreeSettings):
    """VariableStepRRTstar's parameters.

    8 samples per iteration (DSRRTstar: by dimension): without the DS check, 64 fill the 1,000-node
    budget with nodes along the C-obstacle's boundary before the tree gets around it (2-D, 20 runs:
    0 solved)."""

    alpha2: float = param(0.5, "the step coefficient of Eq. (rrt::step)", low=0.0)
    dq_l: float = param(0.1, "rad, the smallest extension step", low=0.0, open_low=True)


@dataclass(frozen=True, kw_only=True)
class PRRTstarSettings(TreeSettings):
    """PRRTstar's parameters: fixed steps of ``dq_u`` and randomized gradient descent of the samples."""

    rgd_steps: int = param(3, "randomized gradient descent steps per sample", low=0)
    rgd_step: float = param(0.05, "rad per descent step", low=0.0)
    d_star: float = param(0.02, "m, the repulsive potential acts below this distance", low=0.0)


def nearest_pairs(A: np.ndarray, B: np.ndarray, radius: float, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The edges worth checking to join two node sets: each state of ``A`` ``(n, dim)`` paired with
    its nearest of ``B`` ``(m, dim)``; of the pairs at most ``radius`` apart the ``k`` shortest.
    Returns ``(rows of A, rows of B, lengths)``, shortest first."""
    D = distance_matrix(A, B)
    near = D.argmin(axis=1)
    gap = D[np.arange(len(A)), near]
    i = np.flatnonzero(gap <= radius)
    i = i[np.argsort(gap[i], kind="stable")][:k]
    return i, near[i], gap[i]


class VariableStepRRTstar(HandPlanner):
    """RRT* with only the paper's variable step (a baseline): a solution is a tree node within the goal
    tolerance (goal-biased samples are reached exactly when the step allows). Parameters:
    :class:`VariableStepRRTstarSettings`."""

    Settings = VariableStepRRTstarSettings
    #: (largest dimension, batch) for ``batch=0``: see DSRRTstarSettings
    AUTO_BATCH = ((8, 16), (np.inf, 64))

    def clear(self):
        super().clear()
        self.tree = None
        self.goal_tree = None
        self.hit = None

    tree: Tree | None = None
    hit: tuple | None = None  #: the last solve's solution as (tree node, curve to the goal), or None

    @property
    def nodes(self) -> np.ndarray | None:
        """``(n, dim)`` the tree's configurations (None before a solve)."""
        return None if self.tree is None else self.tree.q

    # -------------------------------------------------------------- tree growth
    def _init_tree(self, q0: np.ndarray) -> None:
        self.tree = self._rooted_tree(q0)
        self._pending = np.zeros(0, dtype=np.int64)  # nodes not yet checked for a solution

    def _rooted_tree(self, q: np.ndarray) -> Tree:
        """A tree of one node, ``q`` ``(dim,)``, with its learned distance and gradient."""
        d, g = self.checker.distances_and_gradients(q[None])
        t = Tree(len(q))
        t.reset(q, float(np.asarray(d, dtype=float).reshape(-1)[0]), np.asarray(g, dtype=float).reshape(-1))
        return t

    def _admit_root(self, t: Tree) -> bool:
        """Whether the planner's validity (:meth:`admit`) takes ``t``'s root; its distance raised as
        ``admit`` raises it."""
        ok, d = self.admit(t.q[[t.root]], t.d[[t.root]])
        if ok[0]:
            t.d[t.root] = d[0]
        return bool(ok[0])

    def _step_bounds(self) -> tuple[float, float, float]:
        """``(alpha2, dq_l, dq_u)`` of the variable step."""
        s = self.settings
        return s.alpha2, s.dq_l, s.dq_u

    def _variable_step(self, near: np.ndarray, direction: np.ndarray, gap: np.ndarray) -> np.ndarray:
        alpha2, dq_l, dq_u = self._step_bounds()
        t = self.tree
        slope = np.einsum("bi,bi->b", direction, t.grad[near])
        with np.errstate(divide="ignore", invalid="ignore"):
            allowed = (alpha2 * t.d[near] - self.checker.d_safe) / (-slope)
        step = np.where(slope >= 0, dq_u, np.clip(allowed, dq_l, dq_u))
        return np.minimum(step, gap)

    def _sample(self, rng, q_goal: np.ndarray) -> np.ndarray:
        """A batch of samples: uniform in the joint limits, each the goal with probability goal_bias."""
        lo, hi = self.space.lower, self.space.upper
        S = rng.uniform(lo, hi, size=(self._batch, len(lo)))
        S[rng.random(self._batch) < self.settings.goal_bias] = q_goal
        return S

    def iterate(self, rng, q_goal: np.ndarray, tol: float):
        """One iteration: sample, extend by the variable step, insert, solution check; with a goal tree
        (``bidirectional_dim``, a static solve) the new nodes are joined to it, then it grows the same
        way and its new nodes are joined to this tree. Returns ``(node, curve)`` on success (the path:
        tree path to ``node``, then ``curve``), else None."""
        new_idx = self._extend(rng, q_goal)
        hit = self.solution_check(new_idx, q_goal, tol, rng) if len(new_idx) else None
        gt = self.goal_tree
        if hit is None and gt is not None:
            hit = self._join(new_idx, from_goal=False)
            if hit is None:
                self.tree, start_tree = gt, self.tree  # the same growth on the goal tree, towards the start
                try:
                    new_g = self._extend(rng, start_tree.q[start_tree.root])
                finally:
                    self.tree = start_tree
                self.counters["goal_tree_nodes"] = len(gt)
                hit = self._join(new_g, from_goal=True)
        self.counters["nodes"] = len(self.tree)
        return hit

    def _extend(self, rng, q_target: np.ndarray) -> np.ndarray:
        """Grow :attr:`tree` by one batch of samples (biased towards ``q_target``): extend the nearest
        nodes by the variable step, insert with choose-parent and rewiring. Returns the new nodes."""
        t = self.tree
        none = np.zeros(0, dtype=np.int64)
        S = np.unique(self._sample(rng, q_target), axis=0)  # goal samples would extend one node many times
        free = np.flatnonzero((t.d > self.checker.d_safe) & np.isfinite(t.cost))
        if len(free) == 0:
            return none
        dist = distance_matrix(S, t.q[free])
        near = free[dist.argmin(axis=1)]
        vec = S - t.q[near]
        gap = np.linalg.norm(vec, axis=1)
        keep = gap > 1e-9
        near, vec, gap = near[keep], vec[keep], gap[keep]
        if len(near) == 0:
            return none
        direction = vec / gap[:, None]
        step = self._variable_step(near, direction, gap)
        Qn = t.q[near] + step[:, None] * direction
        dn, gn = self.checker.distances_and_gradients(Qn)
        dn, gn = np.atleast_1d(dn), np.atleast_2d(gn)
        ok, dn = self.admit(Qn, dn)
        new_idx = self._insert(Qn[ok], dn[ok], gn[ok], near[ok])
        self.counters["iterations"] = self.counters.get("iterations", 0) + 1
        return np.asarray(new_idx, dtype=np.int64)

    # -------------------------------------------------------------- the goal tree
    goal_tree: Tree | None = None  #: the static solve's tree from the goal (``bidirectional_dim``), None otherwise

    def _join(self, new_idx: np.ndarray, from_goal: bool):
        """Join new nodes ``new_idx`` of one tree (the goal tree when ``from_goal``) to the other's
        nearest free, connected nodes: the ``connect_edges`` shortest pairs within ``rewire_radius``,
        one batched edge check; the valid edge of the cheapest start-to-goal path wins and the goal
        tree is grafted onto the start tree there (:meth:`_graft`). Returns the hit ``(goal node,
        goal)`` or None."""
        s, d_safe = self.settings, self.checker.d_safe
        a_tree, b_tree = (self.goal_tree, self.tree) if from_goal else (self.tree, self.goal_tree)
        cand = np.flatnonzero((b_tree.d > d_safe) & np.isfinite(b_tree.cost))  # new nodes are free: admitted
        if len(new_idx) == 0 or len(cand) == 0:
            return None
        i, j, gap = nearest_pairs(a_tree.q[new_idx], b_tree.q[cand], s.rewire_radius, s.connect_edges)
        if len(i) == 0:
            return None
        ia, ib = new_idx[i], cand[j]
        e = self.edge_bounds(a_tree.q[ia], b_tree.q[ib])
        self.counters["join_edges"] = self.counters.get("join_edges", 0) + len(i)
        good = np.flatnonzero(e > d_safe)
        if len(good) == 0:
            return None
        total = a_tree.cost[ia[good]] + gap[good] + b_tree.cost[ib[good]]
        k = good[np.argmin(total)]
        a, b = (ib[k], ia[k]) if from_goal else (ia[k], ib[k])  # (start-tree node, goal-tree node)
        goal_node = self._graft(int(a), int(b), float(e[k]))
        self.counters["joins"] = self.counters.get("joins", 0) + 1
        return goal_node, self.tree.q[goal_node][None].copy()

    def _graft(self, a: int, b: int, edge_d: float) -> int:
        """Hang the goal tree from start-tree node ``a`` by its node ``b`` (the edge's clearance
        ``edge_d``): ``b`` becomes the goal tree's root (the edges on its path to the goal reverse),
        every goal-tree node joins the start tree, costs from the start. Returns the goal's node in
        the start tree; the goal tree is gone."""
        g, t = self.goal_tree, self.tree
        off = len(t)
        t.add(g.q, np.where(g.parent >= 0, g.parent + off, -1), np.full(len(g), np.inf), g.d, g.grad, g.edge_d)
        t.hang(off + b, a, edge_d)
        t.recompute_costs()
        self.goal_tree = None
        return off + g.root

    def _parent_plans(self, Qn: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per new state, its candidate parents (connected, collision-free, within ``rewire_radius``,
        cheapest first, at most ``max_parents``; the nearest node always among them): ``(cand (b, m),
        ND (b, n))``, ``cand[k]`` the candidates in cost order padded with -1, ``ND`` the distances
        (rad) to every node."""
        t, s = self.tree, self.settings
        free = (t.d > self.checker.d_safe) & np.isfinite(t.cost)
        ND = distance_matrix(Qn, t.q)  # (b, n): one matrix, not a row per state
        score = np.where((ND <= s.rewire_radius) & free[None], t.cost[None] + ND, np.inf)
        rows = np.arange(len(Qn))
        score[rows, near] = t.cost[near] + ND[rows, near]
        m, n = s.max_parents, score.shape[1]
        if m < n:  # the max_parents cheapest (unordered), then ordered
            best = np.argpartition(score, m - 1, axis=1)[:, :m]
        else:
            best = np.broadcast_to(np.arange(n), score.shape)
        sc = np.take_along_axis(score, best, axis=1)
        order = np.argsort(sc, axis=1, kind="stable")
        best, sc = np.take_along_axis(best, order, axis=1), np.take_along_axis(sc, order, axis=1)
        return np.where(np.isfinite(sc), best, -1), ND

    def _choose_parents(self, Qn: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(parent, edge clearance)`` per new state (parent -1: none valid) from its candidates
        ``cand`` ``(b, m)`` (:meth:`_parent_plans`), the candidate edges of all new states checked
        together in rounds of 1, 2, 6, 18, ... candidates (the cheapest parent is valid for 95-99 % of
        new states): one batched check for all still open states per round. The parent is the first
        valid candidate in cost order, whatever the rounds."""
        d_safe, m = self.checker.d_safe, cand.shape[1]
        parent = np.full(len(Qn), -1)
        pclear = np.zeros(len(Qn))
        bounds = [0, 1]
        while bounds[-1] < m:
            bounds.append(min(m, 3 * bounds[-1]))
        for s0, s1 in zip(bounds[:-1], bounds[1:]):
            open_ = np.flatnonzero((parent < 0) & (cand[:, s0] >= 0))
            if not len(open_) or (s0 and self._stop()):  # out of time: the states without a parent yet are dropped
                break
            C = cand[open_, s0:s1]
            rk, ck = np.nonzero(C >= 0)  # row-major: each state's candidates in cost order
            e = np.full(C.shape, -np.inf)  # the padding stays -inf: never valid
            e[rk, ck] = self._tree_edges(self.tree.q[C[rk, ck]], Qn[open_[rk]])
            v = ~(e <= d_safe)  # NaN: screened, not yet checked in full (lazy_points)
            hit = v.any(axis=1)
            first = np.argmax(v, axis=1)[hit]
            parent[open_[hit]] = C[hit, first]
            pclear[open_[hit]] = e[hit, first]
        return parent, pclear

    def _insert(self, Qn: np.ndarray, dn: np.ndarray, gn: np.ndarray, near: np.ndarray) -> list[int]:
        """Add new states with RRT*'s choose-parent and rewiring; returns the indices of those added."""
        t = self.tree
        cand, ND = self._parent_plans(Qn, near)
        parent, pclear = self._choose_parents(Qn, cand)
        ok = np.flatnonzero(parent >= 0)
        if len(ok) == 0:
            return []
        par = parent[ok]
        cost = t.cost[par] + ND[ok, par]
        new_idx = t.add(Qn[ok], par, cost, dn[ok], gn[ok], pclear[ok])
        # rewiring: a new node's other candidates that a path through it makes cheaper, in cost order
        C = cand[ok]
        Cj = np.maximum(C, 0)
        dij = np.take_along_axis(ND[ok], Cj, axis=1)
        r, c = np.nonzero((C >= 0) & (C != par[:, None]) & (t.cost[new_idx][:, None] + dij < t.cost[Cj]))
        if len(r) and not self._stop():
            self._rewire(new_idx[r], C[r, c], dij[r, c])
        return new_idx.tolist()

    def _rewire(self, I: np.ndarray, J: np.ndarray, D: np.ndarray) -> None:
        """Rewire node ``J[k]`` to new node ``I[k]`` (``D[k] = |q_i - q_j|``, rad) where the path through
        it is cheaper: one batched check of every rewiring edge, then the valid ones in order (each
        rewiring changes costs the next ones compare); never makes a node its own ancestor."""
        t, d_safe = self.tree, self.checker.d_safe
        e = self._tree_edges(t.q[I], t.q[J])
        for k in np.flatnonzero(~(e <= d_safe)):  # NaN: screened, not yet checked in full (lazy_points)
            i, j, dij = int(I[k]), int(J[k]), float(D[k])
            if t.cost[i] + dij >= t.cost[j] or t.is_ancestor(j, i):
                continue
            delta = t.cost[i] + dij - t.cost[j]
            t.parent[j], t.edge_d[j] = i, e[k]
            t.propagate(j, delta)
            self.counters["rewires"] = self.counters.get("rewires", 0) + 1

    def _tree_edges(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """What new tree edges A[i] -> B[i] store ``(M,)`` (m): :meth:`edge_bounds`, except in a static
        solve with ``lazy_points`` and no goal tree, where an edge of more checked states than that is
        only screened (:meth:`screen_edges`): NaN where it passed (unknown: :meth:`confirm_path` checks
        it in full when a solution uses it), ``d_safe`` where not. In 16-D most new edges are valid
        and a solution's tree path holds a few dozen of the tree's hundreds, so the full checks of the
        rest are never needed."""
        k = self.settings.lazy_points
        if self.online or k == 0 or self.goal_tree is not None or len(A) == 0:
            return self.edge_bounds(A, B)
        out = np.empty(len(A))
        short = self.space.segment_count(A, B) <= k + 1  # checked in full for the screening's price
        if short.any():
            out[short] = self.edge_bounds(A[short], B[short])
        if not short.all():
            screened = self.screen_edges(A[~short], B[~short], k)
            out[~short] = np.where(screened > self.checker.d_safe, np.nan, self.checker.d_safe)
        self.counters["edges_screened"] = self.counters.get("edges_screened", 0) + int((~short).sum())
        return out

    def confirm_path(self, k: int) -> bool:
        """Check the unknown edges (NaN: screened, or since a scene change) on the tree path to node
        ``k`` in full, in one batch. Invalid ones are cut and their subtrees reattached where possible
        (:meth:`_reconnect`): then False."""
        t = self.tree
        idx = np.array(t.path_indices(k)[1:], dtype=np.int64)
        todo = idx[np.isnan(t.edge_d[idx])]
        if len(todo) == 0:
            return True
        t.edge_d[todo] = self.edge_bounds(t.q[t.parent[todo]], t.q[todo])
        bad = todo[t.edge_d[todo] <= self.checker.d_safe]
        self.counters["edges_confirmed"] = self.counters.get("edges_confirmed", 0) + len(todo)
        if len(bad) == 0:
            return True
        self.counters["edges_refuted"] = self.counters.get("edges_refuted", 0) + len(bad)
        t.cut(bad, t.edge_d[bad])
        t.recompute_costs()
        self._reconnect(bad)
        return False

    def _confirmed(self, hit) -> bool:
        """Whether a solution ``(node, curve)``'s tree path is valid in full (:meth:`confirm_path`);
        where an edge was not, the node's path after the reattachment is tried again, until it is
        valid, cut off, or the termination condition holds."""
        node = int(hit[0])
        while not self.confirm_path(node):
            if not np.isfinite(self.tree.cost[node]) or self._stop():
                return False
        return True

    @property
    def _reattach_radius(self) -> float:
        """rad, how far from a connected node :meth:`_reconnect` reattaches a cut-off subtree."""
        return self.settings.rewire_radius

    def _reconnect(self, roots: np.ndarray, rounds: int = 3) -> int:
        """Attach the detached subtrees whose roots are ``roots`` (free nodes without a parent) to
        connected, free parents (the first valid of the 8 cheapest within :attr:`_reattach_radius`);
        one batched edge check per round; rounds after the first stop when :attr:`_stop` holds
        (online: the update's budget). Returns how many were attached. Online, subtrees that stay
        detached are retried when a later update changes their state, and dropped when the tree
        reaches its node budget."""
        t, d_safe, done = self.tree, self.checker.d_safe, 0
        roots = np.asarray(roots, dtype=np.int64)
        for r in range(rounds):
            if r and self._stop():
                break
            free = t.d > d_safe
            orphans = roots[free[roots] & (t.parent[roots] < 0) & ~np.isfinite(t.cost[roots])]
            conn = np.flatnonzero(free & np.isfinite(t.cost))
            if len(orphans) == 0 or len(conn) == 0:
                break
            D = distance_matrix(t.q[orphans], t.q[conn])
            score = np.where(D <= self._reattach_radius, t.cost[conn][None] + D, np.inf)
            k = min(8, len(conn))
            cand = np.argsort(score, axis=1)[:, :k]
            ok = np.isfinite(np.take_along_axis(score, cand, axis=1))
            oi, ci = np.nonzero(ok)
            if len(oi) == 0:
                break
            par = conn[cand[oi, ci]]
            e = self.edge_bounds(t.q[par], t.q[orphans[oi]])
            good = e > d_safe
            if not good.any():
                break
            # per orphan: the first valid candidate in cost order (rows of oi are grouped, ci ascending)
            rows = np.flatnonzero(good)
            _, first = np.unique(oi[rows], return_index=True)
            rows = rows[first]
            t.parent[orphans[oi[rows]]], t.edge_d[orphans[oi[rows]]] = par[rows], e[rows]
            done += len(rows)
            t.recompute_costs()
        return done

    def root_check(self, q_goal: np.ndarray, tol: float):
        """The solution check of the tree's root before the first iteration: ``(node, curve)`` or
        None (here none: the start is never within the goal's tolerance of a problem worth solving)."""
        return None

    def solution_check(self, new_idx: np.ndarray, q_goal: np.ndarray, tol: float, rng):
        """``(node, curve)`` when a new node is within ``tol`` of the goal (the cheapest), else None."""
        t = self.tree
        close = new_idx[np.linalg.norm(t.q[new_idx] - q_goal, axis=1) <= tol]
        if len(close) == 0:
            return None
        best = close[np.argmin(t.cost[close])]
        return best, q_goal[None]

    # -------------------------------------------------------------- static solve
    def _resolve_batch(self) -> int:
        """Samples per iteration: ``batch``, or for ``batch=0`` the dimension rule of :attr:`AUTO_BATCH`."""
        return self.settings.batch or next(n for dim, n in self.AUTO_BATCH if self.space.dim <= dim)

    def _solve(self, q_start, q_goal, tol, ptc):
        self.hit = None  # the solution's (node, curve), once found
        self._batch = self._resolve_batch()
        self._rng = np.random.default_rng(self.settings.seed)
        self.q_goal, self.tol = q_goal.copy(), tol
        self._init_tree(q_start)
        refused = not (self.tree.d[self.tree.root] > self.checker.d_safe)  # by the model
        if not self._admit_root(self.tree):
            return None, False
        self._node_budget = self.settings.i_max
        hit = self.root_check(q_goal, tol)
        if hit is not None:
            self.hit = hit
            return self._solution_path(hit), True
        self.goal_tree = self._make_goal_tree(q_goal) if self.space.dim <= self.settings.bidirectional_dim else None
        root_d = self.tree.d[self.tree.root]
        sealed = refused and self.goal_tree is None and self._escape_root(q_goal)
        try:
            while not ptc():
                if len(self.tree) >= self._node_budget:  # the node budget never ends a solve: it grows (x2) until the ptc
                    self._node_budget *= 2
                    self.counters["budget_growths"] = self.counters.get("budget_growths", 0) + 1
                hit = self.iterate(self._rng, q_goal, tol)
                if hit is not None and self._confirmed(hit):
                    self.hit = hit
                    return self._solution_path(hit), True
        finally:
            self.goal_tree = None  # only a static solve grows it; online the start tree (grafted or not) grows alone
            if sealed:
                self.tree.d[self.tree.root] = root_d
        # no solution: the node closest to the goal, as an approximate path
        best = int(np.argmin(np.linalg.norm(self.tree.q - q_goal, axis=1)))
        return self.tree.path(best), False

    def _escape_root(self, q_goal: np.ndarray) -> bool:
        """Grow the tree out of a start the model refuses (``escape_edges``): the edges of
        :meth:`~.base.HandPlanner.escape_edges_from` join the tree with their ends, known valid, and the
        root's stored distance is held at ``d_safe`` for the solve (restored after it): no other edge
        leaves the start. Near such a start the edges screened lazily were refuted when a solution
        used them, each taking its subtree with it (cloud16 train problem 19: 1,620 of 1,624 nodes cut
        off at 5 s). Returns whether any edge was found (else the tree grows from the start)."""
        t, d_safe = self.tree, self.checker.d_safe
        if self.settings.escape_edges == 0 or self.online:
            return False
        q0 = t.q[t.root].copy()
        B, d, g = self.escape_edges_from(q0, self.settings.escape_edges, q_goal, self._rng)
        self.counters["escape_edges"] = len(B)
        if len(B) == 0:
            return False
        t.add(B, np.full(len(B), t.root), np.linalg.norm(B - q0, axis=1), d, g, np.full(len(B), np.nextafter(d_safe, np.inf)))
        t.d[t.root] = d_safe  # not free: never extended, never a parent
        return True

    def _make_goal_tree(self, q_goal: np.ndarray) -> Tree | None:
        """The goal tree's root, or None where the planner's validity does not admit the goal."""
        gt = self._rooted_tree(q_goal)
        return gt if self._admit_root(gt) else None

    def _solution_path(self, hit) -> np.ndarray:
        node, curve = hit
        return np.concatenate([self.tree.path(node), curve])


class PRRTstar(VariableStepRRTstar):
    """Potential-guided RRT* (P-RRT*, Qureshi & Ayaz 2016), a baseline. Parameters: :class:`PRRTstarSettings`.

    Fixed steps of ``dq_u`` (no variable step). Each random sample is first moved by randomized
    gradient descent on an attractive (towards the goal) plus repulsive (along ∇d where d <
    ``d_star``) potential: ``rgd_steps`` steps of ``rgd_step`` rad, stopping early for samples that
    come within d_safe of collision. All samples of a batch move together (one model query per step).
    """

    Settings = PRRTstarSettings

    def _step_bounds(self) -> tuple[float, float, float]:
        return 0.0, self.settings.dq_u, self.settings.dq_u  # a fixed step

    def _sample(self, rng, q_goal):
        s = self.settings
        S = super()._sample(rng, q_goal)
        active = ~np.all(S == q_goal, axis=1)  # goal samples stay the goal
        for _ in range(s.rgd_steps):
            if not active.any():
                break
            d, g = self.checker.distances_and_gradients(S[active])
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            att = q_goal - S[active]
            att /= np.maximum(np.linalg.norm(att, axis=1, keepdims=True), 1e-12)
            rep = np.where((d < s.d_star)[:, None], g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12), 0.0)
            F = att + rep
            F /= np.maximum(np.linalg.norm(F, axis=1, keepdims=True), 1e-12)
            idx = np.flatnonzero(active)
            stop = d <= self.checker.d_safe
            S[idx[~stop]] = np.clip(S[idx[~stop]] + s.rgd_step * F[~stop], self.space.lower, self.space.upper)
            active[idx[stop]] = False
        return S
