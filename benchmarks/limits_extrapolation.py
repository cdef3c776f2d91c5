"""The learned model's error against the exact distance outside the joint limits (the basis of
``DistanceModel.limit_tolerance``): 400 random configurations inside the limits, then the same with one
random joint pushed ``delta`` beyond its lower or upper limit, for several deltas.

    python benchmarks/limits_extrapolation.py [--n 400] [--seed 0]
"""
import argparse

import numpy as np

from ompl_handnet import GroundTruth, Hand
from ompl_handnet.learn import DistanceModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    hand = Hand.load("allegro_left")
    gt, model = GroundTruth(hand, workers=0), DistanceModel.load("allegro_left")
    model.limit_tolerance = np.inf  # measure beyond the policy's tolerance too
    rng = np.random.default_rng(args.seed)
    Q = hand.sample(args.n, rng)
    print("| joint outside by (rad) | median |error| (mm) | 95th percentile (mm) | max (mm) |")
    print("|---|---|---|---|")
    for delta in (0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5):
        Qo = Q.copy()
        if delta:
            j, side = rng.integers(0, hand.dof, args.n), rng.integers(0, 2, args.n)
            Qo[np.arange(args.n), j] = np.where(side, hand.upper[j] + delta, hand.lower[j] - delta)
        e = 1e3 * np.abs(model.min_distance(Qo) - gt.min_distance(Qo))
        print(f"| {delta:g} | {np.median(e):.2f} | {np.percentile(e, 95):.2f} | {e.max():.2f} |")


if __name__ == "__main__":
    main()
