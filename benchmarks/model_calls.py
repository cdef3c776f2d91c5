"""The learned model's public call at the batch sizes planners use (issue 14's first rows).

``DistanceModel.min_distance`` (numpy in, numpy out, the default precision) on the shipped 16d_static
problem's obstacles as 48 surface points (12 per sphere, radius 0): one state, without and with
gradients, and per state at batches of 64 and 4,096. States: the straight start-goal path plus
N(0, 0.1 rad) noise, clipped to the limits. Medians of --repeats timings of --calls calls each. Only
public API, so the same script times any version of the package (``PYTHONPATH=<checkout>``).

    python benchmarks/model_calls.py [--repeats 5]
"""
from __future__ import annotations

import argparse

import numpy as np

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.scenefile import load_scene
from timing import median_seconds  # benchmarks/timing.py
from verify_speed import surface_points  # benchmarks/verify_speed.py


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    model = DistanceModel.load("allegro_left")
    hand, p = model.hand, load_scene("16d_static")
    sc = surface_points(p.scene)
    X, r = sc.points, sc.radii
    rng = np.random.default_rng(a.seed)
    path = p.start + np.linspace(0, 1, 4096)[:, None] * (p.goal - p.start)
    Q = np.clip(path + rng.normal(0, 0.1, path.shape), hand.lower, hand.upper)
    singles = Q[rng.choice(len(Q), 200, replace=False)]

    def one_at_a_time(grad):
        for q in singles:
            model.min_distance(q, X, grad=grad, radii=r)

    rows = [("single query", median_seconds(lambda: one_at_a_time(False), a.repeats) / len(singles)),
            ("single query, with gradient", median_seconds(lambda: one_at_a_time(True), a.repeats) / len(singles))]
    for B in (64, 4096):
        Qb = Q[rng.choice(len(Q), B, replace=False)]
        rows.append((f"per state at batch {B}", median_seconds(lambda: model.min_distance(Qb, X, radii=r), a.repeats) / B))
        rows.append((f"per state at batch {B}, with gradient",
                     median_seconds(lambda: model.min_distance(Qb, X, grad=True, radii=r), a.repeats) / B))
    print(f"# model_calls: DistanceModel.min_distance, 16d_static as 48 points, median of {a.repeats}\n")
    print("| call | µs |")
    print("|---|---|")
    for name, t in rows:
        print(f"| {name} | {t * 1e6:.1f} |")


if __name__ == "__main__":
    main()
