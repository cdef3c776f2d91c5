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
"""
from __future__ import annotations

import numpy as np

from ..ds import modulate, nominal_velocity
from .base import HandPlanner

__all__ = ["DSRRTstar", "VariableStepRRTstar", "PRRTstar"]


class DSRRTstar(HandPlanner):
    """DS-guided RRT*.

    Parameters (keyword arguments; the paper's values where it gives them)
    ----------
    alpha2 : 0.5, the step coefficient of Eq. (rrt::step)
    dq_u, dq_l : 0.5, 0.1 rad, step bounds
    i_max : 1000 tree nodes at most
    batch : 8 samples per iteration
    goal_bias : 0.1
    rewire_radius : 1.0 rad (near-node radius for choose-parent and rewiring)
    ds_probability : 1.0, probability of running the DS solution check per iteration (the paper:
        "with 10 % probability" on top of each iteration's new nodes; 1.0 checks every batch)
    K, dt : 50 steps of 0.01 s for the DS check (the paper's values); ``ds_gain`` 10
        (f = -ds_gain (q - q_g)) and ``ds_speed`` 4 rad/s (cap): the DS then moves at constant speed
        until 0.4 rad from the goal, so one check reaches up to 2 rad. (With the authors' gain 2 and
        cap 2 the exponential approach covers only ~0.3 rad in K dt = 0.5 s, and 4 of 6 seeds of the
        16-D problem exhausted 1,000 nodes; with these, 9 of 9 solved, median 5.5 s.)
        ``alpha1`` (Γ scale, 1/m), ``rho``
    ds_connect : 0.1 rad, distance to the goal at which a DS trajectory is joined to it straight
    max_parents : 24, candidate parents checked (cheapest first) before a new node is dropped
    seed : RNG seed (None: random)
    """

    defaults = dict(alpha2=0.5, dq_u=0.5, dq_l=0.1, i_max=1000, batch=8, goal_bias=0.1, rewire_radius=1.0,
                    ds_probability=1.0, K=50, dt=0.01, ds_gain=10.0, ds_speed=4.0, alpha1=100.0, rho=1.0,
                    ds_connect=0.1, max_parents=24, seed=None)

    def clear(self):
        super().clear()
        self.nodes = None

    # -------------------------------------------------------------- tree
    def _init_tree(self, q0: np.ndarray) -> None:
        d, g = self.checker.distances_and_gradients(q0[None])
        self.nodes = q0[None].copy()
        self.parent = np.array([-1])
        self.cost = np.array([0.0])
        self.d = np.asarray(d, dtype=float).reshape(1)
        self.grad = np.asarray(g, dtype=float).reshape(1, -1)
        self.ds_candidates = np.zeros(0, dtype=np.int64)

    def _edges_valid(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Validity of every straight edge A[i] -> B[i] (all interpolated states, one batched call)."""
        if len(A) == 0:
            return np.zeros(0, dtype=bool)
        counts = np.maximum(self.space.segment_count(A, B), 1)
        idx = np.repeat(np.arange(len(A)), counts)
        t = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + 1) / np.repeat(counts, counts)
        S = A[idx] + t[:, None] * (B[idx] - A[idx])
        ok = self.checker.valid(S)
        return np.logical_and.reduceat(ok, np.r_[0, np.cumsum(counts)[:-1]])

    def _variable_step(self, near: np.ndarray, direction: np.ndarray, gap: np.ndarray) -> np.ndarray:
        slope = np.einsum("bi,bi->b", direction, self.grad[near])
        d = self.d[near]
        with np.errstate(divide="ignore", invalid="ignore"):
            allowed = (self.alpha2 * d - self.checker.d_safe) / (-slope)
        step = np.where(slope >= 0, self.dq_u, np.clip(allowed, self.dq_l, self.dq_u))
        return np.minimum(step, gap)

    def _path_to(self, i: int) -> np.ndarray:
        out = []
        while i >= 0:
            out.append(self.nodes[i])
            i = self.parent[i]
        return np.array(out[::-1])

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
            if len(live) == 0:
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
        return None if best is None else (best, best_path)

    def _solution_check(self, new_idx: np.ndarray, q_goal: np.ndarray, tol: float, rng):
        """Algorithm 2: the DS check, with probability ``ds_probability`` per iteration."""
        if rng.random() >= self.ds_probability:
            return None
        return self._ds_check(np.unique(np.r_[self.ds_candidates, new_idx]), q_goal)

    def _insert(self, Qn: np.ndarray, dn: np.ndarray, gn: np.ndarray, near: np.ndarray) -> list[int]:
        """Add new states with RRT*'s choose-parent and rewiring; the candidate edges of all new
        states are checked together (cheapest 8 per state per round, at most ``max_parents``)."""
        free = self.d > self.checker.d_safe
        plans = []
        for q, nr in zip(Qn, near):  # candidate parents per new state, cheapest first
            nd = np.linalg.norm(self.nodes - q, axis=1)
            cands = np.flatnonzero((nd <= self.rewire_radius) & free)
            if nr not in cands:
                cands = np.r_[cands, nr]
            plans.append((cands[np.argsort(self.cost[cands] + nd[cands])][: self.max_parents], nd))
        parent = np.full(len(Qn), -1)
        for s0 in range(0, self.max_parents, 8):  # rounds: one batched check for all open states
            open_ = [k for k in range(len(Qn)) if parent[k] < 0 and len(plans[k][0]) > s0]
            if not open_:
                break
            chunks = [plans[k][0][s0 : s0 + 8] for k in open_]
            A = np.concatenate([self.nodes[c] for c in chunks])
            B = np.concatenate([np.repeat(Qn[k][None], len(c), axis=0) for k, c in zip(open_, chunks)])
            ok = np.split(self._edges_valid(A, B), np.cumsum([len(c) for c in chunks])[:-1])
            for k, c, v in zip(open_, chunks, ok):
                if v.any():
                    parent[k] = c[np.argmax(v)]
        new_idx, rewire = [], []
        for k in np.flatnonzero(parent >= 0):
            par, (order, nd) = parent[k], plans[k]
            self.nodes = np.vstack([self.nodes, Qn[k]])
            self.parent = np.r_[self.parent, par]
            self.cost = np.r_[self.cost, self.cost[par] + nd[par]]
            self.d = np.r_[self.d, dn[k]]
            self.grad = np.vstack([self.grad, gn[k]])
            i = len(self.nodes) - 1
            new_idx.append(i)
            others = order[order != par]
            rewire += [(i, j, nd[j]) for j in others[self.cost[i] + nd[others] < self.cost[others]]]
        if rewire:  # one batched check of every rewiring edge of this round
            vi = self._edges_valid(self.nodes[[i for i, _, _ in rewire]], self.nodes[[j for _, j, _ in rewire]])
            for (i, j, dij), v in zip(rewire, vi):
                if not v or self.cost[i] + dij >= self.cost[j]:
                    continue
                a = i  # never make a node its own ancestor
                while a >= 0 and a != j:
                    a = self.parent[a]
                if a == j:
                    continue
                delta = self.cost[i] + dij - self.cost[j]
                self.parent[j] = i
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
    def _solve(self, q_start, q_goal, tol, ptc):
        rng = np.random.default_rng(self.seed)
        self._init_tree(q_start)
        if not self.checker.valid(q_start[None])[0]:
            return None, False
        lo, hi = self.space.lower, self.space.upper
        it = 0
        while not ptc() and len(self.nodes) < self.i_max:
            it += 1
            # sample and extend
            S = self._sample(rng, q_goal)
            free = np.flatnonzero(self.d > self.checker.d_safe)
            dist = np.linalg.norm(S[:, None, :] - self.nodes[None, free], axis=2)
            near = free[dist.argmin(axis=1)]
            vec = S - self.nodes[near]
            gap = np.linalg.norm(vec, axis=1)
            keep = gap > 1e-9
            near, vec, gap = near[keep], vec[keep], gap[keep]
            if len(near) == 0:
                continue
            direction = vec / gap[:, None]
            step = self._variable_step(near, direction, gap)
            Qn = self.nodes[near] + step[:, None] * direction
            dn, gn = self.checker.distances_and_gradients(Qn)
            dn, gn = np.atleast_1d(dn), np.atleast_2d(gn)
            ok = dn > self.checker.d_safe
            Qn, dn, gn, near = Qn[ok], dn[ok], gn[ok], near[ok]
            new_idx = self._insert(Qn, dn, gn, near)
            self.counters["iterations"] = it
            self.counters["nodes"] = len(self.nodes)
            # solution check
            if new_idx:
                hit = self._solution_check(np.asarray(new_idx), q_goal, tol, rng)
                if hit is not None:
                    node, curve = hit
                    return np.concatenate([self._path_to(node), curve]), True
        # no solution: the node closest to the goal, as an approximate path
        best = int(np.argmin(np.linalg.norm(self.nodes - q_goal, axis=1)))
        return self._path_to(best), False


class VariableStepRRTstar(DSRRTstar):
    """RRT* with only the paper's variable step (a baseline): no DS check; a solution is a tree
    node within the goal tolerance (goal-biased samples are reached exactly when the step allows)."""

    defaults = {k: v for k, v in DSRRTstar.defaults.items()
                if k not in ("ds_probability", "K", "dt", "ds_gain", "ds_speed", "alpha1", "rho", "ds_connect")}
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
