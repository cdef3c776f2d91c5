"""How exactly the right Allegro hand mirrors the left one: exact signed distances of mirrored pairs.

    python benchmarks/mirror_geometry.py [--n 2000] [--points 16] [--seed 0]

For uniform random configurations q of the right hand and points x near the hand, compares the right
hand's exact distances at (q, x) with the left hand's at the mirrored (S q, P x) (ompl_handnet.mirror):
self-distances per group pair and point distances per group, worst and mean |difference| in mm. The
kinematics agree to 1e-9 (Mirror.check); what differs is the meshes (hence the hulls). The right hand's
learned model is the left one mirrored, so this is the floor its extra error can come from.
"""
from __future__ import annotations

import argparse

import numpy as np

from ompl_handnet import GroundTruth, Hand
from ompl_handnet.mirror import Mirror


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    right = Hand.load("allegro_right")
    m = Mirror(right)
    rng = np.random.default_rng(args.seed)
    q = right.sample(args.n, rng)
    X = rng.uniform([-0.05, -0.1, -0.12], [0.15, 0.1, 0.12], (args.n, args.points, 3))  # around the hand
    with GroundTruth(right, progress=False) as gr, GroundTruth(m.source, progress=False) as gl:
        ds = np.abs(gr.self_distances(q) - gl.self_distances(m.q(q))) * 1e3
        dp = np.abs(gr.point_distances(q, X) - gl.point_distances(m.q(q), m.points(X))) * 1e3
    print(f"{args.n:,} configurations, {args.points} points each (seed {args.seed}); |right - mirrored left|, mm\n")
    print("| distances | worst | mean | worst pair / group |")
    print("|---|---|---|---|")
    pairs = [f"{a}-{b}" for a, b in right.group_pairs]
    print(f"| self (10 group pairs) | {ds.max():.3f} | {ds.mean():.4f} | {pairs[int(ds.max(axis=0).argmax())]} |")
    per_group = dp.reshape(-1, len(right.groups)).max(axis=0)
    print(f"| points (5 groups) | {dp.max():.3f} | {dp.mean():.4f} | {right.groups[int(per_group.argmax())]} |")
    print("\nper group, worst point distance (mm): " + ", ".join(f"{g} {v:.3f}" for g, v in zip(right.groups, per_group)))


if __name__ == "__main__":
    main()
