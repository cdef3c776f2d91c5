"""Speed of the exact ground truth (GroundTruth): configurations per second and µs per configuration.

Measures ``self_distances`` and ``point_distances`` with 1, 10 and 100 points per configuration, in one
process and with all cores (worker processes, warmed up before timing). Each figure is the median of
``--repeats`` runs. Target (issue 2): >= 1,500 self-distance configurations/s per core.

    python benchmarks/groundtruth_speed.py [--hand allegro_left] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from ompl_handnet import GroundTruth, Hand
from timing import median_seconds  # benchmarks/timing.py


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hand", default="allegro_left")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    hand = Hand.load(args.hand)
    cores = os.cpu_count() or 1
    rng = np.random.default_rng(args.seed)
    serial = GroundTruth(hand, workers=0, progress=False)
    parallel = GroundTruth(hand, workers=cores, progress=False)
    # cases: (label, configurations, points per configuration)
    cases = [("self_distances", 3000, 0), ("point_distances, 1 point", 3000, 1),
             ("point_distances, 10 points", 1000, 10), ("point_distances, 100 points", 200, 100)]
    print(f"GroundTruth speed, hand {hand.name}, {len(serial.geometry.bodies)} bodies, "
          f"{len(serial.geometry.self_pairs)} self pairs; {cores} cores; median of {args.repeats}")
    print(f"{'query':<30s} {'1 process cfg/s':>16s} {'us/cfg':>9s} {f'{cores} workers cfg/s':>18s} {'us/cfg':>9s} {'speed-up':>9s}")
    for label, B, N in cases:
        Q = hand.sample(B, rng)
        X = rng.uniform([-0.04, -0.09, -0.1], [0.12, 0.09, 0.24], size=(B, N, 3))

        def call(gt):
            return gt.self_distances(Q) if N == 0 else gt.point_distances(Q, X)

        call(parallel)  # start and warm the workers
        t1 = median_seconds(lambda: call(serial), args.repeats, warmup=False)
        tp = median_seconds(lambda: call(parallel), args.repeats, warmup=False)
        print(f"{label:<30s} {B / t1:16,.0f} {t1 / B * 1e6:9.1f} {B / tp:18,.0f} {tp / B * 1e6:9.1f} {t1 / tp:8.2f}x")
    parallel.close()
    print("target: >= 1,500 self-distance configurations/s per core (paper's FCL baseline: 11 ms per configuration)")


if __name__ == "__main__":
    main()
