"""What ``plan()`` costs beyond its solve (issue 14): wall time of the public call minus the solve time it
reports, per planner, on the shipped 16d_static problem (16-D, 4 spheres) and on the same obstacles as
48 surface points. The first call of the process (loading the hand, the model, the ground truth) is
reported apart; then the median over ``--calls`` calls, and the part of it spent verifying the path on
the exact geometry (``verify="certify"``, the default).

    python benchmarks/plan_overhead.py [--calls 5] [--time-limit 1.0]
"""
from __future__ import annotations

import argparse
import statistics
import time

from ompl_handnet.planning import plan
from ompl_handnet.planning.scenefile import load_scene
from verify_speed import surface_points  # benchmarks/verify_speed.py

PLANNERS = ("DSRRTstar", "DynamicPRMstar", "RRTConnect")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--time-limit", type=float, default=1.0)
    a = ap.parse_args()
    p = load_scene("16d_static")
    scenes = {"4 spheres": p.scene, "48 points": surface_points(p.scene)}
    print("| obstacles | planner | median wall - solve (ms) | of which verify (ms) | median solve (s) | solved |")
    print("|---|---|---|---|---|---|")
    first = None
    for name, sc in scenes.items():
        for planner in PLANNERS:
            rows = []
            for k in range(a.calls + (first is None)):
                t = time.perf_counter()
                r = plan(p.start, p.goal, sc, planner=planner, time_limit=a.time_limit, d_safe=p.d_safe, seed=k)
                wall = time.perf_counter() - t
                if first is None:
                    first = wall - r.time
                    continue
                rows.append((wall - r.time, r.verify_time, r.time, r.solved))
            print(f"| {name} | {planner} | {statistics.median(x[0] for x in rows) * 1e3:.1f} | {statistics.median(x[1] for x in rows) * 1e3:.1f} | "
                  f"{statistics.median(x[2] for x in rows):.2f} | {sum(x[3] for x in rows)}/{len(rows)} |")
    print(f"\nfirst call of the process: wall - solve = {first:.2f} s")


if __name__ == "__main__":
    main()
