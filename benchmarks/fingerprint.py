"""Fingerprints of the planners' answers: has a refactor changed what they plan?

For every Python planner, on the shipped static scenes and a few seeds, the path of a seeded solve
(the answer of a solve that ends before its time limit depends on the seed alone; one that
ends at the limit is listed without a digest), and for the two online planners the commands of the first steps on the
shipped dynamic scenes (with an online replanning budget large enough that no time-based budget
decides, see ``--steps``). Each answer is printed as its length and a SHA-256 of its states rounded
to 1e-6 rad, one JSON line per case; two runs (before and after a change) are compared with
``diff``:

    python benchmarks/fingerprint.py > before.jsonl   # on the old commit
    python benchmarks/fingerprint.py > after.jsonl
    diff before.jsonl after.jsonl && echo same

Times are not part of a fingerprint. Rounding to 1e-6: DynamicPRMstar checks its samples in chunks
sized by the measured speed, and the model's float32 products round in the last bits by batch
size, so one commit run twice moved a roadmap path by 3e-9 rad (8d_regrasp, seed 2); run beside
other work, two of DynamicPRMstar's 10 digests changed that way across a rounding boundary. Run it
on a quiet machine. About 6 minutes
here (2 cores, ``--seeds 2``).
"""
from __future__ import annotations

import argparse
import hashlib
import itertools
import json

import numpy as np

STATIC = {"DSRRTstar": ("2d_static", "16d_static", "8d_regrasp"),
          "VariableStepRRTstar": ("2d_static",),
          "PRRTstar": ("2d_static",),
          "DynamicPRMstar": ("2d_static", "16d_static", "8d_regrasp"),
          "ILQR": ("2d_static",)}
ONLINE = ("DSRRTstar", "DynamicPRMstar")
ONLINE_PARAMS = {"DSRRTstar": {"replan_time": 30.0}, "DynamicPRMstar": {}}


def digest(states: np.ndarray) -> str:
    a = np.round(np.asarray(states, dtype=float), 6) + 0.0  # -0.0 -> 0.0
    return hashlib.sha256(a.tobytes()).hexdigest()[:16]


def warm_up() -> None:
    """One short solve first: numba compiles the model's kernels once per source path (~25 s), which
    must not fall inside a fingerprinted solve."""
    from ompl_handnet.planning import plan
    from ompl_handnet.planning.scenefile import load_scene

    p = load_scene("16d_static")
    plan(p.start, p.goal, p.scene, planner="DynamicPRMstar", time_limit=1.0, d_safe=p.d_safe, seed=0, verify=False)


def static_cases(seeds, limit: float):
    from ompl_handnet.planning import plan
    from ompl_handnet.planning.scenefile import load_scene

    for name, scenes in STATIC.items():
        for scene in scenes:
            p = load_scene(scene)
            for seed in seeds:
                r = plan(p.start, p.goal, p.scene, planner=name, time_limit=limit, d_safe=p.d_safe, joints=p.joints,
                         seed=seed, verify=False)
                row = dict(case="static", planner=name, scene=scene, seed=seed, solved=r.solved)
                if r.time < 0.9 * limit:  # an answer where the time ran out is not a fingerprint
                    row.update(states=len(r.path), length=round(r.length, 6), path=digest(r.path))
                yield row


def online_cases(seeds, steps: int, limit: float):
    from ompl_handnet.planning import Scene, make_planner, make_setup
    from ompl_handnet.planning.api import _hand
    from ompl_handnet.planning.scenefile import load_scene

    for scene_name in ("2d_dynamic", "16d_dynamic"):
        p = load_scene(scene_name)
        hand = _hand(p.hand if hasattr(p, "hand") else "allegro_left")
        for name in ONLINE:
            for seed in seeds:
                ss, space, chk = make_setup(hand, p.start, p.goal, p.scene, p.d_safe, p.joints)
                planner = make_planner(name, ss.getSpaceInformation(), seed=seed, **ONLINE_PARAMS[name])
                ss.setPlanner(planner)
                ss.solve(limit)
                q = space.from_full(p.start)
                scene = Scene(p.scene.points, p.scene.radii, t=0.0)
                W, feasible = [], []
                for k in range(1, steps + 1):
                    scene.set_points(p.scene_at(k).points, t=k * p.motion.dt)
                    r = planner.step(q, scene, dt=p.motion.dt)
                    q = r.waypoint
                    W.append(q)
                    feasible.append(r.feasible)
                yield dict(case="online", planner=name, scene=scene_name, seed=seed, steps=steps,
                           feasible=int(np.sum(feasible)), commands=digest(np.array(W)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds 1..N per case (default 3)")
    ap.add_argument("--steps", type=int, default=30, help="online steps per dynamic scene (default 30)")
    ap.add_argument("--time-limit", type=float, default=10.0,
                    help="s per solve (default 10); a case not solved in it is printed without a digest")
    a = ap.parse_args(argv)
    seeds = list(range(1, a.seeds + 1))
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    warm_up()
    for row in itertools.chain(static_cases(seeds, a.time_limit), online_cases(seeds[:2], a.steps, a.time_limit)):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
