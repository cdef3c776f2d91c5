"""Signed distances from MuJoCo's ``mj_geomDistance`` on the same hulls: an independent cross-check.

MuJoCo does its own URDF kinematics and its own convex collision (MPR/GJK and EPA), so agreement
with :class:`~ompl_handnet.groundtruth.GroundTruth` checks FK, joint mapping, hull placement and the
distances at once.
"""
from __future__ import annotations

import numpy as np

from ..geometry import HandGeometry
from ..hand import Hand
from ..validation import as_points
from .model import PROBE_BODY, PROBE_RADIUS, joint_qpos_index, load_model

__all__ = ["MujocoDistances"]


class MujocoDistances:
    """Same conventions as :class:`GroundTruth` (metres, canonical joint order), computed by MuJoCo.

    One process, Python loop over configurations and body pairs: a checking tool, not a fast path.
    """

    def __init__(self, hand: Hand | str = "allegro_left", distmax: float = 1.0):
        import mujoco

        self.mujoco = mujoco
        self.hand = hand if isinstance(hand, Hand) else Hand.load(hand)
        self.geometry = HandGeometry(self.hand)
        self.model = load_model(self.hand, self.geometry)
        self.data = mujoco.MjData(self.model)
        self.distmax = distmax
        self.qpos_index = joint_qpos_index(self.model, self.hand)
        gid = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n)
        self.geom_ids = np.array([gid(b.name) for b in self.geometry.bodies])
        self.probe_geom = gid(PROBE_BODY)
        self.probe_mocap = self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, PROBE_BODY)]

    def _set(self, q: np.ndarray) -> None:
        self.data.qpos[self.qpos_index] = q
        self.mujoco.mj_kinematics(self.model, self.data)

    def self_distances(self, Q) -> np.ndarray:
        """``(B, G(G-1)/2)`` signed group-pair distances (m)."""
        q, single = self.hand.check_q(Q)
        g, mj = self.geometry, self.mujoco
        out = np.full((len(q), len(self.hand.group_pairs)), np.inf)
        for b in range(len(q)):
            self._set(q[b])
            for (i, j), c in zip(g.self_pairs, g.self_pair_column):
                d = mj.mj_geomDistance(self.model, self.data, int(self.geom_ids[i]), int(self.geom_ids[j]), self.distmax, None)
                out[b, c] = min(out[b, c], d)
        return out[0] if single else out

    def point_distances(self, Q, X) -> np.ndarray:
        """``(B, N, G)`` signed point-to-group distances (m)."""
        q, single = self.hand.check_q(Q)
        P = as_points(X, len(q))
        g, mj = self.geometry, self.mujoco
        out = np.full((len(q), P.shape[1], len(self.hand.groups)), np.inf)
        for b in range(len(q)):
            self._set(q[b])
            for n in range(P.shape[1]):
                self.data.mocap_pos[self.probe_mocap] = P[b, n]
                mj.mj_kinematics(self.model, self.data)
                for m, gi in enumerate(self.geom_ids):
                    d = mj.mj_geomDistance(self.model, self.data, int(gi), self.probe_geom, self.distmax, None)
                    k = g.body_group[m]
                    out[b, n, k] = min(out[b, n, k], d + PROBE_RADIUS)
        return out[0] if single else out
