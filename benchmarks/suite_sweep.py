"""Choose a planner's defaults on the suites' **train** splits (issue 13): a grid of parameter values,
every combination on the first ``--problems`` problems of each family's train split, ``--runs`` seeded
runs each, ``--time-limit`` s per run. Success = an exact solution that verifies on the exact geometry
(the continuous path certified collision-free, inside the joint limits), as in the suite benchmarks.

    python benchmarks/suite_sweep.py DSRRTstar --families finger2,regrasp8 --problems 8 \\
        --grid batch=16,64 rewire_radius=0.5,1.0 --out benchmarks/results/sweep_dsrrtstar.md

Prints (and writes with ``--out``) one row per combination: success per family and overall, the
median solve time of the successful runs and the median time with failures counted at the limit
(the figure the ranking uses after success) and the paired ratio (per run, its time over the same
problem and seed's time with the first combination; the median over runs: robust to a machine whose
speed drifts, since the combinations run interleaved, every one on a problem before the next); then
the median per family. The test splits are never read here: they are for
reporting (``ompl-handnet benchmark benchmarks/configs/suite_<family>.cfg``).
"""
from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def _value(v: str):
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(v.lower(), v)


def run_one(family: str, file: str, planner: str, params: dict, seed: int, time_limit: float) -> tuple[bool, float]:
    """One seeded run on one train problem -> (verified success, solve wall time s)."""
    from ompl_handnet import interrupts
    from ompl_handnet.hand import Hand
    from ompl_handnet.planning.api import _ground_truth, make_setup
    from ompl_handnet.planning.planners import PYTHON_PLANNERS, make_planner
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.planning.verify import verify_path
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path(f"{family}/train") / file, validate=False)
    hand = Hand.load("allegro_left")
    scene = p.scene_at(0)
    ss, space, _ = make_setup(hand, p.start, p.goal, scene, p.d_safe, p.joints)
    extra = dict(seed=seed) if planner in PYTHON_PLANNERS else {}
    ss.setPlanner(make_planner(planner, ss.getSpaceInformation(), **params, **extra))
    t = time.perf_counter()
    interrupts.solve(ss, time_limit)
    elapsed = time.perf_counter() - t
    if not ss.haveExactSolutionPath():
        return False, elapsed
    path = ss.getSolutionPath()
    Q = space.to_full(np.array([space.read(path.getState(i)) for i in range(path.getStateCount())]))
    return bool(verify_path(Q, _ground_truth(hand.name), scene).valid), elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("planner")
    ap.add_argument("--families", default="finger2,regrasp8,fist16,cloud16,random16")
    ap.add_argument("--problems", type=int, default=8, help="first N problems of each train split")
    ap.add_argument("--runs", type=int, default=1, help="seeded runs per problem (seeds 0..runs-1)")
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--grid", nargs="*", default=[], help="NAME=V1,V2,... (the planner's parameters)")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)

    from ompl_handnet.suite.generate import load_index, suite_path

    names = [g.split("=", 1)[0] for g in a.grid]
    values = [[_value(v) for v in g.split("=", 1)[1].split(",")] for g in a.grid]
    families = a.families.split(",")
    problems = {f: [e["file"] for e in load_index(suite_path(f"{f}/train"))["problems"][: a.problems]] for f in families}
    combos = [dict(zip(names, c)) for c in (itertools.product(*values) if values else [()])]
    # interleaved: every combination on a problem before the next problem (order rotated per problem),
    # so a machine whose speed drifts over the sweep slows every combination alike
    res = [{f: [] for f in families} for _ in combos]
    jobs = [(f, file, s) for f in families for file in problems[f] for s in range(a.runs)]
    for n, (f, file, s) in enumerate(jobs):
        for k in np.roll(np.arange(len(combos)), -n):
            res[k][f].append(run_one(f, file, a.planner, combos[k], s, a.time_limit))
    capped = [np.array([t if ok else a.time_limit for f in families for ok, t in r[f]]) for r in res]
    rows = []
    for params, r, c in zip(combos, res, capped):
        allr = [x for f in families for x in r[f]]
        ok_t = [t for ok, t in allr if ok]
        row = dict(params=" ".join(f"{k}={v}" for k, v in params.items()) or "(defaults)",
                   success={f: np.mean([ok for ok, _ in r[f]]) for f in families},
                   overall=float(np.mean([ok for ok, _ in allr])),
                   median_ok=statistics.median(ok_t) if ok_t else float("nan"),
                   median_capped=statistics.median(c.tolist()),
                   ratio=float(np.median(c / capped[0])),
                   family_capped={f: statistics.median([t if ok else a.time_limit for ok, t in r[f]]) for f in families})
        rows.append(row)
        print(row["params"], f"success {row['overall']:.2f}", f"median {row['median_ok']:.3f} s",
              f"capped {row['median_capped']:.3f} s", f"paired ratio {row['ratio']:.3f}", flush=True)
    first = rows[0]["params"]  # the paired ratios' reference
    rows.sort(key=lambda r: (-r["overall"], r["median_capped"]))
    lines = [f"Sweep of {a.planner} on the train splits (first {a.problems} problems of {', '.join(families)}; "
             f"{a.runs} run(s) each, {a.time_limit:g} s; `python benchmarks/suite_sweep.py {' '.join(sys.argv[1:])}`). "
             "Success = exact-verified path. Ranked by success, then the median time with failures at the limit. "
             "Runs interleaved (every combination on a problem before the next); paired ratio: the median over "
             f"runs of the run's time over the same run's with {first} (failures at the limit).", "",
             "| parameters | " + " | ".join(f"success {f}" for f in families) + " | success | median time, solved (s) | "
             "median time, failures at the limit (s) | paired ratio |",
             "|---|" + "---|" * (len(families) + 4)]
    for r in rows:
        lines.append(f"| {r['params']} | " + " | ".join(f"{r['success'][f]:.2f}" for f in families)
                     + f" | {r['overall']:.2f} | {r['median_ok']:.3f} | {r['median_capped']:.3f} | {r['ratio']:.3f} |")
    lines += ["", "Median time per family (s), failures at the limit:", "",
              "| parameters | " + " | ".join(families) + " |", "|---|" + "---|" * len(families)]
    for r in rows:
        lines.append(f"| {r['params']} | " + " | ".join(f"{r['family_capped'][f]:.3f}" for f in families) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
