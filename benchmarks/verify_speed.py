"""Exact path verification: the certified continuous check vs sampling every 0.01 rad (issue 14).

Paths: 16-D solutions of the shipped 16d_static problem (RRTConnect and DynamicPRMstar with the learned
checker, ``--paths`` seeds each, as ``plan()`` returns them), verified against the scene's 4 spheres
(8 mm) and against the same obstacles as 48 surface points (12 per sphere, radius 0). Per path, the
median over ``--repeats`` of ``verify_path(method="certify")`` and ``verify_path(method="sample",
resolution=0.01)`` on one process (the ground truth with ``workers=0``), the states each evaluated,
and whether they agree. Target (issue 14): <= 50 ms per path.

    python benchmarks/verify_speed.py [--paths 5] [--repeats 3] [--out benchmarks/results/verify_speed.md]
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ompl_handnet import GroundTruth
from ompl_handnet.planning import Scene, plan
from ompl_handnet.planning.scenefile import load_scene
from ompl_handnet.planning.verify import verify_path
from timing import median_seconds  # benchmarks/timing.py


def surface_points(scene: Scene, per_sphere: int = 12) -> Scene:
    """The scene's spheres as points on their surfaces (a Fibonacci sphere each), radius 0."""
    k = np.arange(per_sphere) + 0.5
    z = 1 - 2 * k / per_sphere
    phi = np.pi * (1 + 5**0.5) * k
    u = np.c_[np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z]
    pts = (scene.points[:, None] + scene.radii[:, None, None] * u[None]).reshape(-1, 3)
    return Scene(pts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=5, help="seeds per planner")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    a = ap.parse_args()

    p = load_scene("16d_static")
    paths = []
    for planner in ("RRTConnect", "DynamicPRMstar"):
        for seed in range(a.paths):
            r = plan(p.start, p.goal, p.scene, planner=planner, time_limit=a.time_limit, d_safe=p.d_safe, seed=seed,
                     verify=False)
            if r.solved:
                paths.append(r.path)
    gt = GroundTruth("allegro_left", workers=0)
    scenes = {"4 spheres": p.scene, "48 points": surface_points(p.scene)}
    lines = ["| obstacles | method | median ms / path | max ms | median states | valid | agree |", "|---|---|---|---|---|---|---|"]
    for name, sc in scenes.items():
        res = {m: [] for m in ("certify", "sample")}
        for P in paths:
            for m in res:
                chk = verify_path(P, gt, sc, method=m)
                t = median_seconds(lambda: verify_path(P, gt, sc, method=m), a.repeats)
                res[m].append((t, chk.n_states, chk.valid))
        agree = sum(c[2] == s[2] for c, s in zip(res["certify"], res["sample"]))
        for m, rows in res.items():
            ts = [r[0] * 1e3 for r in rows]
            lines.append(f"| {name} | {m} | {statistics.median(ts):.1f} | {max(ts):.1f} | "
                         f"{statistics.median([r[1] for r in rows]):.0f} | {sum(r[2] for r in rows)}/{len(rows)} | "
                         f"{agree}/{len(rows)} |")
    table = "\n".join(lines)
    print(f"{len(paths)} paths of 16d_static (lengths {min(map(len, paths))}-{max(map(len, paths))} waypoints)")
    print(table)
    if a.out:
        a.out.write_text(f"# verify_speed ({time.strftime('%Y-%m-%d')})\n\n`python benchmarks/verify_speed.py"
                         f" --paths {a.paths} --repeats {a.repeats}`: {len(paths)} paths.\n\n{table}\n")


if __name__ == "__main__":
    main()
