"""DS-guided RRT* (the paper's Algorithms 1-3), static planning through OMPL's ``solve``.

Each iteration draws a batch of samples (goal-biased), extends the nearest tree nodes by the
variable step of the paper's Eq. (rrt::step) — the full step ``dq_u`` when the sample direction
increases the distance, otherwise the step at which the first-order distance model keeps
``alpha2 * d + dq * n·∇d > d_safe``, bounded to ``[dq_l, dq_u]`` — chooses RRT*-style the cheapest
collision-free parent among the near nodes, and rewires. The solution check integrates the
modulated DS from the new nodes (and from earlier DS candidates) for ``K`` steps of ``dt``; a node
whose DS trajectory stays valid and ends within ``ds_connect`` of the goal (then joined by a checked
straight segment) yields a path: tree path to the node, DS curve, goal. Distances and gradients of
all candidate nodes and edges are batched model queries.

Dynamic loop (Algorithm 1, lines 2-8) and execution (Algorithm 3), online after ``solve``:
:meth:`DSRRTstar.update_scene` re-evaluates every node in one batch and the edges that the obstacles'
motion can have invalidated, cuts the invalid edges and reconnects the detached subtrees;
:meth:`DSRRTstar.step` takes the robot's joints and the current scene and returns the next waypoint
and velocity: along the modulated DS when the best DS node is the root, else towards the next tree
node, re-rooting the tree as the robot reaches it.

Which edges are re-checked: an edge's stored clearance (its smallest distance over the checked
states) is a lower bound that the obstacles' motion lowers by at most their largest displacement (a
distance to a point set is 1-Lipschitz in the points; ``lipschitz`` = 1.5 leaves room for the
learned model). Edges whose bound stays above ``d_safe`` need no query; the others are re-checked
in one batch. Bounds of unchecked edges are lowered, so the test stays sound over many updates.
"""
from __future__ import annotations

import numpy as np

import time

from ..ds import evasive_velocity, modulate, nominal_velocity
from .base import HandPlanner, StepResult

__all__ = ["DSRRTstar", "VariableStepRRTstar", "PRRTstar", "StepResult"]


class DSRRTstar(HandPlanner):
    """DS-guided RRT*.

    Parameters (keyword arguments; the paper's values where it gives them)
    ----------
    alpha2 : 0.5, the step coefficient of Eq. (rrt::step)
    dq_u, dq_l : 0.5, 0.1 rad, step bounds
    i_max : 1000 tree nodes, the paper's budget; a solve that reaches it without a solution goes on
        with the budget doubled (each time), so only the termination condition ends a solve
    batch : samples per iteration (one batched model query extends them all; duplicates dropped);
        0 (default): by the problem's dimension, 16 up to 8-D, 64 above
    goal_bias : 0.1
    rewire_radius : 1.0 rad, near-node radius for choose-parent, rewiring and (online) reattaching
        detached subtrees
    ds_probability : 0.3, probability of running the DS solution check in an iteration (the paper:
        10 %), on every node added since the last check.
        The dimension rule for ``batch`` was chosen on the suites' train splits
        (``benchmarks/suite_sweep.py``, tables in benchmarks/results/sweep_dsrrtstar.md; 8 problems per
        family, 5 s): on finger2 and regrasp8 batch 16 solved 12 of 12 (64: 7 of 12, regrasp8 1 of 6)
        and was the fastest of 8-32; on fist16 (16-D) 64 solved 8 of 8 (16: 6 of 8); on dynamic16's
        16-D problems at step 0 both solved 7 of 8, 64 3x slower. A radius of 0.5 rad was 25 % faster
        than 1.0 in the static sweeps at the same success, but online the reattachment of detached
        subtrees needs the larger one (2-D, an oscillating obstacle on the path: the goal was not
        reached in 600 steps with 0.5, reached in 254 with 1.0), so the radius stays 1.0.
    K, dt : 50 steps of 0.01 s for the DS check (the paper's values); ``ds_gain`` 10
        (f = -ds_gain (q - q_g)) and ``ds_speed`` 4 rad/s (cap): the DS then moves at constant speed
        until 0.4 rad from the goal, so one check reaches up to 2 rad. (With the authors' gain 2 and
        cap 2 the exponential approach covers only ~0.3 rad in K dt = 0.5 s, and 4 of 6 seeds of the
        16-D problem exhausted 1,000 nodes; with these, 9 of 9 solved, median 5.5 s.)
        ``alpha1`` (Γ scale, 1/m), ``rho``
    ds_connect : 0.1 rad, distance to the goal at which a DS trajectory is joined to it straight
    max_parents : 24, candidate parents checked (cheapest first) before a new node is dropped
    seed : RNG seed (None: random)

    Online (:meth:`update_scene`, :meth:`step`):
    replan_time : 0.02 s, time for tree expansion when a scene change left no path
    replan_nodes : 32, connected nodes (closest to the goal) whose DS is re-integrated on replanning
    reroot_tol : 0.02 rad, the robot has reached the next tree node
    lipschitz : 1.5, edge-clearance bound per metre of obstacle motion (see the module docstring)
    eager_rows : 50,000 network rows (states x (1 + 5 points)): edges that may have become invalid are
        re-checked at once when that costs at most this, else marked unknown and checked lazily
    safety_filter : True, every online command (:meth:`step`) goes through the barrier filter of
        :class:`~ompl_handnet.planning.safety.SafetyFilter`: no distance of the hand (each self pair,
        each group to the obstacles) may fall faster than ``barrier_rate`` allows, whichever distance
        is the smallest (on dynamic16 the hand was otherwise hit where two distances competed)
    barrier_rate : 50.0 1/s, the filter's rate: a distance x above d_safe may close at most at
        ``barrier_rate * x``
    """

    defaults = dict(alpha2=0.5, dq_u=0.5, dq_l=0.1, i_max=1000, batch=0, goal_bias=0.1, rewire_radius=1.0,
                    ds_probability=0.3, K=50, dt=0.01, ds_gain=10.0, ds_speed=4.0, alpha1=100.0, rho=1.0,
                    ds_connect=0.1, max_parents=24, seed=None,
                    replan_time=0.02, replan_nodes=32, reroot_tol=0.02, lipschitz=1.5, eager_rows=50_000,
                    safety_filter=True, barrier_rate=50.0)

    def clear(self):
        super().clear()
        self.nodes = None
        self._plan = None

    # -------------------------------------------------------------- tree
    _scene_version = -1
    _node_budget = 0  # the tree's size limit: i_max, doubled by a solve that needed more (online replanning keeps it)

    def _init_tree(self, q0: np.ndarray) -> None:
        d, g = self.checker.distances_and_gradients(q0[None])
        self.nodes = q0[None].copy()
        self.parent = np.array([-1])
        self.cost = np.array([0.0])
        self.d = np.asarray(d, dtype=float).reshape(1)
        self.grad = np.asarray(g, dtype=float).reshape(1, -1)
        self.edge_d = np.array([np.inf])  # clearance (lower bound, m) of each node's edge to its parent
        self.root = 0
        self.ds_candidates = np.zeros(0, dtype=np.int64)
        self._pending = np.zeros(0, dtype=np.int64)  # nodes not yet DS-checked
        self.curves: dict[int, np.ndarray] = {}  # verified DS curves: node -> (k, dim), ending at the goal
        self._plan = None
        self._snapshot_scene(self.checker.scene)
        self._scene_version = self.checker.scene.version

    def _variable_step(self, near: np.ndarray, direction: np.ndarray, gap: np.ndarray) -> np.ndarray:
        slope = np.einsum("bi,bi->b", direction, self.grad[near])
        d = self.d[near]
        with np.errstate(divide="ignore", invalid="ignore"):
            allowed = (self.alpha2 * d - self.checker.d_safe) / (-slope)
        step = np.where(slope >= 0, self.dq_u, np.clip(allowed, self.dq_l, self.dq_u))
        return np.minimum(step, gap)

    def _path_to(self, i: int) -> np.ndarray:
        return self.nodes[self._path_indices(i)]

    def _propagate(self, i: int, delta: float) -> None:
        stack = [i]
        while stack:  # descendants of a rewired node get the same cost change
            k = stack.pop()
            self.cost[k] += delta
            stack.extend(np.flatnonzero(self.parent == k).tolist())

    # -------------------------------------------------------------- DS solution check (Algorithm 2)
    def _ds_check(self, idx: np.ndarray, q_goal: np.ndarray):
        """Integrate the modulated DS from nodes ``idx``; return (node, trajectory) of the cheapest success."""
        if len(idx) == 0:
            return None
        Q = self.nodes[idx].copy()
        traj = [Q.copy()]
        alive = np.ones(len(Q), dtype=bool)
        reached = np.zeros(len(Q), dtype=bool)
        for _ in range(self.K):
            live = np.flatnonzero(alive & ~reached)
            if len(live) == 0 or self._stop():
                break
            d, g = self.checker.distances_and_gradients(Q[live])
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            alive[live[d <= self.checker.d_safe]] = False
            f = nominal_velocity(Q[live], q_goal, self.ds_gain, self.ds_speed)
            v = modulate(f, self.alpha1 * g, self.alpha1 * (d - self.checker.d_safe) + 1.0, self.rho)
            Qn = Q.copy()
            Qn[live] = np.clip(Q[live] + v * self.dt, self.space.lower, self.space.upper)
            Q = Qn
            traj.append(Q.copy())
            reached |= alive & (np.linalg.norm(Q - q_goal, axis=1) <= self.ds_connect)
            self.counters["ds_steps"] = self.counters.get("ds_steps", 0) + len(live)
        cand = np.flatnonzero(reached & alive)
        if len(cand) == 0:
            return None
        T = np.stack(traj, axis=1)  # (n, K+1, dim)
        best, best_cost, best_path = None, np.inf, None
        for c in cand[np.argsort(self.cost[idx[cand]])]:  # cheapest first; stop at the first verified one
            k = int(np.argmax(np.linalg.norm(T[c] - q_goal, axis=1) <= self.ds_connect))
            curve = np.concatenate([T[c, 1 : k + 1], q_goal[None]])
            seg_ok = self._edges_valid(np.concatenate([T[c, :1], curve[:-1]]), curve).all()
            if seg_ok:
                cost = self.cost[idx[c]] + np.linalg.norm(np.diff(np.concatenate([T[c, :1], curve]), axis=0), axis=1).sum()
                if cost < best_cost:
                    best, best_cost, best_path = idx[c], cost, curve
                break
        self.ds_candidates = np.unique(np.r_[self.ds_candidates, idx[cand]])
        if best is not None:
            self.curves[int(best)] = best_path
        return None if best is None else (best, best_path)

    def _solution_check(self, new_idx: np.ndarray, q_goal: np.ndarray, tol: float, rng):
        """Algorithm 2, with probability ``ds_probability`` per iteration, on every node added since
        the last check. (Earlier DS candidates are not re-integrated here: in a static scene their DS
        trajectories are the same; after a scene change :meth:`_find_plan` re-checks them.)"""
        self._pending = np.r_[self._pending, new_idx].astype(np.int64)
        if rng.random() >= self.ds_probability:
            return None
        idx, self._pending = self._pending, np.zeros(0, dtype=np.int64)
        return self._ds_check(idx, q_goal)

    def _insert(self, Qn: np.ndarray, dn: np.ndarray, gn: np.ndarray, near: np.ndarray) -> list[int]:
        """Add new states with RRT*'s choose-parent and rewiring; the candidate edges of all new
        states are checked together (cheapest first, in rounds, at most ``max_parents``)."""
        free = (self.d > self.checker.d_safe) & np.isfinite(self.cost)  # connected, collision-free parents
        plans = []
        for q, nr in zip(Qn, near):  # candidate parents per new state, cheapest first
            nd = np.linalg.norm(self.nodes - q, axis=1)
            cands = np.flatnonzero((nd <= self.rewire_radius) & free)
            if nr not in cands:
                cands = np.r_[cands, nr]
            plans.append((cands[np.argsort(self.cost[cands] + nd[cands])][: self.max_parents], nd))
        parent = np.full(len(Qn), -1)
        pclear = np.zeros(len(Qn))
        # rounds of 2, 6, 16, ... candidates (the cheapest parent is usually valid): one batched check
        # for all still open states per round
        bounds = [0, 2]
        while bounds[-1] < self.max_parents:
            bounds.append(min(self.max_parents, 4 * bounds[-1] - 2 if bounds[-1] > 2 else 8))
        for s0, s1 in zip(bounds[:-1], bounds[1:]):
            open_ = [k for k in range(len(Qn)) if parent[k] < 0 and len(plans[k][0]) > s0]
            if not open_ or (s0 and self._stop()):  # out of time: the states without a parent yet are dropped
                break
            chunks = [plans[k][0][s0:s1] for k in open_]
            A = np.concatenate([self.nodes[c] for c in chunks])
            B = np.concatenate([np.repeat(Qn[k][None], len(c), axis=0) for k, c in zip(open_, chunks)])
            clear = np.split(self._edge_clearance(A, B), np.cumsum([len(c) for c in chunks])[:-1])
            for k, c, e in zip(open_, chunks, clear):
                v = e > self.checker.d_safe
                if v.any():
                    parent[k], pclear[k] = c[np.argmax(v)], e[np.argmax(v)]
        new_idx, rewire = [], []
        for k in np.flatnonzero(parent >= 0):
            par, (order, nd) = parent[k], plans[k]
            self.nodes = np.vstack([self.nodes, Qn[k]])
            self.parent = np.r_[self.parent, par]
            self.cost = np.r_[self.cost, self.cost[par] + nd[par]]
            self.d = np.r_[self.d, dn[k]]
            self.grad = np.vstack([self.grad, gn[k]])
            self.edge_d = np.r_[self.edge_d, pclear[k]]
            i = len(self.nodes) - 1
            new_idx.append(i)
            others = order[order != par]
            rewire += [(i, j, nd[j]) for j in others[self.cost[i] + nd[others] < self.cost[others]]]
        if rewire and not self._stop():  # one batched check of every rewiring edge of this round
            ci = self._edge_clearance(self.nodes[[i for i, _, _ in rewire]], self.nodes[[j for _, j, _ in rewire]])
            for (i, j, dij), e in zip(rewire, ci):
                if e <= self.checker.d_safe or self.cost[i] + dij >= self.cost[j]:
                    continue
                a = i  # never make a node its own ancestor
                while a >= 0 and a != j:
                    a = self.parent[a]
                if a == j:
                    continue
                delta = self.cost[i] + dij - self.cost[j]
                self.parent[j], self.edge_d[j] = i, e
                self._propagate(j, delta)
                self.counters["rewires"] = self.counters.get("rewires", 0) + 1
        return new_idx

    def _sample(self, rng, q_goal: np.ndarray) -> np.ndarray:
        """A batch of samples: uniform in the joint limits, each the goal with probability goal_bias."""
        lo, hi = self.space.lower, self.space.upper
        S = rng.uniform(lo, hi, size=(self.batch, len(lo)))
        S[rng.random(self.batch) < self.goal_bias] = q_goal
        return S

    # -------------------------------------------------------------- main loop (Algorithm 1, static)
    def _iterate(self, rng, q_goal: np.ndarray, tol: float):
        """One iteration: sample, extend by the variable step, insert, solution check.
        Returns ``(node, curve)`` on success, else None."""
        S = np.unique(self._sample(rng, q_goal), axis=0)  # goal samples would extend one node many times
        free = np.flatnonzero((self.d > self.checker.d_safe) & np.isfinite(self.cost))
        if len(free) == 0:
            return None
        dist = np.linalg.norm(S[:, None, :] - self.nodes[None, free], axis=2)
        near = free[dist.argmin(axis=1)]
        vec = S - self.nodes[near]
        gap = np.linalg.norm(vec, axis=1)
        keep = gap > 1e-9
        near, vec, gap = near[keep], vec[keep], gap[keep]
        if len(near) == 0:
            return None
        direction = vec / gap[:, None]
        step = self._variable_step(near, direction, gap)
        Qn = self.nodes[near] + step[:, None] * direction
        dn, gn = self.checker.distances_and_gradients(Qn)
        dn, gn = np.atleast_1d(dn), np.atleast_2d(gn)
        ok = dn > self.checker.d_safe
        new_idx = self._insert(Qn[ok], dn[ok], gn[ok], near[ok])
        self.counters["iterations"] = self.counters.get("iterations", 0) + 1
        self.counters["nodes"] = len(self.nodes)
        if not new_idx:
            return None
        return self._solution_check(np.asarray(new_idx), q_goal, tol, rng)

    #: (largest dimension, batch) for ``batch=0``: see the class docstring
    AUTO_BATCH = ((8, 16), (np.inf, 64))

    def _resolve_auto(self) -> None:
        """The dimension rule for ``batch=0`` (the user's value stays in params_dict)."""
        self.batch = self.params_dict["batch"] or next(b for dim, b in self.AUTO_BATCH if self.space.dim <= dim)

    def _solve(self, q_start, q_goal, tol, ptc):
        self._resolve_auto()
        self._rng = np.random.default_rng(self.seed)
        self.q_goal, self.tol = q_goal.copy(), tol
        self._init_tree(q_start)
        if not self.checker.valid(q_start[None])[0]:
            return None, False
        self._node_budget = self.i_max
        while not ptc():
            if len(self.nodes) >= self._node_budget:  # the node budget never ends a solve: it grows (x2) until the ptc
                self._node_budget *= 2
                self.counters["budget_growths"] = self.counters.get("budget_growths", 0) + 1
            hit = self._iterate(self._rng, q_goal, tol)
            if hit is not None:
                self._plan = hit
                return self._plan_path(), True
        # no solution: the node closest to the goal, as an approximate path
        best = int(np.argmin(np.linalg.norm(self.nodes - q_goal, axis=1)))
        return self._path_to(best), False

    # -------------------------------------------------------------- dynamic loop (Algorithm 1, lines 2-8)
    def _require_tree(self) -> None:
        if getattr(self, "nodes", None) is None:
            raise RuntimeError(f"{self.getName()}: call solve() first (it builds the tree the online loop works on)")

    def _recompute_costs(self) -> None:
        """Costs from the root, level by level (nodes cut off from the root get inf)."""
        n = len(self.nodes)
        has = self.parent >= 0
        elen = np.zeros(n)
        elen[has] = np.linalg.norm(self.nodes[has] - self.nodes[self.parent[has]], axis=1)
        cost = np.full(n, np.inf)
        cost[self.root] = 0.0
        frontier = np.array([self.root])
        while len(frontier):
            ch = np.flatnonzero(np.isin(self.parent, frontier))
            cost[ch] = cost[self.parent[ch]] + elen[ch]
            frontier = ch
        self.cost = cost

    def update_scene(self, scene) -> dict:
        """Re-evaluate the tree under a changed ``scene``: the nodes the motion can have invalidated in
        one batch (every node keeps a lower bound of its distance, like the edges); edges that may have
        become invalid are marked unknown and checked lazily when a plan's tree path uses them; edges
        at invalid nodes are cut and the detached subtrees reconnected to the cheapest valid parents
        (batched, up to 3 rounds). The current plan is dropped (step() re-checks its curve and tree path
        before searching anew). Returns counts: nodes that changed state, edges marked unknown, cut,
        reconnected."""
        self._require_tree()
        chk, ds = self.checker, self.checker.d_safe
        shift = self._scene_shift(scene)
        chk.set_scene(scene)
        self._snapshot_scene(scene)
        was_free = self.d > ds
        # nodes: the same bound; only those that may have become invalid are queried (distances only:
        # the stored gradients only steer the variable step of later expansions)
        self.d = self.d - self.lipschitz * shift
        risky_nodes = np.flatnonzero(~(self.d > ds))
        if len(risky_nodes):
            self.d[risky_nodes] = np.atleast_1d(chk.distances(self.nodes[risky_nodes]))
        free = self.d > ds
        child = np.flatnonzero(self.parent >= 0)
        ends = free[child] & free[self.parent[child]]
        self.edge_d[child] -= self.lipschitz * shift  # still a lower bound after the motion
        risky = child[ends & (self.edge_d[child] <= ds)]
        if len(risky):
            n_states = int(np.maximum(self.space.segment_count(self.nodes[self.parent[risky]], self.nodes[risky]), 1).sum())
            if n_states * (1 + 5 * len(scene)) <= self.eager_rows:  # cheap enough: check them all now
                self.edge_d[risky] = self._edge_clearance(self.nodes[self.parent[risky]], self.nodes[risky])
            else:
                self.edge_d[risky] = np.nan  # unknown: checked lazily when a plan's tree path uses it
        cut = child[~ends | (self.edge_d[child] <= ds)]
        self.parent[cut] = -1
        self.edge_d[cut] = np.inf
        self._recompute_costs()
        flipped = np.flatnonzero(was_free != free)
        # subtree roots to reconnect: the nodes whose edge was just cut, and the detached subtrees near
        # nodes that became free again (they may be reachable through them now)
        back = flipped[free[flipped]]
        detached = np.flatnonzero((self.parent < 0) & free)
        detached = detached[detached != self.root]
        if len(back) and len(detached):
            near = np.linalg.norm(self.nodes[detached][:, None] - self.nodes[back][None], axis=2).min(axis=1)
            detached = detached[near <= self.rewire_radius]
        else:
            detached = detached[:0]
        rec = self._reconnect(np.unique(np.r_[cut, back, detached]))
        self._plan = None
        self.curves = {k: c for k, c in self.curves.items() if np.isfinite(self.cost[k])}
        info = dict(flipped=int(len(flipped)), unknown=int(len(risky)), cut=int(len(cut)), reconnected=rec)
        for k, v in info.items():
            self.counters["update_" + k] = self.counters.get("update_" + k, 0) + v
        return info

    def _reconnect(self, roots: np.ndarray, rounds: int = 3) -> int:
        """Attach the detached subtrees whose roots are ``roots`` (free nodes without a parent) to
        connected, free parents (the first valid of the 8 cheapest within ``rewire_radius``); one
        batched edge check per round. Subtrees that stay detached are retried when a later update
        changes their state."""
        ds, done = self.checker.d_safe, 0
        roots = np.asarray(roots, dtype=np.int64)
        for _ in range(rounds):
            free = self.d > ds
            orphans = roots[free[roots] & (self.parent[roots] < 0) & ~np.isfinite(self.cost[roots])]
            conn = np.flatnonzero(free & np.isfinite(self.cost))
            if len(orphans) == 0 or len(conn) == 0:
                break
            D = np.linalg.norm(self.nodes[orphans][:, None] - self.nodes[conn][None], axis=2)
            score = np.where(D <= self.rewire_radius, self.cost[conn][None] + D, np.inf)
            k = min(8, len(conn))
            cand = np.argsort(score, axis=1)[:, :k]
            ok = np.isfinite(np.take_along_axis(score, cand, axis=1))
            oi, ci = np.nonzero(ok)
            if len(oi) == 0:
                break
            par = conn[cand[oi, ci]]
            e = self._edge_clearance(self.nodes[par], self.nodes[orphans[oi]])
            good = e > ds
            if not good.any():
                break
            # per orphan: the first valid candidate in cost order (rows of oi are grouped, ci ascending)
            rows = np.flatnonzero(good)
            _, first = np.unique(oi[rows], return_index=True)
            rows = rows[first]
            self.parent[orphans[oi[rows]]], self.edge_d[orphans[oi[rows]]] = par[rows], e[rows]
            done += len(rows)
            self._recompute_costs()
        return done

    # -------------------------------------------------------------- execution (Algorithm 3)
    def _path_indices(self, i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(int(i))
            i = self.parent[i]
        return out[::-1]

    def _plan_path(self) -> np.ndarray:
        node, curve = self._plan
        return np.concatenate([self.nodes[self._path_indices(node)], curve])

    def _find_plan(self, budget: float):
        """A (node, DS curve) pair whose tree path and curve are valid: the stored curves first (one
        batched check), then the DS from the connected nodes nearest the goal, then tree expansion for
        ``budget`` seconds."""
        t_end = time.perf_counter() + budget  # a soft budget: the iteration running at t_end completes
        ds = self.checker.d_safe
        if not (self.d[self.root] > ds):
            return None
        keys = [k for k in self.curves if np.isfinite(self.cost[k]) and self.d[k] > ds]
        total = {k: self.cost[k] + np.linalg.norm(np.diff(np.concatenate([self.nodes[k][None], self.curves[k]]), axis=0),
                                                  axis=1).sum() for k in keys}
        keys.sort(key=total.get)
        for c0 in range(0, len(keys), 4):  # cheapest first, 4 curves per batched check
            chunk = keys[c0 : c0 + 4]
            A = np.concatenate([np.concatenate([self.nodes[k][None], self.curves[k][:-1]]) for k in chunk])
            B = np.concatenate([self.curves[k] for k in chunk])
            ok = np.split(self._edges_valid(A, B), np.cumsum([len(self.curves[k]) for k in chunk])[:-1])
            for k, v in zip(chunk, ok):
                if not v.all():
                    del self.curves[k]
                elif np.isfinite(self.cost[k]) and self._confirm_path(k):
                    return k, self.curves[k]
        conn = np.flatnonzero((self.d > ds) & np.isfinite(self.cost))
        near = conn[np.argsort(np.linalg.norm(self.nodes[conn] - self.q_goal, axis=1))[: self.replan_nodes]]
        hit = self._ds_check(near, self.q_goal)
        while True:
            if hit is not None and self._confirm_path(hit[0]):
                return hit
            if time.perf_counter() >= t_end or len(self.nodes) >= self._node_budget:  # online: time and tree size
                return None
            hit = self._iterate(self._rng, self.q_goal, self.tol)

    def _confirm_path(self, k: int) -> bool:
        """Check the unknown edges on the tree path to node ``k`` (one batch). Invalid ones are cut
        (their subtrees reconnected where possible): then False."""
        idx = np.array(self._path_indices(k)[1:], dtype=np.int64)
        todo = idx[np.isnan(self.edge_d[idx])]
        if len(todo) == 0:
            return True
        self.edge_d[todo] = self._edge_clearance(self.nodes[self.parent[todo]], self.nodes[todo])
        bad = todo[self.edge_d[todo] <= self.checker.d_safe]
        if len(bad) == 0:
            return True
        self.parent[bad] = -1
        self.edge_d[bad] = np.inf
        self._recompute_costs()
        self._reconnect(bad)
        return False

    def _reroot(self, c: int) -> None:
        """Make ``c`` (a child of the root) the root: the edge between them is reversed."""
        old = self.root
        self.parent[old], self.edge_d[old] = c, self.edge_d[c]
        self.parent[c], self.edge_d[c] = -1, np.inf
        self.root = c
        self._recompute_costs()

    def step(self, q_actual, scene=None, dt: float = 0.005) -> StepResult:
        """One control step (Algorithm 3) from the robot's state ``q_actual`` ``(dim,)`` (rad).

        ``scene`` (a :class:`Scene`, optional): the current obstacles; when it changed since the last
        call, the tree is updated first (:meth:`update_scene`). ``dt`` (s): the control period (the
        Allegro's 200 Hz: 0.005). The robot follows the modulated DS when the best DS node is the root,
        else moves at up to ``ds_speed`` towards the next node of the tree path; when it is within
        ``reroot_tol`` of that node, the node becomes the root.
        """
        t0 = time.perf_counter()
        self._require_tree()
        s, single = self.space.check(q_actual, "q_actual")
        if not single:
            raise ValueError(f"q_actual must be one state of shape ({self.space.dim},)")
        s = s[0]
        if scene is not None and (scene is not self.checker.scene or scene.version != self._scene_version):
            self.update_scene(scene)
        self._scene_version = self.checker.scene.version
        replanned = self._plan is None
        if replanned:
            self._plan = self._find_plan(self.replan_time)
        if self._plan is None:  # no feasible path: evade (Algorithm 3 stays; an obstacle may be arriving)
            v = evasive_velocity(s[None], self.checker)[0]  # up to the joints' velocity limits
            v, w = self._command(s, v, dt)
            return StepResult(False, w, v, None, time.perf_counter() - t0, replanned)
        node, curve = self._plan
        idx = self._path_indices(node)
        if len(idx) == 1:  # the DS node is the root: follow the modulated DS from where the robot is
            d, g = self.checker.distances_and_gradients(s[None])
            f = nominal_velocity(s[None], self.q_goal, self.ds_gain, self.ds_speed)
            v = modulate(f, self.alpha1 * np.atleast_2d(g), self.alpha1 * (np.atleast_1d(d) - self.checker.d_safe) + 1.0,
                         self.rho)[0]
            path = np.concatenate([s[None], curve])
        else:
            e = self.nodes[idx[1]] - s
            dist = float(np.linalg.norm(e))
            v = e / max(dist, 1e-12) * min(self.ds_speed, dist / dt)
            path = np.concatenate([s[None], self.nodes[idx[1:]], curve])
            if dist <= self.reroot_tol:
                self._reroot(idx[1])
        v, w = self._command(s, v, dt)
        if len(idx) == 1:  # the root moves with the robot; its edges are re-checked at the next update
            self.nodes[self.root] = w
            self.edge_d[self.parent == self.root] = -np.inf
        return StepResult(True, w, v, path, time.perf_counter() - t0, replanned)


class VariableStepRRTstar(DSRRTstar):
    """RRT* with only the paper's variable step (a baseline): no DS check; a solution is a tree
    node within the goal tolerance (goal-biased samples are reached exactly when the step allows).

    8 samples per iteration (DSRRTstar: 64): without the DS check, 64 fill the 1,000-node budget with
    nodes along the C-obstacle's boundary before the tree gets around it (2-D, 20 runs: 0 solved)."""

    defaults = {**{k: v for k, v in DSRRTstar.defaults.items()
                   if k not in ("ds_probability", "K", "dt", "ds_gain", "ds_speed", "alpha1", "rho", "ds_connect")},
                "batch": 8}  # see the class docstring
    ds_probability, K, dt, ds_gain, ds_speed, alpha1, rho, ds_connect = 0.0, 0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0

    def _solution_check(self, new_idx, q_goal, tol, rng):
        close = new_idx[np.linalg.norm(self.nodes[new_idx] - q_goal, axis=1) <= tol]
        if len(close) == 0:
            return None
        best = close[np.argmin(self.cost[close])]
        return best, q_goal[None]


class PRRTstar(VariableStepRRTstar):
    """Potential-guided RRT* (P-RRT*, Qureshi & Ayaz 2016), a baseline.

    Fixed steps of ``dq_u`` (no variable step: ``dq_l = dq_u``). Each random sample is first moved by
    randomized gradient descent on an attractive (towards the goal) plus repulsive (along ∇d where
    d < ``d_star``) potential: ``rgd_steps`` steps of ``rgd_step`` rad, stopping early for samples
    that come within d_safe of collision. All samples of a batch move together (one model query per
    step).
    """

    defaults = {**VariableStepRRTstar.defaults, "rgd_steps": 3, "rgd_step": 0.05, "d_star": 0.02}

    def __init__(self, si, name=None, **params):
        super().__init__(si, name, **params)
        self.dq_l = self.dq_u  # P-RRT* extends by a fixed step

    def _sample(self, rng, q_goal):
        S = super()._sample(rng, q_goal)
        active = ~np.all(S == q_goal, axis=1)  # goal samples stay the goal
        for _ in range(self.rgd_steps):
            if not active.any():
                break
            d, g = self.checker.distances_and_gradients(S[active])
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            att = q_goal - S[active]
            att /= np.maximum(np.linalg.norm(att, axis=1, keepdims=True), 1e-12)
            rep = np.where((d < self.d_star)[:, None], g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12), 0.0)
            F = att + rep
            F /= np.maximum(np.linalg.norm(F, axis=1, keepdims=True), 1e-12)
            idx = np.flatnonzero(active)
            stop = d <= self.checker.d_safe
            S[idx[~stop]] = np.clip(S[idx[~stop]] + self.rgd_step * F[~stop], self.space.lower, self.space.upper)
            active[idx[stop]] = False
        return S
