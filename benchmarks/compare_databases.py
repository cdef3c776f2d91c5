"""Compare two benchmark databases of the same config: did a change keep success and path lengths?

    python benchmarks/compare_databases.py OLD.db NEW.db

Per experiment and planner: the verified success rate, the median solution length over verified
runs, how many runs have the same length in both (run by run: a seeded planner that solves before the
time limit repeats its path), and the median time; for dynamic scenes the
replanning table's steps with a path and valid commands per planner. Lengths count as the same
within :data:`SAME` (the 6 significant digits OMPL's log keeps, one unit in the last). Planners that use their whole
time (OMPL's RRTstar, PRMstar) do not repeat run by run; the others do unless a run hit the limit.
"""
from __future__ import annotations

import argparse
import sqlite3

import numpy as np


#: relative difference of two lengths counted as the same: the databases keep 6 significant digits
#: (OMPL's log), so one unit in the last of them
SAME = 1e-5


def runs(db: str) -> dict[tuple[str, str], list[tuple]]:
    """``{(experiment, planner): [(verified, length, time), ...]}`` in run order."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    q = ("SELECT e.name, p.name, r.verified_success, r.solution_length, r.time FROM runs r "
         "JOIN plannerConfigs p ON p.id = r.plannerid JOIN experiments e ON e.id = r.experimentid ORDER BY r.id")
    out: dict = {}
    for e, p, v, length, t in con.execute(q):
        out.setdefault((e, p), []).append((bool(v), length, t))
    return out


def replanning(db: str) -> dict[str, tuple]:
    """``{planner: (steps, steps with a path, valid commands)}`` (empty for static scenes)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT planner, COUNT(*), SUM(feasible), SUM(command_valid) FROM replanning GROUP BY planner")
        return {r[0]: r[1:] for r in rows}
    except sqlite3.OperationalError:
        return {}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--by-planner", action="store_true",
                    help="one row per planner over all experiments (a suite: one experiment per problem)")
    a = ap.parse_args(argv)
    old, new = runs(a.old), runs(a.new)
    if a.by_planner:  # pool the experiments (in the old database's order, run order kept within each)
        keys = list(old)
        pooled = lambda d, p: [r for k in keys if k[1] == p for r in d.get(k, [])]
        names = list(dict.fromkeys(p for _, p in keys))
        old, new = ({("all", p): pooled(d, p) for p in names} for d in (old, new))
    med = lambda xs: f"{np.median(xs):.3f}" if len(xs) else "–"
    print("| experiment | planner | success | median length (rad) | same length, run by run | median time (s) |")
    print("|---|---|---|---|---|---|")
    for key, A in old.items():
        B = new.get(key, [])
        same = sum(1 for x, y in zip(A, B) if x[0] and y[0] and abs(x[1] - y[1]) <= SAME * abs(x[1]))
        both = sum(1 for x, y in zip(A, B) if x[0] and y[0])
        print(f"| {key[0]} | {key[1].removeprefix('geometric_')} | {np.mean([x[0] for x in A]):.2f} -> "
              f"{np.mean([y[0] for y in B]) if B else float('nan'):.2f} | {med([x[1] for x in A if x[0]])} -> "
              f"{med([y[1] for y in B if y[0]])} | {same}/{both} | {med([x[2] for x in A])} -> {med([y[2] for y in B])} |")
    ro, rn = replanning(a.old), replanning(a.new)
    for p in ro:
        print(f"replanning {p}: steps, with a path, valid commands {ro[p]} -> {rn.get(p)}")


if __name__ == "__main__":
    main()
