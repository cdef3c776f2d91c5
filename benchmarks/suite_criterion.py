"""Issue 13's comparison of each paper planner with OMPL's RRTConnect on the same learned checker, per
suite database: faster at the median, or — if slower — paths at least 30 % shorter at equal success.

    python benchmarks/suite_criterion.py benchmarks/results/test50/suite_{fist16,cloud16,random16,dynamic16}.db
    python benchmarks/suite_criterion.py my_run.db --suite my_suite    # problems of `ompl-handnet suite generate ... --out my_suite`

Per family and paper planner (DSRRTstar, DynamicPRMstar) against ``RRTConnect`` in the same database:
verified success of each; the median solve time of the successful runs of each and their ratio; the
median path length (after OMPL's simplification where the benchmark simplified) of each and how
much shorter the paper planner's is, as the ratio of the medians and as the median over the problems
both solved of the per-problem ratio; which of the two conditions holds. Last, the straight-line
distance from start to goal (median over the problems, from the suite's problem files): the length
the 30 % condition asks for, ``0.7 x`` RRTConnect's median, is given as a multiple of it — no path
is shorter than the straight line, so a multiple below 1 cannot be met.
"""
from __future__ import annotations

import argparse

import numpy as np

PAPER = ("DSRRTstar", "DynamicPRMstar")
REFERENCE = "RRTConnect"


def _straight(family: str, problems, folders=()) -> float:
    """Median start-goal distance (rad) of the named problems, from the first of ``folders`` (suite folders
    with an index) or of ``family``'s shipped splits that holds them all (NaN if none does)."""
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import load_index, suite_path

    for where in [*folders, suite_path(f"{family}/test"), suite_path(f"{family}/train")]:
        by_name = {e["name"]: e["path"] for e in load_index(where)["problems"]}
        if all(p in by_name for p in problems):
            d = []
            for p in problems:
                s = load_scene(by_name[p], validate=False)
                d.append(float(np.linalg.norm(s.goal - s.start)))
            return float(np.median(d))
    return float("nan")


def rows(db: str, folders=()) -> list[dict]:
    from ompl_handnet.benchmark.suites import load_suite_runs

    runs = load_suite_runs(db)
    out = []
    for fam in dict.fromkeys(f for f, _ in runs):
        ref = runs.get((fam, REFERENCE))
        if ref is None:
            continue
        ok_r = ref["success"] == 1
        t_r, l_r = float(np.median(ref["time"][ok_r])), float(np.median(ref["length"][ok_r]))
        straight = _straight(fam, list(dict.fromkeys(ref["problem"])), folders)
        for name in PAPER:
            d = runs.get((fam, name))
            if d is None:
                continue
            ok = d["success"] == 1
            t, length = float(np.median(d["time"][ok])), float(np.median(d["length"][ok]))
            per = {}
            for a, la, s in zip(d["problem"], d["length"], ok):
                if s:
                    per.setdefault(a, []).append(la)
            ref_per = {}
            for a, la, s in zip(ref["problem"], ref["length"], ok_r):
                if s:
                    ref_per.setdefault(a, []).append(la)
            paired = [np.median(per[a]) / np.median(ref_per[a]) for a in per if a in ref_per]
            equal = ok.mean() >= ok_r.mean()
            faster, shorter = t < t_r, equal and length <= 0.7 * l_r
            out.append(dict(family=fam, planner=name, success=ok.mean(), ref_success=ok_r.mean(), time=t, ref_time=t_r,
                            length=length, ref_length=l_r, paired=float(np.median(paired)), straight=straight,
                            holds="faster" if faster else ("30 % shorter" if shorter else "neither")))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("databases", nargs="+")
    ap.add_argument("--suite", nargs="*", default=[], help="suite folders (with index.json) that hold the problems "
                    "of databases not run on the shipped splits")
    a = ap.parse_args(argv)
    print("| family | planner | success (RRTConnect) | median time, ms (RRTConnect) | time ratio | median length, rad "
          "(RRTConnect) | shorter by (medians / per problem) | 0.7 x RRTConnect's length / straight line | holds |")
    print("|---|---|---|---|---|---|---|---|---|")
    for db in a.databases:
        for r in rows(db, a.suite):
            print(f"| {r['family']} | {r['planner']} | {r['success']:.2f} ({r['ref_success']:.2f}) | "
                  f"{r['time'] * 1e3:.1f} ({r['ref_time'] * 1e3:.1f}) | {r['time'] / r['ref_time']:.2f} | "
                  f"{r['length']:.2f} ({r['ref_length']:.2f}) | {1 - r['length'] / r['ref_length']:.0%} / "
                  f"{1 - r['paired']:.0%} | {0.7 * r['ref_length'] / r['straight']:.2f} | {r['holds']} |")


if __name__ == "__main__":
    main()
