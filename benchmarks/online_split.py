"""Online runs of an online planner on a dynamic suite split, for choosing its online parameters on the
**train** split (issue 13): per problem a static solve (5 s) at step 0, then ``--steps`` control steps
of the problem's ``dt`` through ``planner.step(q, scene)``, the robot moved to each command, as the
replanning benchmark (``ompl_handnet/benchmark/dynamic.py``) drives it; goal reached = within 0.05 rad
at the end. Prints per problem whether the goal was reached and the commands the checker found
invalid, then the count, the median step at which the goal was first reached (inf counts a run that
never reached it), the mean final distance to the goal (rad; less noisy than the count, which the
step budget's timing moves by one or two between runs) and the latency median / 90th percentile / max. No exact geometry here (the
benchmark's ``replanning`` table has the exact checks): this is for comparing settings quickly.

    python benchmarks/online_split.py DSRRTstar --split train --problems 10
    python benchmarks/online_split.py DSRRTstar --param replan_nodes=16
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("planner")
    ap.add_argument("--family", default="dynamic16")
    ap.add_argument("--split", default="train")
    ap.add_argument("--problems", type=int, default=10)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--param", nargs="*", default=[], help="NAME=VALUE (the planner's parameters)")
    a = ap.parse_args(argv)

    from ompl_handnet import interrupts
    from ompl_handnet.hand import Hand
    from ompl_handnet.learn.model import DistanceModel
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.planners import make_planner
    from ompl_handnet.planning.scene import Scene
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import load_index, suite_path

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from suite_sweep import _value

    params = {k: _value(v) for k, v in (p.split("=", 1) for p in a.param)}
    hand, model = Hand.load("allegro_left"), DistanceModel.load("allegro_left")
    folder = suite_path(f"{a.family}/{a.split}")
    reached, latency, gaps, arrival = 0, [], [], []
    for entry in load_index(folder)["problems"][: a.problems]:
        p = load_scene(folder / entry["file"], validate=False)
        scene0 = p.scene_at(0)  # the obstacles at step 0, as the replanning benchmark solves
        ss, space, chk = make_setup(hand, p.start, p.goal, scene0, p.d_safe, p.joints, model, 0.03)
        planner = make_planner(a.planner, ss.getSpaceInformation(), seed=a.seed, **params)
        ss.setPlanner(planner)
        interrupts.solve(ss, 5.0)
        q, goal, dt = space.from_full(p.start), space.from_full(p.goal), p.motion.dt
        scene = Scene(scene0.points, scene0.radii, t=0.0)
        invalid, first = 0, None
        for k in range(1, a.steps + 1):
            scene.set_points(p.scene_at(k).points, t=k * dt)
            r = planner.step(q, scene, dt=dt)
            latency.append(r.latency)
            q = r.waypoint
            invalid += not chk.valid(q[None])[0]
            if first is None and np.linalg.norm(q - goal) <= 0.05:
                first = k
        gap = float(np.linalg.norm(q - goal))
        reached += gap <= 0.05
        gaps.append(gap)
        arrival.append(first if first is not None else np.inf)
        print(entry["file"], f"goal (step {first})" if gap <= 0.05 else f"not reached ({gap:.2f} rad)",
              f"invalid commands {invalid}", flush=True)
        del planner, ss
    print(f"{a.planner} {params or '(defaults)'} on {a.family}/{a.split}: goal {reached}/{a.problems} (median step of "
          f"arrival {np.median(arrival):.0f}, mean final gap {np.mean(gaps):.2f} rad), latency median "
          f"{np.median(latency) * 1e3:.1f} ms, p90 {np.percentile(latency, 90) * 1e3:.1f} ms, max {max(latency) * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
