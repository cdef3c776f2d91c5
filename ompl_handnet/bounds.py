"""Exact lower bounds of the hand's point-to-group distances from bounding spheres: :class:`BodySpheres`.

Every collision body of :class:`~ompl_handnet.geometry.HandGeometry` lies inside its bounding sphere,
so ``|x - c_b(q)| - r_b - r_x`` never exceeds the true distance between body ``b`` and a sphere
obstacle ``(x, r_x)``. Posing the sphere centres needs only the joint frames: a batched forward
kinematics in numpy, about 30 µs for one configuration and 2 µs per configuration in batches (no
Pinocchio loop over configurations). The learned model uses these bounds to skip network rows that
cannot be a state's minimum (see :meth:`~ompl_handnet.learn.model.DistanceModel.min_distance`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from .geometry import HandGeometry

__all__ = ["BodySpheres", "SphereKinematics"]

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


class SphereKinematics(NamedTuple):
    """:meth:`BodySpheres.kinematics`: joint ``j``'s frame is its parent's times ``(R0[j], p0[j])`` times a
    rotation by ``q[q_index[j]]`` about the unit ``axis[j]`` (joint 0 is the fixed root, ``q_index`` -1);
    body ``m``'s sphere has its centre ``center[m]`` in joint ``body_joint[m]``'s frame."""

    parent: np.ndarray  # (nj,) int64
    R0: np.ndarray  # (nj, 3, 3)
    p0: np.ndarray  # (nj, 3) m
    axis: np.ndarray  # (nj, 3)
    q_index: np.ndarray  # (nj,) int64, canonical joint index
    body_joint: np.ndarray  # (M,) int64
    center: np.ndarray  # (M, 3) m
    radius: np.ndarray  # (M,) m
    body_group: np.ndarray  # (M,) int64, bodies in group order


class BodySpheres:
    """Bounding spheres of a hand's collision bodies and batched lower bounds of point distances.

    Parameters
    ----------
    geometry : HandGeometry

    Attributes
    ----------
    radius : (M,) bounding-sphere radius of each body (m)
    body_group : (M,) group index of each body
    """

    def __init__(self, geometry: HandGeometry):
        hand = geometry.hand
        model = hand.model
        nj = model.njoints
        self.hand = hand
        self._parent = np.array(model.parents, dtype=np.int64)
        self._R0 = np.stack([model.jointPlacements[j].rotation for j in range(nj)])
        self._p0 = np.stack([model.jointPlacements[j].translation for j in range(nj)])
        axes = np.zeros((nj, 3))
        q_index = np.full(nj, -1, dtype=np.int64)
        canonical = {n: i for i, n in enumerate(hand.joint_names)}
        for j in range(1, nj):
            kind = model.joints[j].shortname()
            if kind == "JointModelRevoluteUnaligned":
                axes[j] = np.asarray(model.joints[j].extract().axis, dtype=float)
            elif kind in _AXES:
                axes[j] = _AXES[kind]
            else:
                raise ValueError(f"{hand.name}: joint {model.names[j]!r} is a {kind}; BodySpheres handles revolute joints only")
            q_index[j] = canonical[model.names[j]]
        a = axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
        K = np.zeros((nj, 3, 3))  # skew matrices of the unit axes
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        K -= K.transpose(0, 2, 1)
        depth = np.zeros(nj, dtype=np.int64)
        for j in range(1, nj):
            depth[j] = depth[self._parent[j]] + 1

        bodies = geometry.bodies
        P = geometry.body_placement  # body (link) frame in its joint's frame
        centers = np.stack([b.center for b in bodies])
        self._center = np.einsum("mij,mj->mi", P[:, :3, :3], centers) + P[:, :3, 3]  # in the joint frame
        self._axis, self._q_index, self._body_joint = a, q_index, np.asarray(geometry.body_joint, dtype=np.int64)
        self.radius = np.array([b.radius for b in bodies])
        self.body_group = geometry.body_group
        if np.any(np.diff(self.body_group) < 0):
            raise ValueError("HandGeometry bodies must be in group order")
        self._group_start = np.flatnonzero(np.r_[True, np.diff(self.body_group) != 0])
        self.n_groups = len(hand.groups)
        if len(self._group_start) != self.n_groups:
            raise ValueError("every group needs at least one collision body")

        # Centres are carried from their joint's frame to the root, one tree level per step, every
        # body below that level at once. Through joint j (placement R0, p0; axis a; angle t), by
        # Rodrigues:  v <- cos t (R0 - R0 a a^T) v + sin t R0 K v + R0 a a^T v + p0,
        # the three matrices stacked into one (9, 3) block per body. The bodies are kept deepest
        # first, so that the bodies a level moves are a leading slice (no gather, no scatter).
        body_depth = depth[geometry.body_joint]
        self._order = np.argsort(-body_depth, kind="stable")
        self._unorder = np.argsort(self._order)
        self._steps = []
        for level in range(depth.max(), 0, -1):
            W, offset, col = [], [], []
            for m in self._order[body_depth[self._order] >= level]:  # set-up only
                j = geometry.body_joint[m]
                while depth[j] > level:
                    j = self._parent[j]
                R0, axis = self._R0[j], a[j][:, None]
                A3 = R0 @ axis @ axis.T
                W.append(np.concatenate([R0 - A3, R0 @ K[j], A3]))
                offset.append(self._p0[j][:, None])
                col.append(q_index[j])
            self._steps.append((len(W), np.stack(W), np.stack(offset), np.array(col)))

    def kinematics(self) -> "SphereKinematics":
        """The tree and the spheres as plain arrays (Pinocchio's joint order; joints after their parents),
        for code that poses the centres itself (the compiled small-batch path)."""
        return SphereKinematics(self._parent, self._R0, self._p0, self._axis, self._q_index, self._body_joint,
                                self._center, self.radius, np.asarray(self.body_group, dtype=np.int64))

    def _consts(self, like):
        """The set-up arrays as numpy float64, or as torch tensors in ``like``'s dtype and device."""
        if isinstance(like, np.ndarray):
            return self._center[self._order], self._steps, self.radius
        key = (like.dtype, like.device)
        cache = self.__dict__.setdefault("_torch_consts", {})
        if key not in cache:
            t = lambda a: torch.as_tensor(a, dtype=like.dtype, device=like.device)
            cache[key] = (t(self._center[self._order]),
                          [(n, t(W), t(o), torch.as_tensor(c, device=like.device)) for n, W, o, c in self._steps],
                          t(self.radius))
        return cache[key]

    def centers(self, Q):
        """World centres ``(M, 3, B)`` of the bodies' bounding spheres (m) for configurations ``Q``
        ``(B, dof)`` (canonical order, rad): numpy float64, or a torch tensor in ``Q``'s dtype and device."""
        Q = Q if isinstance(Q, torch.Tensor) else np.asarray(Q, dtype=np.float64)
        center, steps, _ = self._consts(Q)
        Qt = Q.T[:, None, :]  # (dof, 1, B)
        if _is_torch(Q):
            cos, sin, V = Qt.cos(), Qt.sin(), center[:, :, None].repeat(1, 1, len(Q))
        else:
            cos, sin, V = np.cos(Qt), np.sin(Qt), np.repeat(center[:, :, None], len(Q), axis=2)  # V: (M, 3, B)
        for n, W, offset, col in steps:  # a loop over the tree's depth (the Allegro: 4)
            Y = W @ V[:n]  # (n, 9, B)
            V[:n] = cos[col] * Y[:, 0:3] + sin[col] * Y[:, 3:6] + Y[:, 6:9] + offset
        return V[self._unorder]

    #: allowance (m) for the rounding of sphere centres posed in torch float32 (~1e-7 m), subtracted
    #: from their bounds (the distances themselves are computed in float64)
    float32_margin = 1e-5
    #: states per piece in :meth:`point_lower_bounds` (10,000 states: 6 ms; 100,000 at once: 180 ms)
    chunk_states = 8192

    def point_lower_bounds(self, Q, X, radii=None):
        """Lower bounds ``(B, N, G)`` (m) of the signed distance between each group and each point
        ``X`` ``(N, 3)`` or ``(B, N, 3)`` (minus ``radii`` ``(N,)``: sphere obstacles).

        Never above the exact distance (a penetration gives a bound below its negative depth).
        numpy in: float64 numpy out. A torch ``Q`` (any device; ``X`` a tensor or array): a tensor
        in ``Q``'s dtype, lowered by :attr:`float32_margin` when ``Q`` is not float64."""
        if len(Q) > self.chunk_states:  # in cache-sized pieces: the temporaries grow with B x bodies
            cut = lambda a, s: a if np.ndim(a) == 2 else a[s : s + self.chunk_states]
            parts = [self.point_lower_bounds(Q[s : s + self.chunk_states], cut(X, s), radii)
                     for s in range(0, len(Q), self.chunk_states)]
            return torch.cat(parts) if _is_torch(Q) else np.concatenate(parts)
        th = _is_torch(Q)
        c = self.centers(Q)  # (M, 3, B)
        if th:
            X = X.to(c) if _is_torch(X) else torch.as_tensor(np.array(X, dtype=np.float64), dtype=c.dtype, device=c.device)
            eps, radius = torch.finfo(c.dtype).eps, torch.as_tensor(self.radius, dtype=c.dtype, device=c.device)
        else:
            X = np.asarray(X, dtype=np.float64)
            eps, radius = np.finfo(np.float64).eps, self.radius
        if X.ndim == 2:  # shared points: |x - c|^2 = |x|^2 - 2 c.x + |c|^2 as one matrix product
            sq = (X * X).sum(1) - 2.0 * (c.transpose(1, 2) if th else c.transpose(0, 2, 1)) @ X.T + (c * c).sum(1)[:, :, None]
        else:  # (M, B, N)
            sq = sum((X[None, :, :, k] - c[:, k, :, None]) ** 2 for k in range(3))
        if X.shape[-2] and len(Q):  # sq's rounding stays below 8 eps (|x| + |c|)^2 (norms <= sqrt(3) x the
            s = float(abs(X).max()) + float(abs(c).max())  # largest coordinates): taking it off keeps
            sq = sq - 24.0 * eps * s * s  # the square root a lower bound in float32 too
        if th:
            lb = sq.clamp_min(0.0).sqrt() - radius[:, None, None]
            ends = [*self._group_start[1:], len(self.radius)]
            lb = torch.stack([lb[a:b].amin(0) for a, b in zip(self._group_start, ends)], dim=-1)  # (B, N, G)
            if c.dtype != torch.float64:  # the float32 centres' rounding
                lb = lb - self.float32_margin
            if radii is not None:
                lb = lb - torch.as_tensor(np.broadcast_to(np.asarray(radii, dtype=np.float64), (lb.shape[1],)).copy(),
                                          dtype=lb.dtype, device=lb.device)[None, :, None]
            return lb
        lb = np.sqrt(np.maximum(sq, 0.0)) - radius[:, None, None]
        lb = np.minimum.reduceat(lb, self._group_start, axis=0).transpose(1, 2, 0)  # (B, N, G)
        if radii is not None:
            lb = lb - np.broadcast_to(np.asarray(radii, dtype=np.float64), (lb.shape[1],))[None, :, None]
        return lb

def _is_torch(a) -> bool:
    return isinstance(a, torch.Tensor)
