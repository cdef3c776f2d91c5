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

Tighter still for short segments (:meth:`MotionBounds.end_data`): a rigid body's points move at most
at ``|v_c| + |w| R`` (its centre's velocity, its angular velocity, its bounding radius), which the
velocity Jacobian at an end gives exactly, and along the segment that speed changes by at most a
remainder quadratic in ``|dq|`` (the joints' axes turn with the joints above them); the smaller of
the two ends' first-order bounds plus half the remainder bounds the travel as well.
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
        rho = np.zeros((M, dof))  # the same for the body's centre: |c - o_k| for every configuration
        pairs = []  # (body, Pinocchio joint, canonical joint, canonical joints strictly between it and the body)
        for m, body in enumerate(geometry.bodies):
            P = geometry.body_placement[m]
            reach = float(np.linalg.norm(body.vertices @ P[:3, :3].T + P[:3, 3], axis=1).max())  # from its joint's origin
            centre = float(np.linalg.norm(P[:3, :3] @ body.center + P[:3, 3]))
            j, below = int(geometry.body_joint[m]), []
            while j > 0:  # up the chain: joint j moves the body; the next joint up is one offset farther
                if model.joints[j].nq:
                    k = canon[model.joints[j].idx_q]
                    self.body_radius[m, k], rho[m, k] = reach, centre
                    pairs.append((m, j, k, list(below)))
                    below.append(k)
                reach += offset[j]
                centre += offset[j]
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
        # the second-order remainder's tables: per pair, the chain joints strictly above its joint (1),
        # and the bound of the body centre's distance from the origins of its joint and those below it
        L = len(pairs)
        self._arm = np.ascontiguousarray(self.body_radius[self._pm, self._pk])
        self._rho = np.ascontiguousarray(rho[self._pm, self._pk])
        self._above, self._atbelow = np.zeros((L, dof)), np.zeros((L, dof))
        for l, (m, _, k, ks) in enumerate(pairs):
            chain = self._pk[self._pm == m]
            mine = [k, *ks]  # the pair's joint and those between it and the body
            self._atbelow[l, mine] = rho[m, mine]
            self._above[l, [i for i in chain if i not in mine]] = 1.0
        self._body_group = np.asarray(geometry.body_group, dtype=np.int64)
        from .bounds import tree_kinematics

        self._fk = tree_kinematics(hand)  # the compiled FK (revolute joints, as joint_axes above)

    @staticmethod
    def _group_starts(geometry: HandGeometry) -> np.ndarray:
        g = geometry.body_group
        if np.any(np.diff(g) < 0):
            raise ValueError("MotionBounds needs the bodies in group order")
        return np.flatnonzero(np.r_[True, np.diff(g) > 0])

    def axis_reach(self, Q: np.ndarray) -> np.ndarray:
        """For each (body, upstream joint) pair, the body's largest distance from the joint's axis at
        configurations ``Q`` ``(S, dof)``: its bounding sphere's centre's distance plus radius, ``(S, L)`` m."""
        return self._axis_data(Q, False)

    def end_data(self, Q: np.ndarray) -> np.ndarray:
        """What :meth:`travel` needs of a segment's end for its tightest bound, ``(S, 7 L)``: per
        (body, upstream joint) pair :meth:`axis_reach`, then the joint's world axis ``u`` (``L x 3``),
        then ``u x (c - o)`` (``L x 3``, m; c the body's centre, o the joint's origin): the columns of
        the body's velocity Jacobian at ``Q``."""
        return self._axis_data(Q, True)

    def _axis_data(self, Q: np.ndarray, moments: bool) -> np.ndarray:
        from . import compiled_bounds

        q, _ = self.geometry.hand.check_q(Q, "Q")  # before the compiled call, which does not check indices
        R, p = compiled_bounds.joint_frames(q, *self._fk)
        return compiled_bounds.axis_data(R, p, self._body_joint, self._body_placement, self._centers, self._radii,
                                         self._pm, self._pj, self._axis_local, moments)

    def travel(self, A: np.ndarray, B: np.ndarray, reach_a: np.ndarray | None = None,
               reach_b: np.ndarray | None = None) -> np.ndarray:
        """Upper bound of any point's travel per group along each segment ``A[i] -> B[i]``.

        ``A``, ``B`` ``(S, dof)`` full configurations (rad); ``reach_a``, ``reach_b`` (optional:
        tighter) their :meth:`axis_reach`, or their :meth:`end_data` (tightest) -> ``(S, G)`` metres.

        With :meth:`end_data`, each body's bound is also the smaller over the two ends of its points'
        largest speed there, ``|v_c| + |w| R`` (``v_c``, ``w``: the velocity of its centre and its
        angular velocity for the joint rates ``B - A``; ``R``: its bounding sphere's radius), plus half
        a bound of how much that speed can change along the segment: ``|dw/ds| <= sum_j |dq_j| U_j``
        and ``|dv_c/ds| <= sum_j |dq_j| (2 U_j rho_j + sum_{i at or below j} |dq_i| rho_i)``, with
        ``U_j`` the sum of ``|dq_i|`` over the joints above ``j`` (how fast ``j``'s axis turns) and
        ``rho_i`` the largest distance of the centre from joint ``i``'s origin. The smaller of this and
        the lever-arm bound: 1.18x the largest vertex travel at the median on random short segments
        along 16d_static's paths, against 1.82x for the lever arms alone.
        """
        from . import compiled_bounds

        hand = self.geometry.hand  # everything checked before the compiled call, which does not check indices
        A, B = hand.check_q(A, "A")[0], hand.check_q(B, "B")[0]
        if len(A) != len(B):
            raise ValueError(f"A and B must hold as many configurations, got {len(A)} and {len(B)}")
        L = len(self._pm)
        if reach_a is None or reach_b is None:
            mode, ea = 0, np.zeros((len(A), L))
            eb = ea
        else:
            ea, eb = np.ascontiguousarray(reach_a, dtype=np.float64), np.ascontiguousarray(reach_b, dtype=np.float64)
            if ea.shape != eb.shape or ea.shape not in ((len(A), L), (len(A), 7 * L)):
                raise ValueError(f"reach_a and reach_b must both be ({len(A)}, {L}) (axis_reach) or "
                                 f"({len(A)}, {7 * L}) (end_data), got {ea.shape} and {eb.shape}")
            if not (np.isfinite(ea).all() and np.isfinite(eb).all()):
                raise ValueError("reach_a and reach_b contain NaN or inf")
            mode = 1 if ea.shape[1] == L else 2
        return compiled_bounds.travel_bounds(A, B, ea, eb, mode, self._arm, self._pm, self._pk, self._below,
                                             self._above, self._atbelow, self._rho, self._radii, self._body_group,
                                             len(self._starts))
