"""Exact lower bounds of the hand's point-to-group distances from bounding volumes: :class:`BodySpheres`.

Every collision body of :class:`~ompl_handnet.geometry.HandGeometry` lies inside its bounding capsule
(a segment ``[a_b, b_b]`` and a radius ``R_b``; :func:`bounding_capsule`, a sphere when no capsule is
smaller), so ``dist(x, [a_b(q), b_b(q)]) - R_b - r_x`` never exceeds the true distance between body
``b`` and a sphere obstacle ``(x, r_x)``. The Allegro's finger links are about twice as long as they
are thick: their capsules' radii are 17 mm against bounding spheres of 31-38 mm, which halves the
point rows the learned model must evaluate (docs/models.md, "point rows pruned by exact bounds").
Posing the capsules' ends needs only the joint frames: a batched forward kinematics in numpy, about 30 µs for one configuration and 2 µs per configuration in batches (no
Pinocchio loop over configurations). The learned model uses these bounds to skip network rows that
cannot be a state's minimum (see :meth:`~ompl_handnet.learn.model.DistanceModel.min_distance`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from .geometry import HandGeometry

__all__ = ["BodySpheres", "SphereKinematics", "bounding_capsule", "point_segment_distances", "segment_distances",
           "tree_kinematics"]

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


class SphereKinematics(NamedTuple):
    """:meth:`BodySpheres.kinematics`: joint ``j``'s frame is its parent's times ``(R0[j], p0[j])`` times a
    rotation by ``q[q_index[j]]`` about the unit ``axis[j]`` (joint 0 is the fixed root, ``q_index`` -1);
    body ``m``'s bounding sphere has its centre ``center[m]`` in joint ``body_joint[m]``'s frame, its
    bounding capsule the segment ``segment[m]`` (two ends, same frame) and ``segment_radius[m]``."""

    parent: np.ndarray  # (nj,) int64
    R0: np.ndarray  # (nj, 3, 3)
    p0: np.ndarray  # (nj, 3) m
    axis: np.ndarray  # (nj, 3)
    q_index: np.ndarray  # (nj,) int64, canonical joint index
    body_joint: np.ndarray  # (M,) int64
    center: np.ndarray  # (M, 3) m
    radius: np.ndarray  # (M,) m
    body_group: np.ndarray  # (M,) int64, bodies in group order
    segment: np.ndarray  # (M, 2, 3) m
    segment_radius: np.ndarray  # (M,) m


def bounding_capsule(vertices: np.ndarray, center: np.ndarray, radius: float,
                     candidates: int = 24) -> tuple[np.ndarray, float]:
    """A capsule that contains every vertex (so their convex hull): the narrowest of the bounding
    sphere ``(center, radius)`` and capsules along the vertices' three principal axes.

    Along an axis, a radius ``R`` at least the vertices' largest distance from it fixes the shortest
    segment that holds them all; ``candidates`` radii between that distance and the sphere's are
    tried, and each capsule's radius is then the vertices' largest distance from its segment (which
    makes containment exact whatever the rounding of the fit), plus 1 nm.

    Returns
    -------
    ends : (2, 3) the segment's ends (m), equal for a sphere
    radius : m
    """
    V = np.asarray(vertices, dtype=np.float64)
    best = (np.stack([center, center]).astype(np.float64), float(radius))
    if len(V) < 2:
        return best
    mean = V.mean(0)
    for u in np.linalg.svd(V - mean, full_matrices=False)[2]:
        t = (V - mean) @ u
        rho = np.linalg.norm(V - mean - t[:, None] * u, axis=1)
        for R in np.linspace(rho.max(), max(rho.max(), radius), candidates):
            reach = np.sqrt(np.maximum(R * R - rho * rho, 0.0))
            t0, t1 = (t + reach).min(), (t - reach).max()
            if t0 > t1:  # a sphere on the axis holds them
                t0 = t1 = 0.5 * (t0 + t1)
            ends = np.stack([mean + t0 * u, mean + t1 * u])
            Rc = float(point_segment_distances(V, ends[0], ends[1]).max()) + 1e-9
            if Rc < best[1]:
                best = (ends, Rc)
    return best


def point_segment_distances(V: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances ``(V,)`` of the points ``V`` ``(V, n)`` from the segment ``[a, b]`` (``(n,)`` each) in any
    dimension: the capsules' set-up (3-D, m) and whether the robot lies on a tree edge (joint space, rad)."""
    s = b - a
    ss = float(s @ s)
    t = np.clip((V - a) @ s / ss, 0.0, 1.0) if ss > 0 else np.zeros(len(V))
    return np.linalg.norm(V - a - t[:, None] * s, axis=1)


#: allowance (m) subtracted from :func:`segment_distances`: the closest points' parameters are found in
#: float64 (near-parallel segments lose digits in the denominator; the distance along such a pair is
#: flat, so the error stays far below this)
SEGMENT_SLACK = 1e-7


def segment_distances(a1: np.ndarray, b1: np.ndarray, a2: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Lower bounds (m) of the distances between the segments ``[a1, b1]`` and ``[a2, b2]`` (``(..., 3)``
    each, broadcast; a segment whose ends coincide is a point): the distance of the closest points
    (Ericson, *Real-Time Collision Detection*, 5.1.9, vectorised) minus :data:`SEGMENT_SLACK`."""
    d1, d2, w = b1 - a1, b2 - a2, a1 - a2
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * w).sum(-1), (d2 * w).sum(-1)
    tiny = 1e-300
    pt1, pt2 = a > tiny, e > tiny  # not points
    den = a * e - b * b
    s = np.where(pt1 & pt2 & (den > tiny), np.clip((b * f - c * e) / np.where(den > tiny, den, 1.0), 0.0, 1.0), 0.0)
    t = np.where(pt2, (b * s + f) / np.where(pt2, e, 1.0), 0.0)
    # t outside [0, 1] (or segment 2 a point): t clamped, s the closest point of segment 1 to that end
    s = np.where(pt1 & ((t < 0.0) | ~pt2), np.clip(-c / np.where(pt1, a, 1.0), 0.0, 1.0),
                 np.where(pt1 & (t > 1.0), np.clip((b - c) / np.where(pt1, a, 1.0), 0.0, 1.0), s))
    t = np.where(pt1, np.clip(t, 0.0, 1.0), np.clip(f / np.where(pt2, e, 1.0), 0.0, 1.0) * pt2)
    gap = w + d1 * s[..., None] - d2 * t[..., None]
    return np.sqrt((gap * gap).sum(-1)) - SEGMENT_SLACK


def tree_kinematics(hand) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A hand's tree of 1-DoF revolute joints as plain arrays, Pinocchio's joint order (joints after
    their parents): ``parent`` ``(nj,)``, the placements ``R0`` ``(nj, 3, 3)`` and ``p0`` ``(nj, 3)`` (m)
    in the parent's frame, the unit ``axis`` ``(nj, 3)`` in the joint's frame and ``q_index`` ``(nj,)``,
    the canonical joint of each (-1 for the root): what the compiled forward kinematics take
    (:func:`~ompl_handnet.compiled_bounds.joint_frames_one`). A ``ValueError`` for other joint types."""
    model = hand.model
    nj = model.njoints
    parent = np.array(model.parents, dtype=np.int64)
    R0 = np.stack([model.jointPlacements[j].rotation for j in range(nj)])
    p0 = np.stack([model.jointPlacements[j].translation for j in range(nj)])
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
    return parent, R0, p0, axes / np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12), q_index


class BodySpheres:
    """Bounding spheres and capsules of a hand's collision bodies, and batched lower bounds of point
    distances from the capsules.

    Parameters
    ----------
    geometry : HandGeometry (or an object with its ``hand``, ``bodies`` (each with ``center``,
        ``radius`` and optionally ``vertices``: without them a body's capsule is its sphere),
        ``body_placement``, ``body_group`` and ``body_joint``)

    Attributes
    ----------
    radius : (M,) bounding-sphere radius of each body (m)
    segment_radius : (M,) bounding-capsule radius of each body (m)
    body_group : (M,) group index of each body
    """

    def __init__(self, geometry: HandGeometry):
        hand = geometry.hand
        nj = hand.model.njoints
        self.hand = hand
        self._parent, self._R0, self._p0, a, q_index = tree_kinematics(hand)
        K = np.zeros((nj, 3, 3))  # skew matrices of the unit axes
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        K -= K.transpose(0, 2, 1)
        depth = np.zeros(nj, dtype=np.int64)
        for j in range(1, nj):
            depth[j] = depth[self._parent[j]] + 1

        bodies = geometry.bodies
        P = geometry.body_placement  # body (link) frame in its joint's frame
        # points (M, ..., 3) given in each body's frame, in its joint's frame
        to_joint = lambda v: (np.einsum("mij,mkj->mki", P[:, :3, :3], v.reshape(len(v), -1, 3))
                              + P[:, None, :3, 3]).reshape(v.shape)
        self._center = to_joint(np.stack([b.center for b in bodies]))  # in the joint frame
        self._axis, self._q_index, self._body_joint = a, q_index, np.asarray(geometry.body_joint, dtype=np.int64)
        self.radius = np.array([b.radius for b in bodies])
        capsules = [bounding_capsule(b.vertices, b.center, b.radius) if getattr(b, "vertices", None) is not None
                    else (np.stack([b.center, b.center]), float(b.radius)) for b in bodies]
        self._segment = to_joint(np.stack([e for e, _ in capsules]))  # (M, 2, 3) in the joint frame
        self.segment_radius = np.array([r for _, r in capsules])
        self.body_group = geometry.body_group
        if np.any(np.diff(self.body_group) < 0):
            raise ValueError("HandGeometry bodies must be in group order")
        self._group_start = np.flatnonzero(np.r_[True, np.diff(self.body_group) != 0])
        self.n_groups = len(hand.groups)
        if len(self._group_start) != self.n_groups:
            raise ValueError("every group needs at least one collision body")

        # The posed points: the M sphere centres, then (when some body has a capsule) the M first and
        # the M second segment ends, each carried by its body's joint.
        M = len(bodies)
        self._capsules = bool(np.any(self._segment[:, 0] != self._segment[:, 1]))
        points = np.concatenate([self._center, self._segment[:, 0], self._segment[:, 1]]) if self._capsules \
            else self._center
        point_joint = np.tile(self._body_joint, len(points) // M)
        # Points are carried from their joint's frame to the root, one tree level per step, every
        # point below that level at once. Through joint j (placement R0, p0; axis a; angle t), by
        # Rodrigues:  v <- cos t (R0 - R0 a a^T) v + sin t R0 K v + R0 a a^T v + p0,
        # the three matrices stacked into one (9, 3) block per point. The points are kept deepest
        # first, so that the points a level moves are a leading slice (no gather, no scatter).
        point_depth = depth[point_joint]
        self._points = points
        self._order = np.argsort(-point_depth, kind="stable")
        self._unorder = np.argsort(self._order)
        self._steps = []
        for level in range(depth.max(), 0, -1):
            W, offset, col = [], [], []
            for m in self._order[point_depth[self._order] >= level]:  # set-up only
                j = point_joint[m]
                while depth[j] > level:
                    j = self._parent[j]
                R0, axis = self._R0[j], a[j][:, None]
                A3 = R0 @ axis @ axis.T
                W.append(np.concatenate([R0 - A3, R0 @ K[j], A3]))
                offset.append(self._p0[j][:, None])
                col.append(q_index[j])
            self._steps.append((len(W), np.stack(W), np.stack(offset), np.array(col)))

    def kinematics(self) -> "SphereKinematics":
        """The tree, the spheres and the capsules as plain arrays (Pinocchio's joint order; joints after
        their parents), for code that poses them itself (the compiled small-batch path)."""
        return SphereKinematics(self._parent, self._R0, self._p0, self._axis, self._q_index, self._body_joint,
                                self._center, self.radius, np.asarray(self.body_group, dtype=np.int64),
                                self._segment, self.segment_radius)

    def _consts(self, like):
        """The set-up arrays (deepest-first points, FK steps, capsule radii) as numpy float64, or as
        torch tensors in ``like``'s dtype and device."""
        if isinstance(like, np.ndarray):
            return self._points[self._order], self._steps, self.segment_radius
        key = (like.dtype, like.device)
        cache = self.__dict__.setdefault("_torch_consts", {})
        if key not in cache:
            t = lambda a: torch.as_tensor(a, dtype=like.dtype, device=like.device)
            cache[key] = (t(self._points[self._order]),
                          [(n, t(W), t(o), torch.as_tensor(c, device=like.device)) for n, W, o, c in self._steps],
                          t(self.segment_radius))
        return cache[key]

    def _posed(self, Q):
        """World positions ``(P, 3, B)`` of the posed points (centres, then segment ends)."""
        Q = Q if isinstance(Q, torch.Tensor) else np.asarray(Q, dtype=np.float64)
        points, steps, _ = self._consts(Q)
        Qt = Q.T[:, None, :]  # (dof, 1, B)
        if _is_torch(Q):
            cos, sin, V = Qt.cos(), Qt.sin(), points[:, :, None].repeat(1, 1, len(Q))
        else:
            cos, sin, V = np.cos(Qt), np.sin(Qt), np.repeat(points[:, :, None], len(Q), axis=2)  # V: (P, 3, B)
        for n, W, offset, col in steps:  # a loop over the tree's depth (the Allegro: 4)
            Y = W @ V[:n]  # (n, 9, B)
            V[:n] = cos[col] * Y[:, 0:3] + sin[col] * Y[:, 3:6] + Y[:, 6:9] + offset
        return V[self._unorder]

    def centers(self, Q):
        """World centres ``(M, 3, B)`` of the bodies' bounding spheres (m) for configurations ``Q``
        ``(B, dof)`` (canonical order, rad): numpy float64, or a torch tensor in ``Q``'s dtype and device."""
        return self._posed(Q)[: len(self.radius)]

    def segments(self, Q):
        """World ends ``a, b`` (each ``(M, 3, B)``, m) of the bodies' bounding capsules' segments, as
        :meth:`centers`."""
        V, M = self._posed(Q), len(self.radius)
        return (V[M : 2 * M], V[2 * M :]) if self._capsules else (V, V)

    #: allowance (m) for the rounding of capsule ends posed in torch float32 (~1e-7 m), subtracted
    #: from their bounds (the distances themselves are computed in float64)
    float32_margin = 1e-5
    #: states per piece in :meth:`point_lower_bounds`, so that the (bodies, states, points) temporaries
    #: stay in cache: 16,000 states x 48 points took 179 ms in torch float32 in pieces of 2,048 against
    #: 711 ms in pieces of 8,192 (512: 205 ms; 2026-12-21)
    chunk_states = 2048

    def point_lower_bounds(self, Q, X, radii=None):
        """Lower bounds ``(B, N, G)`` (m) of the signed distance between each group and each point
        ``X`` ``(N, 3)`` or ``(B, N, 3)`` (minus ``radii`` ``(N,)``: sphere obstacles), from the
        bodies' bounding capsules.

        Never above the exact distance (a penetration gives a bound below its negative depth).
        numpy in: float64 numpy out. A torch ``Q`` (any device; ``X`` a tensor or array): a tensor
        in ``Q``'s dtype, lowered by :attr:`float32_margin` when ``Q`` is not float64."""
        if len(Q) > self.chunk_states:  # in cache-sized pieces: the temporaries grow with B x bodies
            cut = lambda a, s: a if np.ndim(a) == 2 else a[s : s + self.chunk_states]
            parts = [self.point_lower_bounds(Q[s : s + self.chunk_states], cut(X, s), radii)
                     for s in range(0, len(Q), self.chunk_states)]
            return torch.cat(parts) if _is_torch(Q) else np.concatenate(parts)
        th = _is_torch(Q)
        a, b = self.segments(Q)  # (M, 3, B) each
        if th:
            X = X.to(a) if _is_torch(X) else torch.as_tensor(np.array(X, dtype=np.float64), dtype=a.dtype, device=a.device)
            eps, radius = torch.finfo(a.dtype).eps, self._consts(Q)[2]
        else:
            X = np.asarray(X, dtype=np.float64)
            eps, radius = np.finfo(np.float64).eps, self.segment_radius
        sv = b - a
        ss = (sv * sv).sum(1)[:, :, None]  # (M, B, 1)
        if X.ndim == 2:  # shared points: the dot products as matrix products (M, B, N)
            aT, sT = (a.transpose(1, 2), sv.transpose(1, 2)) if th else (a.transpose(0, 2, 1), sv.transpose(0, 2, 1))
            ws = sT @ X.T - (a * sv).sum(1)[:, :, None]  # (x - a).s
            ww = (X * X).sum(1) - 2.0 * aT @ X.T + (a * a).sum(1)[:, :, None]  # |x - a|^2
        else:  # (M, B, N)
            w = [X[None, :, :, k] - a[:, k, :, None] for k in range(3)]
            ws = sum(w[k] * sv[:, k, :, None] for k in range(3))
            ww = sum(w[k] * w[k] for k in range(3))
        tiny = (torch.finfo(a.dtype) if th else np.finfo(np.float64)).tiny
        inv = 1.0 / (ss.clamp_min(tiny) if th else np.maximum(ss, tiny))  # ss = 0 (a sphere): ws = 0, t = 0
        t = (ws * inv).clamp(0.0, 1.0) if th else np.clip(ws * inv, 0.0, 1.0)
        sq = ww - t * (2.0 * ws - t * ss)  # |x - a - t s|^2
        if X.shape[-2] and len(Q):  # sq's rounding stays below 8 eps (|x| + |a| + |b|)^2 per product and
            s = float(abs(X).max()) + float(abs(a).max()) + float(abs(b).max())  # sum: taking 64 eps of
            sq = sq - 64.0 * eps * s * s  # it off keeps the square root a lower bound in float32 too
        if th:
            lb = sq.clamp_min(0.0).sqrt() - radius[:, None, None]
            ends = [*self._group_start[1:], len(self.radius)]
            lb = torch.stack([lb[i:j].amin(0) for i, j in zip(self._group_start, ends)], dim=-1)  # (B, N, G)
            if a.dtype != torch.float64:  # the float32 ends' rounding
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
