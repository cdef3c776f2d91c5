"""The roadmap of DynamicPRMstar: nodes and edges in one container, each a struct of arrays.

Nodes (configuration, learned distance) grow with capacity doubling; the fields are views of the
first ``len(roadmap)`` rows, so ``roadmap.q[idx] = ...`` writes through. Edges are undirected, kept
sorted by their key ``i * KEY + j`` (``i < j``) with, per edge, a clearance bound and whether its
coarse screening passed; they change together, through the methods here only.
"""
from __future__ import annotations

import numpy as np

from .tree import Columns

__all__ = ["Roadmap", "KEY"]

KEY = np.int64(1 << 31)  #: edge (i, j), i < j  ->  i * KEY + j


class Roadmap:
    """A graph of ``dim``-dimensional configurations.

    Nodes: ``q`` ``(n, dim)`` (reduced states, rad), ``d`` ``(n,)`` learned distance (m).
    Edges, sorted by ``keys`` ``(m,)``: ``edge_d`` ``(m,)`` clearance bound (m; a lower bound if the edge
    is valid, an upper bound if not, NaN unchecked) and ``coarse`` ``(m,)`` (an unchecked edge whose
    coarse screening passed).
    """

    def __init__(self, dim: int, capacity: int = 256):
        self.dim = int(dim)
        self._nodes = Columns({"q": (self.dim, float, 0.0), "d": (None, float, np.nan)}, capacity)
        self.keys = np.zeros(0, dtype=np.int64)
        self.edge_d = np.zeros(0)
        self.coarse = np.zeros(0, dtype=bool)

    # -------------------------------------------------------------- nodes
    def __len__(self) -> int:
        return len(self._nodes)

    @property
    def q(self) -> np.ndarray:
        return self._nodes.q

    @property
    def d(self) -> np.ndarray:
        return self._nodes.d

    def add_nodes(self, q: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Append nodes ``q`` ``(k, dim)`` with distances ``d`` ``(k,)``; returns their indices."""
        return self._nodes.append(q=q, d=d)

    # -------------------------------------------------------------- edges
    @property
    def ends(self) -> tuple[np.ndarray, np.ndarray]:
        """``(i, j)`` ``(m,)`` each: the edges' end nodes, ``i < j``."""
        return self.keys // KEY, self.keys % KEY

    def set_edges(self, i: np.ndarray, j: np.ndarray) -> None:
        """The edge set becomes ``{(i[k], j[k])}`` (either order; duplicates merged). Edges already
        present keep their bound and screening; new ones are unchecked (NaN)."""
        keys = np.unique(np.minimum(i, j) * KEY + np.maximum(i, j))
        ed = np.full(len(keys), np.nan)
        coarse = np.zeros(len(keys), dtype=bool)
        if len(self.keys):
            pos = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
            known = self.keys[pos] == keys
            ed[known] = self.edge_d[pos[known]]
            coarse[known] = self.coarse[pos[known]]
        self.keys, self.edge_d, self.coarse = keys, ed, coarse

    def drop_edges_of(self, nodes: np.ndarray) -> None:
        """Remove every edge at one of ``nodes``."""
        if len(nodes) == 0 or len(self.keys) == 0:
            return
        i, j = self.ends
        keep = ~(np.isin(i, nodes) | np.isin(j, nodes))
        self.keys, self.edge_d, self.coarse = self.keys[keep], self.edge_d[keep], self.coarse[keep]
