"""Speed of the validity checkers inside OMPL: learned (HandValidityChecker), exact (ExactValidityChecker)
and the hand as spheres (SphereValidityChecker, coarse and covering).

- isValid calls/s when OMPL's C++ planners call the checker (RRTConnect on the 16-D open-hand ->
  fist problem for a fixed time, calls counted by the checker; the planner's own work is included,
  as a user sees it; "-" where the checker rejects the start or the goal, as the sphere models do);
- isValid calls/s on uniform random states (``si.isValid`` on one state at a time, every checker);
- states/s through the batched motion validator (random edges of 0.1-0.3 rad at a resolution of
  0.01 rad, states counted);
- the ratios to the exact checker. Medians of --repeats runs.

    python benchmarks/checker_speed.py [--time 3] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ompl_handnet import GroundTruth, Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import (BatchMotionValidator, ExactValidityChecker, HandValidityChecker,
                                   SphereValidityChecker, make_space)
from ompl_handnet.planning.problems import open_hand_to_fist


def planner_calls(make_checker, hand, seconds: float, seed: int) -> float:
    problem = open_hand_to_fist()
    ou.RNG.setSeed(seed)
    space = make_space(hand)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    chk = make_checker(si, space, problem)
    ss.setStateValidityChecker(chk)
    ss.setStartAndGoalStates(space.new_state(si, problem.start), space.new_state(si, problem.goal), 1e-3)
    ss.setPlanner(og.RRTConnect(si))
    ss.setup()
    if not (chk.valid(problem.start[None])[0] and chk.valid(problem.goal[None])[0]):
        return float("nan")  # the planner would stop at once: "Invalid start" / "Invalid goal"
    t = time.perf_counter()
    ss.solve(seconds)
    return chk.state_checks / (time.perf_counter() - t)


def random_calls(make_checker, hand, n: int, seed: int) -> float:
    """isValid calls/s, one uniform random state at a time through the SpaceInformation."""
    problem = open_hand_to_fist()
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    chk = make_checker(si, space, problem)
    si.setStateValidityChecker(chk)
    si.setup()
    Q = hand.sample(n, np.random.default_rng(seed))
    states = [si.allocState() for _ in range(n)]
    for st, q in zip(states, Q):
        space.write(st, q)
    t = time.perf_counter()
    for st in states:
        si.isValid(st)
    return n / (time.perf_counter() - t)


def motion_states(make_checker, hand, n_edges: int, seed: int) -> float:
    problem = open_hand_to_fist()
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    chk = make_checker(si, space, problem)
    si.setStateValidityChecker(chk)
    mv = BatchMotionValidator(si, chk)
    si.setMotionValidator(mv)
    si.setup()
    rng = np.random.default_rng(seed)
    A = hand.sample(n_edges, rng)
    d = rng.normal(size=A.shape)
    B = np.clip(A + d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.1, 0.3, (n_edges, 1)), hand.lower, hand.upper)
    a, b = si.allocState(), si.allocState()
    t = time.perf_counter()
    for x, y in zip(A, B):
        space.write(a, x)
        space.write(b, y)
        mv.checkMotion(a, b)
    return mv.states / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=3.0, help="planning time per run (s)")
    ap.add_argument("--edges", type=int, default=300)
    ap.add_argument("--states", type=int, default=1000, help="random states for the isValid calls/s column")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    hand = Hand.load("allegro_left")
    model = DistanceModel.load("allegro_left")
    gt = GroundTruth(hand, workers=0, progress=False)
    makers = {
        "learned (HandValidityChecker)": lambda si, sp, p: HandValidityChecker(si, model, p.scene, p.d_safe, space=sp),
        "exact (ExactValidityChecker)": lambda si, sp, p: ExactValidityChecker(si, gt, p.scene, p.d_safe, space=sp),
        "spheres:coarse": lambda si, sp, p: SphereValidityChecker(si, hand, p.scene, p.d_safe, space=sp, spheres="coarse"),
        "spheres:covering": lambda si, sp, p: SphereValidityChecker(si, hand, p.scene, p.d_safe, space=sp,
                                                                    spheres="covering"),
    }
    res = {}
    for name, mk in makers.items():
        calls = statistics.median(planner_calls(mk, hand, args.time, s) for s in range(args.repeats))
        rand = statistics.median(random_calls(mk, hand, args.states, s) for s in range(args.repeats))
        states = statistics.median(motion_states(mk, hand, args.edges, s) for s in range(args.repeats))
        res[name] = (calls, rand, states)
    print(f"validity checking speed, 16-D open hand -> fist (4 obstacle spheres), median of {args.repeats}")
    print(f"{'checker':<32s} {'isValid calls/s in RRTConnect':>30s} {'isValid calls/s, random':>24s} "
          f"{'states/s, batched motions':>27s}")
    fmt = lambda v, w: f"{'-':>{w}s}" if not np.isfinite(v) else f"{v:{w},.0f}"
    for name, (c, r, s) in res.items():
        print(f"{name:<32s} {fmt(c, 30)} {fmt(r, 24)} {fmt(s, 27)}")
    ratio = lambda a, b, w: f"{'-':>{w}s}" if not np.isfinite(a) else f"{a / b:{w}.1f}"
    ex = res["exact (ExactValidityChecker)"]
    for name, v in res.items():
        if not name.startswith("exact"):
            print(f"{'ratio ' + name.split(' ')[0] + ' / exact':<32s} {ratio(v[0], ex[0], 30)} {ratio(v[1], ex[1], 24)} "
                  f"{ratio(v[2], ex[2], 27)}")


if __name__ == "__main__":
    main()
