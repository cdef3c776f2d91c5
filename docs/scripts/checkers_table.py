"""Print docs/results.md's checker tables (planner x checker) from the checkers_* benchmark databases.

    python docs/scripts/checkers_table.py benchmarks/results/checkers_2d.db [...]

A cell: verified successes / runs, the median time and path length over them, and why the other runs
failed (OMPL's status: "approximate" = the time ran out with a partial path, "timeout" = nothing at
all, "invalid start/goal" = the checker refused it; "[n past T s]": successes returned after the
limit). A planner entry absent from a checker's experiment is "not run".
"""
from __future__ import annotations

import argparse
import sqlite3
from collections import Counter

import numpy as np

CHECKERS = [("learned", ""), ("exact", "exact"), ("spheres:coarse", "coarse"), ("spheres:covering", "covering")]


def table(db: str) -> str:
    con = sqlite3.connect(db)
    try:
        status = dict(con.execute("SELECT value, description FROM enums WHERE name = 'status'").fetchall())
        limit = con.execute("SELECT MAX(timelimit) FROM experiments").fetchone()[0]
        rows = con.execute("""SELECT p.name, r.status, r.time, r.solution_length, r.verified_success
                              FROM runs r JOIN plannerConfigs p ON p.id = r.plannerid""").fetchall()
    finally:
        con.close()
    runs: dict = {}
    for name, st, t, length, ok in rows:
        runs.setdefault(name.removeprefix("geometric_"), []).append((status.get(st, "?"), t, length, ok))
    planners = list(dict.fromkeys(n.split(".", 1)[0] for n in runs))
    out = ["| planner | " + " | ".join(c for c, _ in CHECKERS) + " |", "|---" * (len(CHECKERS) + 1) + "|"]
    for p in planners:
        cells = []
        for _, suffix in CHECKERS:
            r = runs.get(f"{p}.{suffix}" if suffix else p)
            if r is None:
                cells.append("not run")
                continue
            good = [x for x in r if x[3]]
            cell = f"{len(good)}/{len(r)}"
            if good:
                cell += f", {np.median([x[1] for x in good]):.2f} s, {np.median([x[2] for x in good]):.2f} rad"
            why = Counter(x[0].lower().replace(" solution", "") for x in r if not x[3])
            if why:
                cell += "; " + ", ".join(f"{n}× {w}" for w, n in why.items())
            late = sum(1 for x in good if x[1] > limit)
            if late:
                cell += f" [{late} past {limit:g} s]"
            cells.append(cell)
        out.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db", nargs="+")
    for db in ap.parse_args().db:
        print(f"#### {db.rsplit('/', 1)[-1].removesuffix('.db')}\n\n{table(db)}\n")


if __name__ == "__main__":
    main()
