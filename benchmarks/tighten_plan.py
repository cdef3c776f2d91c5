"""The public ``plan()`` with and without path tightening, on the train splits: wall time (solve,
tightening and the exact certificate), length and certified success, both variants of each planner
alternated on every problem in one process (order swapped every other problem), seed 0.

    python benchmarks/tighten_plan.py --families fist16,cloud16,random16 --problems 8

Prints, per planner, the median ``plan()`` time with and without ``tighten``, the median of the
per-problem ratio, the median lengths (unsimplified) and the certified counts.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default="fist16,cloud16,random16")
    ap.add_argument("--problems", type=int, default=8)
    ap.add_argument("--planners", default="DSRRTstar,DynamicPRMstar")
    ap.add_argument("--time-limit", type=float, default=5.0)
    a = ap.parse_args(argv)

    from ompl_handnet.planning import plan
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import load_index, suite_path

    probs = []
    for fam in a.families.split(","):
        folder = suite_path(f"{fam}/train")
        probs += [load_scene(folder / e["file"], validate=False) for e in load_index(folder)["problems"][: a.problems]]
    planners = a.planners.split(",")
    p = probs[0]  # the first call loads the hand, model and ground truth: not timed
    plan(p.start, p.goal, p.scene_at(0), planner=planners[0], time_limit=1.0, d_safe=p.d_safe, joints=p.joints, seed=0)
    res: dict = {}
    for k, p in enumerate(probs):
        for name in planners:
            for tighten in ((True, False) if k % 2 == 0 else (False, True)):
                t = time.perf_counter()
                r = plan(p.start, p.goal, p.scene_at(0), planner=name, time_limit=a.time_limit, d_safe=p.d_safe,
                         joints=p.joints, seed=0, tighten=tighten)
                res.setdefault((name, tighten), []).append((time.perf_counter() - t, r.length, bool(r.exact_valid)))
    for name in planners:
        on, off = np.array(res[(name, True)]), np.array(res[(name, False)])
        print(f"{name}: plan() median {1e3 * np.median(on[:, 0]):.1f} ms with tighten, {1e3 * np.median(off[:, 0]):.1f} "
              f"ms without (per problem {np.median(on[:, 0] / off[:, 0]):.2f}x); length median {np.median(on[:, 1]):.2f} "
              f"against {np.median(off[:, 1]):.2f} rad; certified {int(on[:, 2].sum())}/{len(on)} and "
              f"{int(off[:, 2].sum())}/{len(off)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
