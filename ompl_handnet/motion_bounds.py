"""How far any point of the hand's collision bodies can move along a straight joint-space segment.

Adaptive dynamic collision checking (Schwarzer, Saha and Latombe, IEEE T-RO 2005) needs, per body, a
bound on the length of the path any of its points travels while the joints move from ``q_a`` to ``q_b``
on a straight line. For a point ``p`` carried by revolute joints, ``|dp/dt| <= sum_j |dq_j/dt| dist(p,
axis_j) <= sum_j |dq_j/dt| |p - o_j|`` (``o_j``: joint ``j``'s origin), and ``|p - o_j|`` is bounded for
every configuration by the triangle inequality along the chain: the fixed offsets between consecutive
joint origins from ``j`` down to the body's joint, plus the body's largest vertex distance from its own
joint's origin (a hull's farthest point from any point is a vertex). So the travel of every point of
body ``m`` is at most ``sum_j r[m, j] |q_b,j - q_a,j|`` with ``r`` computed once from the model.
"""
from __future__ import annotations

import numpy as np

from .geometry import HandGeometry

__all__ = ["MotionBounds"]


class MotionBounds:
    """Per-group travel bounds of the hand's collision bodies.

    Parameters
    ----------
    geometry : HandGeometry

    Attributes
    ----------
    radius : np.ndarray, shape (G, dof)
        Metres per radian: an upper bound, over all configurations, of the distance of any point of
        group ``g``'s bodies from the origin of canonical joint ``j`` (0 where ``j`` does not move ``g``).
    """

    def __init__(self, geometry: HandGeometry):
        hand = geometry.hand
        model = hand.model
        canon = {int(iq): k for k, iq in enumerate(hand.pin_q_index)}  # Pinocchio q index -> canonical joint
        offset = np.array([np.linalg.norm(model.jointPlacements[j].translation) for j in range(model.njoints)])
        self.radius = np.zeros((len(hand.groups), hand.dof))
        for m, body in enumerate(geometry.bodies):
            P = geometry.body_placement[m]
            reach = float(np.linalg.norm(body.vertices @ P[:3, :3].T + P[:3, 3], axis=1).max())  # from its joint's origin
            j = int(geometry.body_joint[m])
            while j > 0:  # up the chain: joint j moves the body; the next joint up is one offset farther
                if model.joints[j].nq:
                    k = canon[model.joints[j].idx_q]
                    g = geometry.body_group[m]
                    self.radius[g, k] = max(self.radius[g, k], reach)
                reach += offset[j]
                j = model.parents[j]

    def travel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Upper bound of any point's travel per group along each segment ``A[i] -> B[i]``.

        ``A``, ``B`` ``(S, dof)`` full configurations (rad) -> ``(S, G)`` metres.
        """
        return np.abs(B - A) @ self.radius.T

    def pair_travel(self, A: np.ndarray, B: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """Bound of the change of each group pair's distance, ``(S, P)``: both groups' travel (m);
        ``pairs`` ``(P, 2)`` group indices."""
        t = self.travel(A, B)
        return t[:, pairs[:, 0]] + t[:, pairs[:, 1]]
