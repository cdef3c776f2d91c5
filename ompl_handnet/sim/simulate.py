"""Execute planned paths and run live controllers on the MuJoCo hand (explicit model/data split).

:class:`HandSim` holds a ``mujoco.MjModel`` of the hand with the scene's spheres as mocap bodies and
one ``mujoco.MjData``. The controller runs at ``rate`` Hz (the Allegro's 200 Hz), each control period
being ``1 / (rate * timestep)`` physics steps; position actuators track the commanded joints.
Every control step records the joints, the hand-object and hand-hand contacts MuJoCo reports, and
the wall time the controller took. The minimum distance of a run is computed afterwards on the
exact ground truth (coal) from the recorded joints.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..hand import CONTROL_RATE_HZ, Hand
from .model import OBSTACLE_PREFIX, build_mjcf, joint_qpos_index

__all__ = ["HandSim", "SimResult", "exact_min_distances"]


@dataclass
class SimResult:
    """A recorded run.

    t : (T,) s; q : (T, dof) joints (rad, canonical order); q_cmd : (T, dof) commands;
    object_contacts / self_contacts : (T,) contacts per control step (hand-object, hand-hand);
    contact_bodies : names of the hand bodies that touched an obstacle; penetration : (T,) deepest
    MuJoCo contact penetration (m, >= 0); controller_time : (T,) wall time of the controller call (s);
    min_distance : exact minimum distance hand-obstacles over the run (m; NaN if not computed);
    min_self_distance : exact minimum distance between hand groups (m).
    """

    t: np.ndarray
    q: np.ndarray
    q_cmd: np.ndarray
    object_contacts: np.ndarray
    self_contacts: np.ndarray
    penetration: np.ndarray
    controller_time: np.ndarray
    contact_bodies: set = field(default_factory=set)
    min_distance: float = float("nan")
    min_self_distance: float = float("nan")

    def summary(self, rate: float) -> dict:
        ct = self.controller_time[self.controller_time > 0]
        med = float(np.median(ct)) if len(ct) else 0.0
        return {
            "steps": int(len(self.t)),
            "duration_s": float(self.t[-1]) if len(self.t) else 0.0,
            "min_distance_mm": 1000 * self.min_distance,
            "min_self_distance_mm": 1000 * self.min_self_distance,
            "steps_with_object_contact": int((self.object_contacts > 0).sum()),
            "steps_with_self_contact": int((self.self_contacts > 0).sum()),
            "max_penetration_mm": 1000 * float(self.penetration.max(initial=0.0)),
            "contact_bodies": sorted(self.contact_bodies),
            "controller_ms_median": 1000 * med,
            "controller_ms_max": 1000 * float(ct.max(initial=0.0)) if len(ct) else 0.0,
            "control_rate_achievable_hz": (1.0 / med) if med > 0 else None,
            "control_rate_hz": rate,
        }


class HandSim:
    """The hand in MuJoCo with obstacle spheres.

    Parameters
    ----------
    hand : Hand
    scene : Scene, optional (its spheres become mocap bodies; move them with :meth:`set_scene`)
    rate : control rate (Hz), 200 like the Allegro
    timestep : physics step (s)
    kp, damping : actuator gain (N m/rad) and joint damping (N m s/rad)
    meshes : static mesh obstacles, see :func:`~ompl_handnet.sim.model.build_mjcf`
    """

    def __init__(self, hand: Hand, scene=None, rate: float = CONTROL_RATE_HZ, timestep: float = 0.001, kp: float = 20.0,
                 damping: float = 0.5, meshes=None):
        import mujoco

        self.hand = hand
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(hand, kp=kp, damping=damping, timestep=timestep,
                                                               obstacles=scene, meshes=meshes))
        self.data = mujoco.MjData(self.model)
        self.rate = float(rate)
        self.substeps = max(1, int(round(1.0 / (rate * timestep))))
        self.qidx = joint_qpos_index(self.model, hand)
        self.vidx = np.array([self.model.jnt_dofadr[self.model.jnt_qposadr.tolist().index(a)] for a in self.qidx])
        self.act = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in hand.joint_names])
        n_obs = 0 if scene is None else len(scene)
        self.obstacle_mocap = np.array([self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                                                 f"{OBSTACLE_PREFIX}{i}")]
                                        for i in range(n_obs)], dtype=int)
        names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(self.model.ngeom)]
        self.is_obstacle = np.array([n.startswith(OBSTACLE_PREFIX) for n in names])
        self.geom_body = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in self.model.geom_bodyid]
        self.scene = scene

    # ------------------------------------------------------------------ state
    def reset(self, q) -> None:
        import mujoco

        q, _ = self.hand.check_q(q, "q")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qidx] = q[0]
        self.data.ctrl[self.act] = q[0]
        if self.scene is not None:
            self.set_scene(self.scene)
        mujoco.mj_forward(self.model, self.data)

    def set_scene(self, scene) -> None:
        """Move the obstacle spheres to ``scene.points`` (same number of points as at construction)."""
        if len(scene) != len(self.obstacle_mocap):
            raise ValueError(f"the simulation was built with {len(self.obstacle_mocap)} obstacle spheres, got {len(scene)}")
        if len(scene):
            self.data.mocap_pos[self.obstacle_mocap] = scene.points
        self.scene = scene

    @property
    def q(self) -> np.ndarray:
        """Current joints ``(dof,)`` (rad, canonical order)."""
        return self.data.qpos[self.qidx].copy()

    def contacts(self) -> tuple[int, int, float, set]:
        """(hand-object contacts, hand-hand contacts, deepest penetration (m), hand bodies touching obstacles)."""
        n = self.data.ncon
        if n == 0:
            return 0, 0, 0.0, set()
        g1 = self.data.contact.geom1[:n]
        g2 = self.data.contact.geom2[:n]
        dist = self.data.contact.dist[:n]
        o1, o2 = self.is_obstacle[g1], self.is_obstacle[g2]
        obj = o1 ^ o2
        slf = ~o1 & ~o2
        bodies = {self.geom_body[b if not self.is_obstacle[b] else a] for a, b in zip(g1[obj], g2[obj])}
        return int(obj.sum()), int(slf.sum()), float(max(0.0, -dist.min())), bodies

    def step(self, q_cmd) -> None:
        """Command joints ``q_cmd`` ``(dof,)`` and advance one control period."""
        import mujoco

        self.data.ctrl[self.act] = np.clip(q_cmd, self.hand.lower, self.hand.upper)
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)

    # ------------------------------------------------------------------ runs
    def run(self, controller: Callable, steps: int, scene_at: Callable | None = None) -> SimResult:
        """Run ``controller(q, k) -> q_cmd`` for ``steps`` control periods; ``scene_at(k)`` (optional)
        gives the scene at step k (moving obstacles). The controller's wall time is recorded."""
        import time

        T, dof = steps, self.hand.dof
        rec = dict(q=np.zeros((T, dof)), q_cmd=np.zeros((T, dof)), oc=np.zeros(T, int), sc=np.zeros(T, int),
                   pen=np.zeros(T), ct=np.zeros(T))
        bodies: set = set()
        for k in range(T):
            if scene_at is not None:
                self.set_scene(scene_at(k))
            q = self.q
            t0 = time.perf_counter()
            q_cmd = np.asarray(controller(q, k), dtype=float)
            rec["ct"][k] = time.perf_counter() - t0
            self.step(q_cmd)
            oc, sc, pen, b = self.contacts()
            bodies |= b
            rec["q"][k], rec["q_cmd"][k], rec["oc"][k], rec["sc"][k], rec["pen"][k] = self.q, q_cmd, oc, sc, pen
        return SimResult(np.arange(1, T + 1) / self.rate, rec["q"], rec["q_cmd"], rec["oc"], rec["sc"], rec["pen"],
                         rec["ct"], bodies)

    def execute(self, path, speed: float = 1.0, settle: float = 0.3) -> SimResult:
        """Follow ``path`` ``(K, dof)`` (rad) at ``speed`` rad/s along it (L2 in joint space), then hold
        the last waypoint for ``settle`` s. Starts from ``path[0]`` (reset)."""
        P, _ = self.hand.check_q(path, "path")
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        steps = int(np.ceil((s[-1] / speed + settle) * self.rate)) + 1
        self.reset(P[0])

        def follow(q, k):
            si = min(s[-1], speed * (k + 1) / self.rate)
            return np.array([np.interp(si, s, P[:, j]) for j in range(P.shape[1])])

        return self.run(follow, steps)


def exact_min_distances(hand: Hand, Q: np.ndarray, scene=None, every: int = 1, groundtruth=None) -> tuple[float, float]:
    """Exact (coal) minimum hand-obstacle and hand-hand distances over the configurations ``Q[::every]``
    (m; the first is NaN without obstacles). ``scene``: one :class:`Scene`, or a list with the scene of
    every row of ``Q`` (moving obstacles)."""
    from ..groundtruth import GroundTruth

    gt = groundtruth or GroundTruth(hand)
    idx = np.arange(0, len(Q), every)
    q = np.asarray(Q)[idx]
    d_self = float(np.asarray(gt.self_distances(q)).min())
    if isinstance(scene, (list, tuple)):  # one cloud per step: one query per checked step
        d = [float((np.asarray(gt.point_distances(Q[k], scene[k].points)).min(axis=-1) - scene[k].radii).min())
             for k in idx if not scene[k].empty]
        return (min(d) if d else float("nan")), d_self
    if scene is None or scene.empty:
        return float("nan"), d_self
    D = np.asarray(gt.point_distances(q, scene.points))  # (B, N, groups)
    return float((D.min(axis=2) - scene.radii[None]).min()), d_self
