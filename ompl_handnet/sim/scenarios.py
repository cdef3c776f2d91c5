"""The paper's hand experiments, in MuJoCo: ``ompl-handnet sim SCENARIO``.

- ``reactive``: a glue stick (r = 8 mm, 147 mm, 100 spheres) pushed towards the index finger, then
  from the back towards all fingers, then towards the thumb; the 200 Hz controller follows the
  modulated DS back to the open hand plus a push along ∂d/∂q whenever d < ``d_react``.
- ``regrasp``: the 8-D grasp change (scene ``8d_regrasp``): DSRRTstar plans the ring finger from on
  the stick to under it, the plan is verified and executed.
- ``rope``: a rope (50 spheres of 2 mm radius) waving in front of the middle and ring fingers while
  they extend, DSRRTstar's online loop (``step``) replanning every control period.
- ``sliding``: the index fingertip slides over an object's surface (a banana-like curved capsule, a
  fork, a bottle; trimesh, 200-point clouds) from one contact to another: a path projected onto the
  boundary (d_safe = 0, the paper's node update), executed; contact only at the fingertip.

Each writes ``<scenario>.png`` (frames), ``<scenario>.gif`` and ``<scenario>.json`` (minimum exact
distance, contacts, self-collisions, controller time and the control rate it allows).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..hand import CONTROL_RATE_HZ

__all__ = ["SCENARIOS", "run_scenario"]

OPEN = np.array([0.0] * 12 + [0.5, 0.0, 0.0, 0.0])  #: the open hand (canonical order, rad), thumb rotated in
MIDDLE_RING = [f"joint_{i}.0" for i in range(4, 12)]  #: the rope scenario's active joints
INDEX = [f"joint_{i}.0" for i in range(4)]  #: the sliding scenario's active joints


def _with(hand, q: np.ndarray, values: dict[str, float]) -> np.ndarray:
    """A copy of configuration ``q`` with the joints named in ``values`` set (rad)."""
    from ..validation import as_joint_indices

    out = q.copy()
    out[as_joint_indices(list(values), hand.joint_names)] = list(values.values())
    return out


def _checker(hand, model, scene, d_safe, joints=None, fixed=None):
    from ompl import base as ob

    from ..planning import HandValidityChecker, make_space

    space = make_space(hand, joints=joints, fixed=OPEN if fixed is None else fixed)
    return HandValidityChecker(ob.SpaceInformation(space.space), model, scene, d_safe, space=space), space


# ---------------------------------------------------------------------- (a) reactive avoidance
def _stick_schedule(steps: int | None):
    """(center, axis) per step: towards the index, from the back towards all fingers, towards the thumb."""
    legs = [  # (start, end, axis, steps in, hold, out)
        ((0.0, -0.14, 0.165), (0.0, -0.05, 0.165), (0, 0, 1), 200, 60, 100),
        ((-0.08, 0.0, 0.11), (-0.012, 0.0, 0.11), (0, 1, 0), 200, 60, 100),
        ((0.05, -0.12, -0.18), (0.05, -0.12, -0.105), (0, 1, 0), 160, 60, 100),
    ]
    out = []
    for a, b, axis, n_in, hold, n_out in legs:
        a, b = np.array(a), np.array(b)
        s = np.r_[np.linspace(0, 1, n_in), np.ones(hold), np.linspace(1, 0, n_out)]
        out += [(a + si * (b - a), np.array(axis, dtype=float)) for si in s]
    return out if steps is None else out[:steps]


def reactive(hand, model, gt, steps=None, d_safe=0.005, d_react=0.015):
    from ..planning import Scene
    from ..planning.ds import reactive_velocity
    from .simulate import HandSim, exact_min_distances

    sched = _stick_schedule(steps)
    scenes = [Scene.glue_stick(c, a) for c, a in sched]
    chk, _ = _checker(hand, model, scenes[0], d_safe)
    sim = HandSim(hand, scenes[0])
    sim.reset(OPEN)
    cmd = {"q": OPEN.copy()}

    def controller(q, k):
        chk.set_scene(scenes[k])
        v = reactive_velocity(cmd["q"][None], OPEN, chk, d_react=d_react)[0]
        cmd["q"] = np.clip(cmd["q"] + v / sim.rate, hand.lower, hand.upper)
        return cmd["q"]

    res = sim.run(controller, len(scenes), scene_at=lambda k: scenes[k])
    res.min_distance, res.min_self_distance = exact_min_distances(hand, res.q, scenes, every=5, groundtruth=gt)
    return sim, res, np.stack([s.points for s in scenes]), {}


# ---------------------------------------------------------------------- (b) grasp change
def regrasp(hand, model, gt, steps=None):
    from ..planning import plan
    from ..planning.scenefile import load_scene
    from .simulate import HandSim, exact_min_distances

    p = load_scene("8d_regrasp", groundtruth=gt)
    r = plan(p.start, p.goal, p.scene, planner="DSRRTstar", joints=p.joints, time_limit=30.0, seed=0, d_safe=p.d_safe,
             model=model, hand=hand)
    if not r.solved:
        raise RuntimeError(f"DSRRTstar found no grasp-change path ({r.status})")
    sim = HandSim(hand, p.scene)
    res = sim.execute(r.path, speed=1.0)
    if steps is not None:
        res = _truncate(res, steps)
    res.min_distance, res.min_self_distance = exact_min_distances(hand, res.q, p.scene, every=5, groundtruth=gt)
    return sim, res, None, {"plan_time_s": r.time, "plan_exact_valid": bool(r.exact_valid), "path_length_rad": r.length}


def _truncate(res, steps):
    from .simulate import SimResult

    k = slice(0, steps)
    return SimResult(res.t[k], res.q[k], res.q_cmd[k], res.object_contacts[k], res.self_contacts[k], res.penetration[k],
                     res.controller_time[k], res.contact_bodies)


# ---------------------------------------------------------------------- (c) rope
def _rope(k: int, dt: float, n: int = 50) -> np.ndarray:
    """A waving rope above the middle and ring fingertips (m) at control step ``k`` of ``dt`` s: 50
    points along y, swinging 2 cm back and forth and dipping to 10 mm above the extended fingertips."""
    s = np.linspace(-1.0, 1.0, n)
    t = k * dt
    x = 0.02 + 0.02 * np.sin(2 * np.pi * 0.5 * t) + 0.004 * np.sin(3 * s + 4 * t)
    z = 0.168 + 0.012 * np.sin(np.pi * s + 2 * np.pi * 0.7 * t)
    return np.stack([x, 0.03 + 0.07 * s, z], axis=1)


def rope(hand, model, gt, steps=None):
    from ompl import geometric as og

    from ..planning import Scene
    from ..planning.api import make_setup
    from .simulate import HandSim, exact_min_distances

    joints = MIDDLE_RING
    start = _with(hand, OPEN, {"joint_5.0": 1.2, "joint_6.0": 1.0, "joint_7.0": 0.6,  # middle and ring flexed
                               "joint_9.0": 1.2, "joint_10.0": 1.0, "joint_11.0": 0.6})
    goal = OPEN.copy()
    n = 600 if steps is None else steps
    dt = 1.0 / CONTROL_RATE_HZ
    scene = Scene(_rope(0, dt), 0.002, t=0.0)
    ss, space, chk = make_setup(hand, start, goal, scene, 0.005, joints, model)
    planner = og.DSRRTstar(ss.getSpaceInformation(), seed=0)
    from .. import interrupts

    ss.setPlanner(planner)
    interrupts.solve(ss, 10.0)
    if not ss.haveExactSolutionPath():
        raise RuntimeError("DSRRTstar found no initial path for the rope scenario")
    sim = HandSim(hand, scene)
    sim.reset(start)
    scenes = [Scene(_rope(k, dt), 0.002) for k in range(n)]
    state = {"s": space.from_full(start), "infeasible": 0}

    def controller(q, k):
        scene.set_points(scenes[k].points, t=k / sim.rate)
        r = planner.step(state["s"], scene, dt=1.0 / sim.rate)
        state["infeasible"] += int(not r.feasible)
        state["s"] = r.waypoint
        return space.to_full(r.waypoint)

    res = sim.run(controller, n, scene_at=lambda k: scenes[k])
    res.min_distance, res.min_self_distance = exact_min_distances(hand, res.q, scenes, every=5, groundtruth=gt)
    info = {"steps_without_path": state["infeasible"],
            "final_goal_distance_rad": float(np.linalg.norm(res.q[-1][space.joints] - goal[space.joints]))}
    return sim, res, np.stack([s.points for s in scenes]), info


# ---------------------------------------------------------------------- (d) sliding
#: where each object sits (hand base frame, m): in front of the index fingertip's workspace
_OBJECT_POSE = {"banana": (0.095, -0.05, 0.06), "fork": (0.085, -0.05, 0.07), "bottle": (0.1, -0.05, 0.05)}


def _first_contact(chk, direction: np.ndarray, n: int = 80, reach: float = 0.003) -> np.ndarray:
    """The last state before ``s * direction`` (s in [0, 1]) comes within ``reach`` of contact."""
    S = np.clip(np.linspace(0.0, 1.0, n)[:, None] * direction[None], chk.space.lower, chk.space.upper)
    d = np.atleast_1d(chk.distances(S))
    hit = np.flatnonzero(d < reach)
    if len(hit) == 0 or hit[0] == 0:
        raise RuntimeError("the finger does not reach the object from a free start along this direction")
    return S[hit[0] - 1]


def sliding(hand, model, gt, steps=None, objects=("banana", "fork", "bottle")):
    from ..planning import Scene
    from ..planning.sliding import project_to_boundary
    from .simulate import HandSim, exact_min_distances

    from ..objects import sliding_objects

    meshes = sliding_objects()
    joints = INDEX
    results = {}
    runs = []
    for name in objects:
        T = np.eye(4)
        T[:3, 3] = _OBJECT_POSE[name]
        scene = Scene.mesh(meshes[name], 200, seed=0, transform=T)
        chk, space = _checker(hand, model, scene, 0.0, joints=joints)
        # two grasps: flex the finger along two directions (proximal-led and distal-led) until it first
        # comes within 3 mm of the object, from the free side; put those onto the boundary (d = 0)
        ends = np.stack([_first_contact(chk, np.array(v)) for v in ([0.0, 1.5, 0.4, 0.2], [0.0, 0.5, 1.5, 1.2])])
        ends, _ = project_to_boundary(ends, chk, iterations=40, keep_ends=False, within=0.01)
        line = np.linspace(ends[0], ends[1], 25)
        path, err = project_to_boundary(line, chk, iterations=40, within=0.02)
        Q = space.to_full(path)
        sim = HandSim(hand, scene, meshes=[(name, meshes[name], T, False)])  # the mesh is shown; its cloud collides
        res = sim.execute(Q, speed=0.5)
        if steps is not None:
            res = _truncate(res, steps)
        res.min_distance, res.min_self_distance = exact_min_distances(hand, res.q, scene, every=5, groundtruth=gt)
        results[name] = {"learned_max_abs_distance_on_path_mm": 1e3 * err, **res.summary(sim.rate)}
        runs.append((sim, res, scene))
    return runs, results


SCENARIOS = ("reactive", "regrasp", "rope", "sliding")
_VIEW = {"reactive": "oblique", "regrasp": "thumb_side", "rope": "oblique", "sliding": "thumb_side"}


def _media(out: Path, name: str, sim, res, traj, view: str, frames: int = 6, gif_frames: int = 40):
    import imageio.v2 as imageio

    from .render import frame_strip, render

    pick = np.linspace(0, len(res.q) - 1, frames).round().astype(int)
    P = None if traj is None else traj[pick]
    imgs = render(sim.hand, res.q[pick], view=view, width=300, height=300, model=sim.model, obstacle_points=P)
    imageio.imwrite(out / f"{name}.png", frame_strip(imgs, [f"t = {res.t[k]:.2f} s" for k in pick]))
    g = np.linspace(0, len(res.q) - 1, gif_frames).round().astype(int)
    gif = render(sim.hand, res.q[g], view=view, width=300, height=300, model=sim.model,
                 obstacle_points=None if traj is None else traj[g])
    imageio.mimsave(out / f"{name}.gif", list(gif), duration=0.08, loop=0)


def run_scenario(name: str, out="sim_out", steps: int | None = None, hand_name: str = "allegro_left",
                 media: bool = True) -> dict:
    """Run scenario ``name`` (see :data:`SCENARIOS`); ``steps`` limits the control steps (a short form).
    Writes the media and ``<name>.json`` to ``out``; returns the summary."""
    from ..groundtruth import GroundTruth
    from ..hand import Hand
    from ..learn.model import DistanceModel

    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if steps is not None and steps < 2:
        raise ValueError("steps must be >= 2")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    hand = Hand.load(hand_name)
    model = DistanceModel.load(hand.name)
    gt = GroundTruth(hand, progress=False)
    t0 = time.perf_counter()
    if name == "sliding":
        runs, per_object = sliding(hand, model, gt, steps)
        summary = {"scenario": name, "objects": per_object}
        if media:
            import imageio.v2 as imageio

            from .render import frame_strip, render

            rows = []
            for (sim, res, scene), obj in zip(runs, per_object):
                pick = np.linspace(0, len(res.q) - 1, 4).round().astype(int)
                imgs = render(hand, res.q[pick], view=_VIEW[name], width=260, height=260, model=sim.model)
                rows.append(frame_strip(imgs, [f"{obj}, t = {res.t[k]:.2f} s" for k in pick]))
            w = min(r.shape[1] for r in rows)
            imageio.imwrite(out / "sliding.png", np.concatenate([r[:, :w] for r in rows]))
            sim, res, _ = runs[0]
            g = np.linspace(0, len(res.q) - 1, 30).round().astype(int)
            imageio.mimsave(out / "sliding.gif", list(render(hand, res.q[g], view=_VIEW[name], width=300, height=300,
                                                             model=sim.model)), duration=0.08, loop=0)
    else:
        sim, res, traj, info = {"reactive": reactive, "regrasp": regrasp, "rope": rope}[name](hand, model, gt, steps)
        summary = {"scenario": name, **res.summary(sim.rate), **info}
        if media:
            _media(out, name, sim, res, traj, _VIEW[name])
    summary["wall_time_s"] = time.perf_counter() - t0
    (out / f"{name}.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary
