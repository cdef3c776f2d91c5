"""Dynamic PRM* (the paper's dynamic PRM*): a batched PRM* whose nodes follow the collision boundary.

Roadmap: ``n_samples`` uniform samples per round, each connected to its ``k = ceil(k_scale e (1 + 1/d)
log n)`` nearest neighbours (PRM*'s k; torch ``cdist``/``topk``). Edges are checked lazily, like OMPL's
LazyPRM*: the shortest path over the edges not known to be invalid is found (Dijkstra,
``scipy.sparse.csgraph``), its unchecked edges are checked in one batched query, and the search repeats
until a path is entirely valid or none is left. Nodes within ``update_band`` of the boundary are moved by the paper's Eq. (PRM_node_update),

    q <- q - beta1 (d(q) - beta2 d_safe + ∂d/∂x · δx) ∇d / ‖∇d‖²

for ``update_iterations`` batched steps: nodes in collision are pushed out to ``beta2 d_safe``, nodes
close to it are pulled in (shorter paths hug the obstacles). ``δx`` is the obstacles' predicted
motion over ``lookahead`` seconds (the scene's velocity estimate; the paper's ``−∂d/∂x δx`` is the
same term with δx the hand's motion relative to the obstacles). Start and goal are joined to their k
nearest free nodes (lazily as well).

Online: :meth:`DynamicPRMstar.update` re-evaluates every node in one batch, pushes out the nodes the
obstacles came too close to,
marks as unchecked only the edges whose validity the obstacles' motion can have changed (a checked
edge keeps a bound of its clearance: a lower bound if it was valid, an upper bound if not, moved by
``lipschitz`` x the largest obstacle displacement; see :mod:`~ompl_handnet.planning.planners.dsrrtstar`)
and the edges of moved nodes, and rebuilds the k-NN graph; :meth:`DynamicPRMstar.query` returns the shortest valid path.
:meth:`DynamicPRMstar.step` moves the robot along a plan it keeps while that stays valid and not much
longer than the shortest path (``plan_hysteresis``), never back through a node it has passed.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ...learn.threads import small_batch_threads
from ...validation import as_number
from ..ds import evasive_velocity
from ..sliding import node_update
from ..verify import path_length
from .base import CONTROL_PERIOD_S, HandPlanner, StepResult, follow_path
from .roadmap import KEY, Roadmap
from .settings import TIGHTEN_HELP, OnlineSettings, param

__all__ = ["DynamicPRMstar", "DynamicPRMstarSettings"]

_CHUNK_S = 0.05  # seconds of sample checking between two polls of the termination condition
_FIRST_CHUNK = 32  # samples checked before the checker's speed is known


@dataclass(frozen=True, kw_only=True)
class DynamicPRMstarSettings(OnlineSettings):
    """DynamicPRMstar's parameters.

    ``coarse_points``: on the 16-D problem 80 % of the edges the lazy search checked were invalid, and
    the midpoint finds 79 % of those (3 points 95 %), so the search needs a few rounds instead of
    about a hundred. Measured on the 16-D problem (median of 20 seeds static / of 2 runs x 100 online
    steps): 1 point 0.11 s / 28 ms, 3 points 0.10 s / 42 ms, 0 (off) 0.21 s / 58 ms.
    ``online_speed`` 6 rad/s, as DSRRTstar's (chosen on the dynamic16 train split: the goal in 42 of
    50 runs at 4 rad/s, 49 at 6; 7 rad/s is the Allegro's joint velocity limit, which the safety
    filter and the evasive command need room above); at 1 rad/s the robot reached the goal within
    the 2 s horizon of 0 of 10 dynamic16 problems.
    ``n_samples`` 32 (the paper's 200 a round: the suites' train splits solved as often, 2.3x slower
    at the median) and ``online_samples`` 200 (the online loop's coverage is the roadmap): chosen on
    the train splits, docs/planners.md ("Round size").
    ``plan_hysteresis`` 0.25 (chosen on the dynamic16 train split: 49/50 goals, median 144 steps to
    the goal; 0.5: 49/50, 154 steps; the step's shortest path, with the passed-node rule: 48/50), docs/planners.md
    ("The robot keeps its plan").
    ``tighten`` true: a static solve's exact path is tightened on the learned distance before it is
    published (:func:`~ompl_handnet.planning.tighten.tighten_path`; on the 16-D train splits
    1.07-1.09x the straight line against RRTConnect's simplified 1.5x, 10-33 ms more a solve;
    docs/planners.md "Path tightening"). The online loop follows the roadmap, not that path.
    """

    tighten: bool = param(True, TIGHTEN_HELP)

    n_samples: int = param(32, "samples per round; rounds repeat until a path is found or the termination "
                           "condition holds", low=1)
    online_samples: int = param(200, "the roadmap's size for the online loop (the paper's): the first update() "
                                "after a solve adds samples up to it", low=0)
    max_samples: int = param(4000, "the roadmap's budget: reached without a path, it doubles, so only the "
                             "termination condition ends a solve", low=1)
    beta1: float = param(0.5, "node-update step (0 < beta1 < 1)", low=0.0, open_low=True, high=1.0)
    beta2: float = param(2.0, "nodes settle at beta2 * d_safe", low=1.0, open_low=True)
    update_iterations: int = param(5, "batched node updates per round or scene change", low=0)
    update_band: float = param(0.015, "m, nodes closer than this to collision are updated (the learned distances "
                               "saturate at 16 mm: a wider band would drag every node along a flat function)", low=0.0)
    max_step: float = param(0.1, "rad, largest move of a node per update step", low=0.0)
    node_tol: float = param(0.001, "m, a node is left alone when within this of its target distance", low=0.0)
    k_scale: float = param(1.0, "multiplies PRM*'s k", low=0.0, open_low=True)
    lookahead: float = param(0.02, "s, obstacle motion anticipated by the node update", low=0.0)
    coarse_points: int = param(1, "states per new edge (evenly spaced; 1: the midpoint) screened in one batch before "
                               "the lazy search; 0: off", low=0)
    plan_hysteresis: float = param(0.25, "online: the robot keeps following its plan while it is valid and at most "
                                   "1 + this times as long as the shortest path found at the step", low=0.0)
    escape_edges: int = param(4, "static solves, a start or goal the model refuses (admitted on the exact geometry): "
                              "it is joined to the roadmap only by up to this many edges out of the region decided "
                              "exactly, each checked in full and ending at a node the model accepts (none found: "
                              "to its nearest nodes); 0: to its nearest nodes", low=0)


class _Plan(NamedTuple):
    """The path a DynamicPRMstar robot follows online (:meth:`DynamicPRMstar._keep_plan`)."""

    states: np.ndarray  #: (K, dim) rad, from where the robot was when it was planned
    bounds: np.ndarray  #: (K - 1,) m, lower bounds of its segments' learned clearances
    target: np.ndarray  #: (dim,) rad, the state on it the robot was sent to (before the safety filter)
    ahead: float  #: rad, the distance along it to ``target``


class DynamicPRMstar(HandPlanner):
    """Dynamic PRM*. Parameters: :class:`DynamicPRMstarSettings`; online: :meth:`update`, :meth:`step`
    (the :class:`~ompl_handnet.planning.planners.base.OnlinePlanner` protocol) and :meth:`query`."""

    Settings = DynamicPRMstarSettings
    #: the lazy search returns a path only once every edge on it was checked in full
    checks_own_paths = True
    roadmap: Roadmap | None = None

    def clear(self):
        super().clear()
        self.roadmap = None

    @property
    def nodes(self) -> np.ndarray | None:
        """``(n, dim)`` the roadmap's configurations (None before a solve)."""
        return None if self.roadmap is None else self.roadmap.q

    # -------------------------------------------------------------- roadmap
    def _reset(self) -> None:
        self.roadmap = Roadmap(self.space.dim)
        self._rng = np.random.default_rng(self.settings.seed)
        self._per_state = None  # measured seconds per added sample (checking and node update)
        self._escapes = (None, None)  # their node indices were this roadmap's
        self._plan = None
        self.snapshot_scene(self.checker.scene)

    def _k(self, n: int) -> int:
        return max(1, int(np.ceil(self.settings.k_scale * np.e * (1.0 + 1.0 / self.space.dim) * np.log(max(n, 2)))))

    def _knn(self, P: np.ndarray, Q: np.ndarray, k: int, exclude_self: bool) -> np.ndarray:
        """Indices ``(len(P), k)`` of each row of P's k nearest rows of Q (torch cdist/topk, in chunks)."""
        k = min(k, len(Q) - int(exclude_self))
        if k <= 0:
            return np.zeros((len(P), 0), dtype=np.int64)
        Qt = torch.from_numpy(Q).float()
        out = []
        with small_batch_threads(len(P)):  # a roadmap-sized cdist on 2 busy threads took 8 ms instead of 0.3
            for c in range(0, len(P), 1024):
                D = torch.cdist(torch.from_numpy(P[c : c + 1024]).float(), Qt)
                if exclude_self:
                    D[torch.arange(len(D)), torch.arange(c, c + len(D))] = float("inf")
                out.append(torch.topk(D, k, dim=1, largest=False).indices.numpy())
        return np.concatenate(out).astype(np.int64)

    def _settle(self, idx: np.ndarray) -> np.ndarray:
        """The node update on nodes ``idx`` (batched, ``update_iterations`` steps); returns the nodes moved."""
        s, rm = self.settings, self.roadmap
        target = s.beta2 * self.checker.d_safe
        sc = self.checker.scene
        moving = not sc.empty and np.abs(sc.velocity).max(initial=0.0) > 0
        has_px = moving and hasattr(self.checker, "distances_and_point_gradients")
        moved = np.zeros(len(rm), dtype=bool)
        for it in range(s.update_iterations):
            if len(idx) == 0 or (it and self._stop()):
                break
            if has_px:
                d, g, gx = self.checker.distances_and_point_gradients(rm.q[idx])
                dx = np.einsum("bnk,nk->b", gx, sc.displacement(s.lookahead))
            else:
                d, g = self.checker.distances_and_gradients(rm.q[idx])
                dx = np.zeros(len(idx))
            d, g = np.atleast_1d(d), np.atleast_2d(g)
            rm.d[idx] = d
            act = (d < s.update_band) & (np.abs(d + dx - target) > s.node_tol)
            idx, d, g, dx = idx[act], d[act], g[act], dx[act]
            if len(idx) == 0:
                break
            # predicted distance d + ∂d/∂x δx is driven to the target
            rm.q[idx] = np.clip(node_update(rm.q[idx], d, g, target, s.beta1, dx_term=-dx, max_step=s.max_step),
                                self.space.lower, self.space.upper)
            moved[idx] = True
        m = np.flatnonzero(moved)
        if len(m):
            rm.d[m] = self._node_distances(rm.q[m])
        return m

    def _node_distances(self, Q: np.ndarray) -> np.ndarray:
        """The nodes' learned distances ``(B,)`` (m), raised above d_safe where the checker's decision
        admits the state (:meth:`~.base.HandPlanner.admit`; on regrasp8 the fixed fingers' learned
        distance to the held rod is below d_safe in every configuration, which ``isValid`` admits)."""
        return self.admit(Q, np.atleast_1d(self.checker.distances(Q)))[1]

    def _add_samples(self, n: int) -> None:
        """Draw ``n`` samples and add them in chunks of about :data:`_CHUNK_S` seconds of checking each,
        polling the termination condition between chunks: with a slow checker (exact: ms per state, its
        gradient by finite differences) one round of 200 took seconds past a 0.5 s limit. Samples are drawn
        at once, so the roadmap does not depend on the chunking; those not reached are dropped."""
        S = self._rng.uniform(self.space.lower, self.space.upper, size=(n, self.space.dim))
        done = 0
        while done < n and not (done and self._stop()):
            left = n - done
            c = min(left, _FIRST_CHUNK) if self._per_state is None else int(np.clip(_CHUNK_S / self._per_state, 1, left))
            t0 = time.perf_counter()
            d = self._node_distances(S[done : done + c])
            new = self.roadmap.add_nodes(S[done : done + c], d)
            self._settle(new[d < self.settings.update_band])
            self._per_state = (time.perf_counter() - t0) / c
            done += c

    def _connect(self) -> None:
        """Rebuild the k-NN graph. Edges already in the roadmap keep their clearance bound; new ones are
        unchecked (NaN)."""
        rm = self.roadmap
        n = len(rm)
        nbr = self._knn(rm.q, rm.q, self._k(n), exclude_self=True)
        rm.set_edges(np.repeat(np.arange(n), nbr.shape[1]), nbr.ravel())
        self.counters["edges"] = int(len(rm.keys))

    def _coarse_check(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """:meth:`~.base.HandPlanner.screen_edges` at ``coarse_points`` states per edge: an edge it puts
        at or below ``d_safe`` is dropped, one it passes is still checked in full before a path uses it."""
        return self.screen_edges(A, B, self.settings.coarse_points)

    def _require_roadmap(self) -> Roadmap:
        if self.roadmap is None:
            raise RuntimeError(f"{self.getName()}: call solve() first (it builds the roadmap)")
        return self.roadmap

    # -------------------------------------------------------------- queries
    def query(self, start, goal, max_rounds: int = 200) -> np.ndarray | None:
        """The shortest valid roadmap path ``(K, dim)`` from ``start`` to ``goal`` (reduced states, rad),
        or None. Start and goal are joined to their k nearest free nodes and to each other; edges are
        checked lazily (only those on candidate shortest paths, one batched query per round)."""
        return self._query(start, goal, max_rounds)[0]

    def _query(self, start, goal, max_rounds: int = 200) -> tuple[np.ndarray | None, np.ndarray | None]:
        """:meth:`query`'s path and the bounds (m) of its segments' clearances ``(K - 1,)`` (Nones)."""
        rm = self._require_roadmap()
        s = self.space.check(start, "start")[0][0]
        g = self.space.check(goal, "goal")[0][0]
        d_safe = self.checker.d_safe
        if not self.checker.valid(np.stack([s, g])).all():
            return None, None
        n = len(rm)
        P = np.vstack([rm.q, s, g])
        free = np.r_[rm.d > d_safe, True, True]
        fi = np.flatnonzero(free[:n])
        att = self._knn(np.stack([s, g]), rm.q[fi], self._k(n), exclude_self=False) if len(fi) else np.zeros((2, 0), int)
        esc = [self._escape_nodes(e, q) for e, q in enumerate((s, g))]
        # each endpoint to its k nearest free nodes, or only to its escape nodes by their checked edges;
        # straight to the other endpoint where neither has escape nodes
        links = [(fi[att[e]], np.nan) if esc[e] is None else (esc[e], np.nextafter(d_safe, np.inf)) for e in (0, 1)]
        direct = esc[0] is None and esc[1] is None
        tmp_a = np.r_[links[0][0], links[1][0], [n] * direct].astype(np.int64)
        tmp_b = np.r_[np.full(len(links[0][0]), n), np.full(len(links[1][0]), n + 1), [n + 1] * direct].astype(np.int64)
        ri, rj = rm.ends
        a, b = np.r_[ri, tmp_a], np.r_[rj, tmp_b]
        ed = np.r_[rm.edge_d, np.full(len(links[0][0]), links[0][1]), np.full(len(links[1][0]), links[1][1]),
                   [np.nan] * direct]
        ne = len(rm.keys)
        if self.settings.coarse_points > 0:  # eager coarse check of every new edge; the invalid ones keep their bound
            coarse = np.r_[rm.coarse, np.zeros(len(tmp_a), dtype=bool)]
            todo = np.flatnonzero(np.isnan(ed) & ~coarse & free[a] & free[b])
            if len(todo):
                dc = self._coarse_check(P[a[todo]], P[b[todo]])
                bad = dc <= d_safe
                ed[todo[bad]] = dc[bad]
                coarse[todo[~bad]] = True
                self.counters["edges_coarse"] = self.counters.get("edges_coarse", 0) + len(todo)
            rm.coarse = coarse[:ne]
        out = self._lazy_shortest_path(P, a, b, ed, free, max_rounds)
        rm.edge_d = ed[:ne]  # keep what was learned about roadmap edges
        return out

    _escapes: tuple = (None, None)  # per endpoint (start, goal): (its configuration, escape nodes, their states) or None

    def _escape_endpoints(self, q_start: np.ndarray, q_goal: np.ndarray) -> None:
        """For a static solve: each endpoint the model refuses (admitted on the exact geometry) gets
        up to ``escape_edges`` roadmap nodes joined to it by edges checked in full
        (:meth:`~.base.HandPlanner.escape_edges_from`), and :meth:`query` joins it to those alone. The
        edges the k-NN join gave it otherwise failed on their exact states near it, and the lazy
        search checked them again in every round (cloud16 train problem 19: 2 of 6 seeds solved in 5 s)."""
        self._escapes = (None, None)
        want, d_safe = self.settings.escape_edges, self.checker.d_safe
        if want == 0:
            return
        E = np.stack([q_start, q_goal])
        refused = np.atleast_1d(self.checker.distances(E)) <= d_safe
        out = []
        for e in (0, 1):
            if not refused[e] or not self.checker.valid(E[e][None])[0]:
                out.append(None)
                continue
            B, d, _ = self.escape_edges_from(E[e], want, E[1 - e], self._rng)
            self.counters["escape_edges"] = self.counters.get("escape_edges", 0) + len(B)
            out.append((E[e].copy(), self.roadmap.add_nodes(B, d), B.copy()) if len(B) else None)
        self._escapes = tuple(out)

    def _escape_nodes(self, e: int, q: np.ndarray) -> np.ndarray | None:
        """Endpoint ``e``'s (0 start, 1 goal) escape nodes where ``q`` is that endpoint and neither they
        nor the obstacles have moved since their edges were checked (never online), else None."""
        x = self._escapes[e]
        if x is None or self.online or not np.array_equal(x[0], q) or not np.array_equal(self.roadmap.q[x[1]], x[2]):
            return None
        # the solve's snapshot (_reset) is the scene they were checked in; update() takes a new one online only
        return x[1] if self.scene_shift(self.checker.scene) == 0 else None

    def _lazy_shortest_path(self, P: np.ndarray, a: np.ndarray, b: np.ndarray, ed: np.ndarray, free: np.ndarray,
                            max_rounds: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The shortest path from node ``n`` to ``n + 1`` (start, goal: the last two rows of ``P``) over
        the edges ``a[k] - b[k]`` not known to be invalid, checking its unchecked edges (``ed`` NaN;
        updated in place) in one batch per round until a path is entirely valid or none is left.
        Returns the path and its edges' bounds, or Nones."""
        d_safe, n = self.checker.d_safe, len(P) - 2
        w = np.maximum(np.linalg.norm(P[a] - P[b], axis=1), 1e-12)
        key = np.minimum(a, b) * KEY + np.maximum(a, b)  # unique: roadmap keys are, and start/goal edges are new
        # the graph once, over the edges not known to be invalid: both directions as CSR entries (a
        # directed search needs no symmetrised copy per round); an edge the search finds invalid gets
        # an infinite weight instead of a rebuilt graph
        ue = np.flatnonzero(free[a] & free[b] & ((ed > d_safe) | np.isnan(ed)))
        src, dst = np.r_[a[ue], b[ue]], np.r_[b[ue], a[ue]]
        order = np.lexsort((dst, src))
        entry_edge = np.r_[ue, ue][order]  # the edge of each CSR entry
        indptr = np.r_[0, np.cumsum(np.bincount(src, minlength=n + 2))]
        G = csr_matrix((w[entry_edge], dst[order], indptr), shape=(n + 2, n + 2))
        twin = np.empty(len(order), dtype=np.int64)  # the entry of the same edge the other way
        half = len(ue)
        pos = np.empty(len(order), dtype=np.int64)
        pos[order] = np.arange(len(order))
        twin[pos[:half]], twin[pos[half:]] = pos[half:], pos[:half]
        by_key = np.argsort(key[entry_edge])
        sorted_keys = key[entry_edge][by_key]
        for _ in range(max_rounds):
            if self._stop():
                break
            dist, pred = dijkstra(G, directed=True, indices=n, return_predecessors=True)
            if not np.isfinite(dist[n + 1]):
                break
            chain, v = [n + 1], n + 1
            while v != n:
                v = pred[v]
                chain.append(v)
            chain = np.array(chain[::-1])
            # the path's edges: its (min, max) pairs looked up among the graph's keys
            pk = np.minimum(chain[:-1], chain[1:]) * KEY + np.maximum(chain[:-1], chain[1:])
            entry = by_key[np.searchsorted(sorted_keys, pk)]  # one of the edge's two entries
            unknown = np.isnan(ed[entry_edge[entry]])
            todo = entry_edge[entry[unknown]]
            if len(todo) == 0:
                return P[chain], ed[entry_edge[entry]].copy()
            ed[todo] = self.edge_bounds(P[a[todo]], P[b[todo]])
            bad = entry[unknown][ed[todo] <= d_safe]
            G.data[bad] = G.data[twin[bad]] = np.inf
            self.counters["edges_checked"] = self.counters.get("edges_checked", 0) + len(todo)
        return None, None

    def update(self, scene) -> dict:
        """Re-evaluate the roadmap under a changed ``scene`` (incremental; see the module docstring).
        Returns counts: nodes moved, edges marked unchecked."""
        rm, s = self._require_roadmap(), self.settings
        t0 = time.perf_counter()
        self.online = True  # from now on edges keep their clearances (edge_bounds)
        shift = self.scene_shift(scene)
        self.checker.set_scene(scene)
        self.snapshot_scene(scene)
        grown = len(rm) < s.online_samples
        if grown:  # the static solve stopped at its first path: the roadmap grows to its online size once
            self._add_samples(s.online_samples - len(rm))
        rm.d[:] = self._node_distances(rm.q)
        d_safe = self.checker.d_safe
        # online, only the nodes the obstacles pushed below the target move (out): pulling others in
        # as well would re-open all their edges at every step
        moved = self._settle(np.flatnonzero(rm.d < s.beta2 * d_safe - s.node_tol))
        rm.drop_edges_of(moved)
        # a checked edge's clearance moves by at most lipschitz x shift: valid edges keep a lower
        # bound, invalid ones an upper bound; an edge is unchecked again once its bound crosses d_safe
        valid, invalid = rm.edge_d > d_safe, rm.edge_d <= d_safe
        rm.edge_d[valid] -= s.lipschitz * shift
        rm.edge_d[invalid] += s.lipschitz * shift
        if self._plan is not None:  # the plan the robot follows keeps lower bounds too (_keep_plan)
            self._plan = self._plan._replace(bounds=self._plan.bounds - s.lipschitz * shift)
        free = rm.d > d_safe
        a, b = rm.ends
        risky = ((valid & (rm.edge_d <= d_safe)) | (invalid & (rm.edge_d > d_safe))) & free[a] & free[b]
        rm.edge_d[risky] = np.nan  # unchecked again: query() checks those it needs
        rm.coarse[risky] = False  # and screens them again (unchecked edges that passed keep it:
        if len(moved) or grown:  # screening only discards, the full check before use decides); no node moved
            self._connect()  # and none added: the k-NN graph is the same
        a, b = rm.ends
        todo = np.flatnonzero(np.isnan(rm.edge_d) & free[a] & free[b])
        if len(todo):  # cheap enough: check them all now, so that query() needs few lazy rounds
            A, B = rm.q[a[todo]], rm.q[b[todo]]
            if self.edge_rows(A, B) <= s.eager_rows:
                rm.edge_d[todo] = self.edge_clearance(A, B)
        info = dict(moved=int(len(moved)), unchecked=int(risky.sum()), time_s=time.perf_counter() - t0)
        self.counters["updates"] = self.counters.get("updates", 0) + 1
        return info

    def step(self, q_actual, scene=None, dt: float = CONTROL_PERIOD_S) -> StepResult:
        """One control step from the robot's state ``q_actual`` ``(dim,)`` (rad): :meth:`update` when
        ``scene`` changed, :meth:`query` to the goal, and a waypoint ``online_speed * dt`` along the
        path; without a path, the evasive command of :func:`~ompl_handnet.planning.ds.evasive_velocity`."""
        t0 = time.perf_counter()
        self._require_roadmap()
        dt = as_number(dt, "dt", positive=True)
        self.online = True
        x, single = self.space.check(q_actual, "q_actual")
        if not single:
            raise ValueError(f"q_actual must be one state of shape ({self.space.dim},)")
        x = x[0]
        if scene is not None and (scene is not self.checker.scene or scene.version != self._stepped_version):
            self.update(scene)
        self._stepped_version = self.checker.scene.version
        path, bounds = self._query(x, self.q_goal)
        if path is not None:
            path, bounds = self._skip_passed(path, bounds)
        path, bounds = self._keep_plan(x, path, bounds)
        if path is None:
            self._plan = None
            v, w = self.command(x, evasive_velocity(x[None], self.checker)[0], dt)
            return StepResult(False, w, v, None, time.perf_counter() - t0, True)
        ahead = self.settings.online_speed * dt
        target = follow_path(x, path, ahead)
        v, w = self.command(x, (target - x) / dt, dt)  # w: target, or where the safety filter sends the robot
        self._plan = _Plan(path, bounds, target, ahead)
        return StepResult(True, w, v, path, time.perf_counter() - t0, True)

    _stepped_version = -1  # the scene version the last step saw
    _plan: "_Plan | None" = None  # the path the robot follows online

    def _skip_passed(self, path: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``path`` ``(K, dim)`` from the robot's state ``path[0]`` and its segments' clearance bounds
        ``bounds`` ``(K - 1,)`` without the nodes the robot has already passed: while the first node
        lies behind (the robot is on its way to the next one, ``(path[1] - path[0]) . (path[2] -
        path[1]) < 0``) and the straight edge to the next one is valid, the first is dropped. The
        robot is joined to its k nearest nodes, so the node it just passed stays its way in and the
        next one is often no neighbour: without this the robot went back to it and forward again at
        every step (dynamic16 seed 2, problems 0, 25 and 27: up to 1.2 s on the spot, 2 rad short of
        the goal, on a valid path)."""
        d_safe = self.checker.d_safe
        while len(path) > 2 and float((path[1] - path[0]) @ (path[2] - path[1])) < 0.0:
            c = self.edge_bounds(path[:1], path[2:3])[0]
            if not c > d_safe:
                break
            path, bounds = np.vstack([path[:1], path[2:]]), np.r_[c, bounds[2:]]
            self.counters["passed_nodes"] = self.counters.get("passed_nodes", 0) + 1
        return path, bounds

    def _keep_plan(self, x: np.ndarray, path: np.ndarray | None, bounds: np.ndarray | None
                   ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(path, bounds)`` the robot follows from ``x``: the rest of its plan (the last step's path
        from where it was commanded to) while that is valid and at most ``1 + plan_hysteresis``
        times the length of the new ``path`` (None: none found), else the new one. The plan's
        clearance bounds fall by ``lipschitz`` x the obstacles' motion at each update, and only the
        segments whose bound reaches ``d_safe`` are checked again (one batch). Without it the robot
        followed whichever path was shortest at the step, and a periodic obstacle that opened and
        closed a shorter one kept it wandering 1.3 rad from the goal (dynamic16 train 43)."""
        plan, self._plan = self._plan, None
        if plan is None:
            return path, bounds
        P, c, target, ahead = plan.states, plan.bounds, plan.target, plan.ahead
        if np.linalg.norm(x - target) > ahead:  # far from where it was sent: plan again
            return path, bounds
        arc = np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))
        i = int(np.searchsorted(arc, min(ahead, arc[-1]), side="right"))  # target lies on segment i
        if i + 1 >= len(P):
            return path, bounds
        old, oc = np.vstack([x[None], P[i + 1 :]]), np.array(c[i:], dtype=float)
        if not np.array_equal(x, target):  # off the plan (the safety filter, a robot's tracking error):
            oc[0] = np.nan  # a new first segment, not a piece of the plan's
        if path is not None:
            if path_length(old) > (1.0 + self.settings.plan_hysteresis) * path_length(path):
                return path, bounds
        d_safe = self.checker.d_safe
        redo = ~(oc > d_safe)  # NaN too
        if redo.any():
            oc[redo] = self.edge_bounds(old[:-1][redo], old[1:][redo])
            if not (oc > d_safe).all():
                return path, bounds
        self.counters["plan_kept"] = self.counters.get("plan_kept", 0) + 1
        return old, oc

    # -------------------------------------------------------------- static solve
    def _solve(self, q_start, q_goal, tol, ptc):
        self._reset()
        s = self.settings
        self.q_start, self.q_goal = q_start.copy(), q_goal.copy()
        self._escape_endpoints(q_start, q_goal)
        budget = s.max_samples
        while not ptc():
            if len(self.roadmap) >= budget:  # the sample budget never ends a solve: it grows (x2) until the ptc
                budget *= 2
                self.counters["budget_growths"] = self.counters.get("budget_growths", 0) + 1
            self._add_samples(min(s.n_samples, budget - len(self.roadmap)))
            self._connect()
            self.counters["nodes"] = len(self.roadmap)
            self.counters["rounds"] = self.counters.get("rounds", 0) + 1
            path = self.query(q_start, q_goal)  # polls self._stop between its lazy rounds
            if path is not None:
                return path, True
        return None, False
