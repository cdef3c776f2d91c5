"""How far any point of the hand's collision bodies can move along a straight joint-space segment.

Adaptive dynamic collision checking (Schwarzer, Saha and Latombe, IEEE T-RO 2005) needs, per body, a
bound on the length of the path any of its points travels while the joints move from ``q_a`` to ``q_b``
on a straight line. For a point ``p`` carried by revolute joints, ``|dp/dt| <= sum_j |dq_j/dt| dist(p,
axis_j) <= sum_j |dq_j/dt| |p - o_j|`` (``o_j``: joint ``j``'s origin), and ``|p - o_j|`` is bounded for
every configuration by the triangle inequality along the chain: the fixed offsets between consecutive
joint origins from ``j`` down to the body's joint, plus the body's largest vertex distance from its own
joint's origin (a hull's farthest point from any point is a vertex). So the travel of every point of
body ``m`` is at most ``sum_j r[m, j] |q_b,j - q_a,j|`` with ``r`` computed once from the model (and
tightened per segment from the distance to each joint's axis at its ends, see :class:`MotionBounds`).
"""
from __future__ import annotations

import numpy as np

from .geometry import HandGeometry

__all__ = ["MotionBounds"]


class MotionBounds:
    """Per-body travel bounds of the hand's collision bodies, reported per group.

    Parameters
    ----------
    geometry : HandGeometry

    Attributes
    ----------
    radius : np.ndarray, shape (G, dof)
        Metres per radian: an upper bound, over all configurations, of the distance of any point of
        group ``g``'s bodies from the origin of canonical joint ``j`` (0 where ``j`` does not move ``g``).

    Notes
    -----
    With the configurations at a segment's ends (:meth:`axis_reach`), the bound of joint ``j``'s lever
    arm over the segment is tightened to the body's distance from ``j``'s *axis* at an end (its bounding
    sphere's centre's distance plus radius) plus how far the joints between ``j`` and the body can move
    it along the segment: a finger's abduction joint turns about an axis along the straight finger, so
    its lever arm is the finger's bend, not its length.
    """

    def __init__(self, geometry: HandGeometry):
        hand = geometry.hand
        model = hand.model
        self.geometry = geometry
        canon = {int(iq): k for k, iq in enumerate(hand.pin_q_index)}  # Pinocchio q index -> canonical joint
        offset = np.array([np.linalg.norm(model.jointPlacements[j].translation) for j in range(model.njoints)])
        M, dof = len(geometry.bodies), hand.dof
        self.body_radius = np.zeros((M, dof))  # static lever arm of each joint on each body (m/rad)
        pairs = []  # (body, Pinocchio joint, canonical joint, canonical joints strictly between it and the body)
        for m, body in enumerate(geometry.bodies):
            P = geometry.body_placement[m]
            reach = float(np.linalg.norm(body.vertices @ P[:3, :3].T + P[:3, 3], axis=1).max())  # from its joint's origin
            j, below = int(geometry.body_joint[m]), []
            while j > 0:  # up the chain: joint j moves the body; the next joint up is one offset farther
                if model.joints[j].nq:
                    k = canon[model.joints[j].idx_q]
                    self.body_radius[m, k] = reach
                    pairs.append((m, j, k, list(below)))
                    below.append(k)
                reach += offset[j]
                j = model.parents[j]
        self._starts = self._group_starts(geometry)
        self.radius = np.maximum.reduceat(self.body_radius, self._starts, axis=0)
        self._pm = np.array([p[0] for p in pairs], dtype=np.int64)
        self._pj = np.array([p[1] for p in pairs], dtype=np.int64)
        self._pk = np.array([p[2] for p in pairs], dtype=np.int64)
        self._below = np.zeros((len(pairs), dof))  # lever arms of the joints between the pair's joint and its body
        for l, (m, _, _, ks) in enumerate(pairs):
            self._below[l, ks] = self.body_radius[m, ks]
        axes = hand.joint_axes
        if axes is None:
            raise ValueError(f"{hand.name}: MotionBounds handles 1-DoF revolute joints only")
        self._axis_local = np.ascontiguousarray(axes[self._pj])  # (L, 3) unit axes, joint frames
        self._body_joint = np.asarray(geometry.body_joint, dtype=np.int64)
        self._body_placement = np.ascontiguousarray(geometry.body_placement, dtype=np.float64)
        self._centers = np.stack([b.center for b in geometry.bodies])
        self._radii = np.array([b.radius for b in geometry.bodies])

    @staticmethod
    def _group_starts(geometry: HandGeometry) -> np.ndarray:
        g = geometry.body_group
        if np.any(np.diff(g) < 0):
            raise ValueError("MotionBounds needs the bodies in group order")
        return np.flatnonzero(np.r_[True, np.diff(g) > 0])

    def axis_reach(self, Q: np.ndarray) -> np.ndarray:
        """For each (body, upstream joint) pair, the body's largest distance from the joint's axis at
        configurations ``Q`` ``(S, dof)``: its bounding sphere's centre's distance plus radius, ``(S, L)`` m."""
        from . import compiled_bounds

        g = self.geometry
        T = np.ascontiguousarray(g.hand.joint_placements(Q))  # (S, njoints, 4, 4)
        return compiled_bounds.axis_reach(T, self._body_joint, self._body_placement, self._centers, self._radii,
                                          self._pm, self._pj, self._axis_local)

    def travel(self, A: np.ndarray, B: np.ndarray, reach_a: np.ndarray | None = None,
               reach_b: np.ndarray | None = None) -> np.ndarray:
        """Upper bound of any point's travel per group along each segment ``A[i] -> B[i]``.

        ``A``, ``B`` ``(S, dof)`` full configurations (rad); ``reach_a``, ``reach_b`` their
        :meth:`axis_reach` (optional: tighter) -> ``(S, G)`` metres.
        """
        dq = np.abs(B - A)
        arm = np.broadcast_to(self.body_radius[self._pm, self._pk], (len(A), len(self._pm)))
        if reach_a is not None and reach_b is not None:
            drift = dq @ self._below.T  # how far the joints in between can move the body off its arm at an end
            arm = np.minimum(arm, np.minimum(reach_a, reach_b) + drift)
        per_pair = arm * dq[:, self._pk]  # (S, L)
        body = np.zeros((len(A), len(self.geometry.bodies)))
        np.add.at(body.T, self._pm, per_pair.T)
        return np.maximum.reduceat(body, self._starts, axis=1)
