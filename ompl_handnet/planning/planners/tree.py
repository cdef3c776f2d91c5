"""The RRT* tree of the tree planners: per-node data in one container (OMPL's ``Motion``, as arrays).

A :class:`Tree` is a struct of arrays with capacity doubling: the configuration, parent, cost from
the root, learned distance and gradient of each node, and the clearance of its edge to its parent.
The fields are views of the first ``len(tree)`` rows, so ``tree.cost[idx] = ...`` writes through;
nodes are appended in batches (:meth:`Tree.add`), never one array at a time.
"""
from __future__ import annotations

import numpy as np

__all__ = ["Tree", "Columns", "distance_matrix"]


def distance_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(n, m)`` (rad) between the rows of ``A`` ``(n, dim)`` and ``B`` ``(m, dim)``
    as ``|a|^2 + |b|^2 - 2 a.b``: one BLAS product instead of an ``(n, m, dim)`` temporary (64 samples
    against a 1,000 / 4,000-node 16-D tree: 0.54 / 1.13 ms against 12.5 / 28.6 ms). The rounding of the squares (~1e-15 of
    ``|a|^2``) puts coincident rows up to ~1e-7 apart; the trees only compare and add these
    distances, where that is far below any step (0.1-0.5 rad)."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    D2 = np.einsum("ij,ij->i", A, A)[:, None] + np.einsum("ij,ij->i", B, B)[None] - 2.0 * (A @ B.T)
    return np.sqrt(np.maximum(D2, 0.0, out=D2), out=D2)


class Columns:
    """Named per-row arrays of one length, grown together with capacity doubling (a struct of arrays).

    ``fields``: ``{name: (width or None, dtype, fill)}``; a field with a width is ``(n, width)``. Each
    field reads as a view of the first ``len(self)`` rows (``self.cost``), so writes go through.
    """

    def __init__(self, fields: dict, capacity: int = 256):
        self._fields = fields
        self._n = 0
        self._cap = max(1, int(capacity))
        self._cols = {k: self._empty(k, self._cap) for k in fields}

    def _empty(self, name: str, rows: int) -> np.ndarray:
        width, dtype, fill = self._fields[name]
        return np.full((rows,) if width is None else (rows, width), fill, dtype=dtype)

    def __len__(self) -> int:
        return self._n

    def __getattr__(self, name: str):
        cols = self.__dict__.get("_cols")
        if cols is not None and name in cols:
            return cols[name][: self._n]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def append(self, **values) -> np.ndarray:
        """Append rows (every field given, each with the same number of rows); returns their indices."""
        m = len(next(iter(values.values())))
        if values.keys() != self._cols.keys():
            raise ValueError(f"append needs exactly the fields {sorted(self._cols)}, got {sorted(values)}")
        if self._n + m > self._cap:
            cap = self._cap
            while cap < self._n + m:
                cap *= 2
            self._cols = {k: np.concatenate([c, self._empty(k, cap - self._cap)]) for k, c in self._cols.items()}
            self._cap = cap
        for k, v in values.items():
            self._cols[k][self._n : self._n + m] = v
        self._n += m
        return np.arange(self._n - m, self._n)

    def clear(self) -> None:
        self._n = 0

    def keep_rows(self, mask: np.ndarray) -> np.ndarray:
        """Keep only the rows where ``mask`` ``(n,)``, in order; returns each old row's new index
        ``(n,)``, -1 where dropped."""
        old = np.flatnonzero(mask)
        remap = np.full(self._n, -1, dtype=np.int64)
        remap[old] = np.arange(len(old))
        for c in self._cols.values():
            c[: len(old)] = c[old]
        self._n = len(old)
        return remap


class Tree(Columns):
    """A rooted tree of ``dim``-dimensional configurations.

    Fields (views of the first ``len(tree)`` rows)
    ------
    q : (n, dim) node configurations (reduced state, rad)
    parent : (n,) int, -1 for the root and for detached subtrees' roots
    cost : (n,) path length (rad) from the root; inf when detached
    d : (n,) learned distance (m), or a lower bound of it (the online update lowers it by the
        obstacles' motion instead of querying)
    grad : (n, dim) its gradient (m/rad), as last evaluated
    edge_d : (n,) clearance (m) of the edge to the parent: a lower bound; inf at a root, NaN unknown
    cut_parent : (n,) int, the parent a detached subtree's root had when its edge was cut (-1: none)
    cut_ub : (n,) an upper bound (m) of that edge's clearance (the online update raises it by the
        obstacles' motion; -inf: never worth re-checking)
    """

    def __init__(self, dim: int, capacity: int = 256):
        super().__init__({"q": (int(dim), float, 0.0), "parent": (None, np.int64, -1), "cost": (None, float, np.inf),
                          "d": (None, float, np.nan), "grad": (int(dim), float, 0.0), "edge_d": (None, float, np.inf),
                          "cut_parent": (None, np.int64, -1), "cut_ub": (None, float, -np.inf)},
                         capacity)
        self.dim = int(dim)
        self.root = 0

    # -------------------------------------------------------------- growth
    def reset(self, q0: np.ndarray, d0: float, g0: np.ndarray) -> None:
        """Only the root ``q0`` ``(dim,)`` (distance ``d0`` m, gradient ``g0`` ``(dim,)``), cost 0."""
        self.clear()
        self.root = 0
        self.add(q0[None], np.array([-1]), np.array([0.0]), np.array([d0]), np.reshape(g0, (1, -1)), np.array([np.inf]))

    def add(self, q: np.ndarray, parent: np.ndarray, cost: np.ndarray, d: np.ndarray, grad: np.ndarray,
            edge_d: np.ndarray) -> np.ndarray:
        """Append ``m`` nodes (``q`` ``(m, dim)``, the others ``(m,)`` or ``(m, dim)``); returns their indices."""
        m = len(q)
        return self.append(q=q, parent=parent, cost=cost, d=d, grad=grad, edge_d=edge_d,
                           cut_parent=np.full(m, -1), cut_ub=np.full(m, -np.inf))

    # -------------------------------------------------------------- structure
    def path_indices(self, i: int) -> list[int]:
        """The nodes from the root of ``i``'s subtree to ``i``."""
        out, parent = [], self.parent
        while i >= 0:
            out.append(int(i))
            i = parent[i]
        return out[::-1]

    def path(self, i: int) -> np.ndarray:
        """``(K, dim)`` configurations from the root to node ``i``."""
        return self.q[self.path_indices(i)]

    def is_ancestor(self, a: int, i: int) -> bool:
        """``a`` lies on the path from the root to ``i`` (``i`` itself included)."""
        parent = self.parent
        while i >= 0 and i != a:
            i = parent[i]
        return i == a

    def propagate(self, i: int, delta: float) -> None:
        """Add ``delta`` to the cost of ``i`` and of all its descendants (after a rewiring)."""
        stack, parent, cost = [i], self.parent, self.cost
        while stack:
            k = stack.pop()
            cost[k] += delta
            stack.extend(np.flatnonzero(parent == k).tolist())

    def recompute_costs(self) -> None:
        """Costs from the root, level by level (nodes cut off from the root get inf)."""
        q, parent = self.q, self.parent
        has = parent >= 0
        elen = np.zeros(len(self))
        elen[has] = np.linalg.norm(q[has] - q[parent[has]], axis=1)
        cost = np.full(len(self), np.inf)
        cost[self.root] = 0.0
        frontier = np.array([self.root])
        while len(frontier):
            ch = np.flatnonzero(np.isin(parent, frontier))
            cost[ch] = cost[parent[ch]] + elen[ch]
            frontier = ch
        self.cost[:] = cost

    def cut(self, idx: np.ndarray, ub=-np.inf) -> None:
        """Detach nodes ``idx`` from their parents (each becomes a detached subtree's root); each
        remembers its parent and ``ub`` (m, scalar or per node), an upper bound of the cut edge's
        clearance, for the edge to be re-checked once the obstacles' motion may have freed it. Costs
        are not recomputed (call :meth:`recompute_costs`)."""
        idx = np.asarray(idx, dtype=np.int64)
        self.cut_parent[idx] = self.parent[idx]
        self.cut_ub[idx] = ub
        self.parent[idx] = -1
        self.edge_d[idx] = np.inf

    def hang(self, b: int, a: int, edge_d: float) -> None:
        """Hang the detached subtree that holds node ``b`` from node ``a`` by the edge ``a -> b``
        (clearance ``edge_d`` m): ``b`` becomes that subtree's root first (the edges on its path to
        the old subtree root reverse, each keeping its clearance). Costs are not recomputed (call
        :meth:`recompute_costs`)."""
        chain = self.path_indices(b)  # the subtree's root ... b
        if chain[0] == self.root:
            raise ValueError(f"node {b} is connected to the root: only a detached subtree can be hung")
        parent, edge = self.parent, self.edge_d
        old = edge[chain[1:]].copy()
        parent[chain[:-1]], edge[chain[:-1]] = chain[1:], old  # each node's parent: the next one towards b
        parent[b], edge[b] = a, edge_d

    def keep(self, mask: np.ndarray) -> np.ndarray:
        """Keep only the nodes where ``mask`` ``(n,)`` (the root among them); a kept node whose parent
        is dropped becomes a detached subtree's root. Returns each old node's new index ``(n,)``, -1
        where dropped."""
        if not mask[self.root]:
            raise ValueError("the root must be kept")
        remap = self.keep_rows(mask)
        parent, former = self.parent, self.cut_parent
        has = parent >= 0
        parent[has] = remap[parent[has]]
        self.edge_d[parent < 0] = np.inf
        had = former >= 0
        former[had] = remap[former[had]]  # dropped: -1
        self.root = int(remap[self.root])
        return remap

    def reroot(self, c: int) -> None:
        """Make ``c`` the root. A child of the root: the edge between them is reversed. Any other node
        (the robot went on along a plan whose tree path the obstacles cut): ``c`` leaves its parent
        and the old root hangs from it by an edge of unknown clearance (NaN: checked when a plan
        uses it)."""
        old = self.root
        if c == old:
            return
        self.parent[old], self.edge_d[old] = c, self.edge_d[c] if self.parent[c] == old else np.nan
        self.parent[c], self.edge_d[c] = -1, np.inf
        self.root = c
        self.recompute_costs()
