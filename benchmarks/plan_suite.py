"""Wall time of the public call ``plan()`` (solve and the exact certification of its path) on the
first ``--problems`` problems of each family's **train** split; prints one JSON line
``{family: [seconds per problem]}`` (a failed or uncertified plan counts as the time limit). For a
before/after, run it in the old checkout and in this tree alternately, twice each, and compare the
per-family medians:

    PYTHONPATH=../base python benchmarks/plan_suite.py DSRRTstar    # from ../base (git worktree)
    python benchmarks/plan_suite.py DSRRTstar
"""
from __future__ import annotations

import argparse
import json
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("planner", nargs="?", default="DSRRTstar")
    ap.add_argument("--families", default="fist16,cloud16,random16,regrasp8,finger2,dynamic16")
    ap.add_argument("--problems", type=int, default=4)
    ap.add_argument("--time-limit", type=float, default=5.0)
    a = ap.parse_args(argv)

    from ompl_handnet.planning import plan
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import load_index, suite_path

    problems = []
    for fam in a.families.split(","):
        folder = suite_path(f"{fam}/train")
        problems += [(fam, load_scene(folder / e["file"], validate=False))
                     for e in load_index(folder)["problems"][: a.problems]]
    p = problems[0][1]  # the first call loads the hand, model and ground truth: not timed
    plan(p.start, p.goal, p.scene_at(0), planner=a.planner, time_limit=1.0, d_safe=p.d_safe, joints=p.joints, seed=0)
    out: dict[str, list[float]] = {}
    for fam, p in problems:
        t = time.perf_counter()
        r = plan(p.start, p.goal, p.scene_at(0), planner=a.planner, time_limit=a.time_limit, d_safe=p.d_safe,
                 joints=p.joints, seed=0)
        out.setdefault(fam, []).append(time.perf_counter() - t if r.exact_valid else a.time_limit)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
