"""Success rate and median planning time of each planner on a reference problem (issue 5's figure).

Each run: ``ompl_handnet.plan`` with the learned checker, a time limit, and the path verified on the
exact ground truth; a run counts as a success only if it is an exact solution *and* verified
collision-free. Our planners are seeded per run; OMPL's sampler is seeded once per process.

    python benchmarks/planner_success.py [--problem open_hand_to_fist] [--runs 20] [--time-limit 5]
"""
from __future__ import annotations

import argparse
import statistics

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import plan, planner_names
from ompl_handnet.planning import problems

PARAMS = {"RRTConnect": {"range": 0.5}, "RRTstar": {"range": 0.5}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="open_hand_to_fist", choices=["open_hand_to_fist", "middle_finger_2d"])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--planners", nargs="*", default=None)
    args = ap.parse_args()
    P = getattr(problems, args.problem)()
    model = DistanceModel.load("allegro_left")
    names = args.planners or [n for n in planner_names() if n != "PRMstar"] + ["PRMstar"]
    print(f"{args.problem}: {args.runs} runs per planner, {args.time_limit} s limit, d_safe {P.d_safe * 1e3:.0f} mm")
    print(f"{'planner':<22s} {'success':>8s} {'median time s (successes)':>26s} {'median length rad':>18s}")
    for name in names:
        ok, times, lengths = 0, [], []
        for seed in range(args.runs):
            r = plan(P.start, P.goal, P.scene, planner=name, time_limit=args.time_limit, d_safe=P.d_safe,
                     joints=P.joints, seed=seed, model=model, **PARAMS.get(name, {}))
            if r.solved and r.exact_valid:
                ok += 1
                times.append(r.time)
                lengths.append(r.length)
        med = f"{statistics.median(times):.2f}" if times else "-"
        medl = f"{statistics.median(lengths):.2f}" if lengths else "-"
        print(f"{name:<22s} {ok / args.runs:>8.2f} {med:>26s} {medl:>18s}", flush=True)


if __name__ == "__main__":
    main()
