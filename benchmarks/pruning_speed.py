"""What the exact capsule bounds save: DistanceModel.min_distance with and without pruning.

On the 16-D benchmark scene (four 8 mm spheres, or with --surface K the same spheres as K surface
points each), for batches of states near the open hand -> fist
line (the states planners query: the line plus N(0, 0.2 rad) noise, inside the limits), in the
checker's float32: time per call without and with pruning, without and with gradients, the ratio,
the fraction of point rows whose bound is below the self distance (an upper bound of the rows
evaluated), the states whose minimum pruning changed (where the network predicts a row closer than
its exact bound allows; docs/models.md) and the largest difference of the results. Medians of
repeated runs, both variants timed in the same run.

    python benchmarks/pruning_speed.py [--scene 16d_static] [--surface 12] [--repeats 20]
"""
from __future__ import annotations

import argparse

import numpy as np

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.scenefile import load_scene
from timing import median_seconds  # benchmarks/timing.py
from verify_speed import surface_points  # benchmarks/verify_speed.py

SIZES = [1, 8, 32, 64, 256, 1_000, 4_000, 16_000]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="16d_static")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--surface", type=int, default=0, help="each sphere as this many surface points (0: spheres)")
    args = ap.parse_args()
    model = DistanceModel.load(precision="float32")
    p = load_scene(args.scene, validate=False)
    sc = surface_points(p.scene, args.surface) if args.surface else p.scene
    X, r = sc.points, sc.radii
    rng = np.random.default_rng(args.seed)
    line = p.start + np.linspace(0.0, 1.0, 10_000)[:, None] * (p.goal - p.start)
    print(f"{args.scene}: {len(X)} obstacle {'points' if args.surface else 'spheres'}; time per call (ms), "
          f"median of {args.repeats}")
    print(f"{'states':>7s} {'full':>8s} {'pruned':>8s} {'ratio':>6s} {'full+g':>8s} {'pruned+g':>8s} {'ratio':>6s} "
          f"{'rows kept':>9s} {'changed':>7s} {'max |diff| (m)':>14s}")
    for B in SIZES:
        Q = np.clip(line[rng.integers(0, len(line), B)] + rng.normal(0.0, 0.2, (B, p.start.size)),
                    model.hand.lower, model.hand.upper)
        row, out = {}, {}
        for prune in (False, True):
            model.prune = prune
            reps = args.repeats if B <= 4_000 else max(3, args.repeats // 4)
            row[prune] = median_seconds(lambda: model.min_distance(Q, X, radii=r), reps) * 1e3
            row[(prune, "g")] = median_seconds(lambda: model.min_distance(Q, X, grad=True, radii=r), reps) * 1e3
            out[prune] = model.min_distance(Q, X, grad=True, radii=r)
        model.prune = True
        lb = model.spheres.point_lower_bounds(Q, X, r)
        kept = float((lb < np.atleast_1d(model.self_distances(Q)).reshape(B, -1).min(1)[:, None, None]).mean())
        diff = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) for a, b in zip(out[False], out[True]))
        changed = int((np.abs(np.atleast_1d(out[False][0]) - np.atleast_1d(out[True][0])) > 1e-6).sum())
        print(f"{B:>7,d} {row[False]:>8.2f} {row[True]:>8.2f} {row[False] / row[True]:>6.1f} "
              f"{row[(False, 'g')]:>8.2f} {row[(True, 'g')]:>8.2f} {row[(False, 'g')] / row[(True, 'g')]:>6.1f} "
              f"{kept:>9.3f} {changed:>7d} {diff:>14.1e}")


if __name__ == "__main__":
    main()
