"""Query time of two weights files side by side: does a new model cost what the old one did?

Issue 15 lets a more accurate model cost at most 20 % more query time. This times
``DistanceModel.min_distance`` (the public call, default precision, with and without gradients) for
each weights file on the same inputs, alternating the two files repeat by repeat so that the
machine's drift hits both alike: single states, planner-sized batches (64, 1,024: the compiled
call) and the paper's batch of 10,000 (torch), each with one obstacle point (the paper's count) and
with the 16d_static problem's spheres as 48 surface points. States: the straight start-goal path of
16d_static plus N(0, 0.1 rad) noise, clipped to the limits. Prints medians and the ratio new / old.

    python benchmarks/weights_speed.py OLD.safetensors NEW.safetensors [--repeats 15]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.scenefile import load_scene
from verify_speed import surface_points  # benchmarks/verify_speed.py

SIZES = (1, 64, 1024, 10_000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    models = {"old": DistanceModel.load(a.old), "new": DistanceModel.load(a.new)}
    hand, p = models["old"].hand, load_scene("16d_static")
    rng = np.random.default_rng(a.seed)
    path = p.start + np.linspace(0, 1, max(SIZES))[:, None] * (p.goal - p.start)
    pool = np.clip(path + rng.normal(0, 0.1, path.shape), hand.lower, hand.upper)
    pts = surface_points(p.scene)
    obstacles = {"1 point": (rng.uniform([-0.02, -0.08, 0.0], [0.12, 0.08, 0.2], size=(1, 3)), None),
                 "48 points": (pts.points, pts.radii)}
    print(f"# weights_speed: median ms per call over {a.repeats} alternating repeats; old = {a.old}, new = {a.new}\n")
    print("| obstacles | batch | gradient | old (ms) | new (ms) | new / old |")
    print("|---|---|---|---|---|---|")
    for name, (X, r) in obstacles.items():
        for B in SIZES:
            Q = pool[rng.choice(len(pool), B, replace=False)] if B > 1 else pool[B]
            for grad in (False, True):
                calls = {k: (lambda m=m: m.min_distance(Q, X, grad=grad, radii=r)) for k, m in models.items()}
                for f in calls.values():
                    f()  # warm-up (compiles on first use)
                reps = a.repeats * (20 if B == 1 else 1)
                ts = {k: [] for k in calls}
                for _ in range(reps):
                    for k, f in calls.items():
                        t = time.perf_counter()
                        f()
                        ts[k].append(time.perf_counter() - t)
                old, new = (statistics.median(ts[k]) * 1e3 for k in ("old", "new"))
                print(f"| {name} | {B:,} | {'yes' if grad else 'no'} | {old:.3f} | {new:.3f} | {new / old:.2f} |",
                      flush=True)


if __name__ == "__main__":
    main()
