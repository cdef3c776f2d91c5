"""Path tightening (``ompl_handnet.planning.tighten``) on a suite split: each paper planner with and
without it, OMPL's RRTConnect, and RRTConnect's path tightened afterwards, all with the learned
checker, every path then simplified by OMPL as the benchmarks do (``simplify = true``).

    python benchmarks/tighten_split.py --families fist16,cloud16,random16 --problems 25          # train split
    python benchmarks/tighten_split.py --split test --problems 50 --out tighten_test.md

Per family and entry: verified success (the exact geometry), the median solve time (ms; with
tightening, its time is in the solve's), the median path length (rad, after OMPL's
simplification) and as a multiple of the straight line from start to goal, the median over problems
of the length over RRTConnect's on the same problem, and how often the tightened path was kept (it is
dropped where it is not valid on the learned checker or not shorter). Every entry runs on a problem
before the next problem (order rotated), seed 0.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

ENTRIES = ("DSRRTstar", "DSRRTstar tighten=false", "DynamicPRMstar", "DynamicPRMstar tighten=false", "RRTConnect",
           "RRTConnect + tighten_path")


def run(hand, gt, p, entry: str, time_limit: float) -> dict:
    from ompl import geometric as og

    from ompl_handnet import interrupts
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.planners import PYTHON_PLANNERS, make_planner
    from ompl_handnet.planning.tighten import tighten_path
    from ompl_handnet.planning.verify import verify_path

    name, *opts = entry.replace(" + tighten_path", "").split()
    params = {k: v == "true" for k, v in (o.split("=") for o in opts)}
    scene = p.scene_at(0)
    ss, space, chk = make_setup(hand, p.start, p.goal, scene, p.d_safe, p.joints)
    pl = make_planner(name, ss.getSpaceInformation(), **params, **(dict(seed=0) if name in PYTHON_PLANNERS else {}))
    ss.setPlanner(pl)
    ss.setup()
    t = time.perf_counter()
    interrupts.solve(ss, time_limit)
    kept = getattr(pl, "counters", {}).get("tightened")
    if ss.haveExactSolutionPath() and entry.endswith("+ tighten_path"):
        sol = og.PathGeometric(ss.getSolutionPath())  # a copy: the problem's solutions are replaced below
        r = tighten_path(np.array([space.read(sol.getState(i)) for i in range(sol.getStateCount())]), chk)
        kept = r.tightened
        si = ss.getSpaceInformation()
        out, s = og.PathGeometric(si), si.allocState()
        for row in r.path:
            space.write(s, row)
            out.append(s)  # copies
        pdef = ss.getProblemDefinition()
        pdef.clearSolutionPaths()
        pdef.addSolutionPath(out, False, 0.0, name)
    elapsed = time.perf_counter() - t
    if not ss.haveExactSolutionPath():
        return dict(ok=False, time=elapsed)
    ss.simplifySolution()
    path = ss.getSolutionPath()
    Q = np.array([space.read(path.getState(i)) for i in range(path.getStateCount())])
    length = float(np.linalg.norm(np.diff(Q, axis=0), axis=1).sum())
    ok = bool(verify_path(space.to_full(Q), gt, scene).valid)
    return dict(ok=ok, time=elapsed, length=length, straight=float(np.linalg.norm(Q[-1] - Q[0])), kept=kept)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default="fist16,cloud16,random16")
    ap.add_argument("--split", default="train", choices=("train", "test"))
    ap.add_argument("--problems", type=int, default=25, help="first N problems of each family's split")
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--entries", default=",".join(ENTRIES))
    ap.add_argument("--out", help="also write the table here (markdown)")
    a = ap.parse_args(argv)

    from tqdm import tqdm

    from ompl_handnet.hand import Hand
    from ompl_handnet.planning.api import _ground_truth
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import load_index, suite_path

    hand = Hand.load("allegro_left")
    gt = _ground_truth(hand.name)
    entries = a.entries.split(",")
    lines = [f"Tightening on the {a.split} splits (first {a.problems} problems per family, {a.time_limit:g} s, seed 0; "
             f"`python benchmarks/tighten_split.py --families {a.families} --split {a.split} --problems {a.problems}`). "
             "Lengths after OMPL's simplification; success = verified on the exact geometry.", "",
             "| family | entry | success | median time (ms) | median length (rad) | x straight line | length / RRTConnect's "
             "(median per problem) | tightened path kept |", "|---|---|---|---|---|---|---|---|"]
    for fam in a.families.split(","):
        folder = suite_path(f"{fam}/{a.split}")
        problems = [load_scene(folder / e["file"], validate=False) for e in load_index(folder)["problems"][: a.problems]]
        res = {e: [] for e in entries}
        for k, p in enumerate(tqdm(problems, desc=fam, leave=False)):
            for e in np.roll(entries, -k):
                res[e].append(run(hand, gt, p, e, a.time_limit))
        ref = res.get("RRTConnect")
        for e in entries:
            r = res[e]
            ok = [x for x in r if x["ok"]]
            t = np.median([x["time"] for x in ok]) * 1e3 if ok else float("nan")
            L = np.median([x["length"] for x in ok]) if ok else float("nan")
            xs = np.median([x["length"] / x["straight"] for x in ok]) if ok else float("nan")
            per = [x["length"] / y["length"] for x, y in zip(r, ref or []) if x["ok"] and y["ok"]]
            kept = [bool(x["kept"]) for x in ok if x.get("kept") is not None]
            lines.append(f"| {fam} | {e} | {len(ok)}/{len(r)} | {t:.1f} | {L:.2f} | {xs:.3f} | "
                         f"{np.median(per):.3f} | {f'{np.mean(kept):.0%}' if kept else '–'} |")
            print(lines[-1], flush=True)
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
