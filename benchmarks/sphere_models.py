"""How conservative the sphere models are (issue 18): on uniform random configurations, with and
without the 16-D scene's obstacles, the fraction of exactly-free configurations each sphere model
rejects, and its false-free rate (exactly-colliding configurations it calls free).

    python benchmarks/sphere_models.py [--n 100000] [--seed 0]

"Near obstacles": the configurations whose exact distance to the scene's obstacle spheres is at
most d_safe + 10 mm (in contact or close). Then the same per group pair (self-collision). A configuration is exactly free iff the exact d_min > d_safe; sphere-valid iff
the sphere d_min > d_safe. Printed as Markdown tables, for d_safe = 5 mm (the scenes') and 0 mm.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ompl_handnet import GroundTruth, Hand
from ompl_handnet.planning.scenefile import load_scene
from ompl_handnet.spheres import FLAVOURS, SphereModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    hand = Hand.load("allegro_left")
    scene = load_scene("16d_static").scene
    t = time.perf_counter()
    Q = hand.sample(args.n, np.random.default_rng(args.seed))
    with GroundTruth(hand, progress=False) as gt:
        e_pairs = gt.self_distances(Q)
        e_self = e_pairs.min(1)
        e_pts = (gt.point_distances(Q, scene.points) - scene.radii[None, :, None]).min(axis=(1, 2))
        models = {f: SphereModel(hand, f, geometry=gt.geometry) for f in FLAVOURS}
    t_exact = time.perf_counter() - t
    s_self, s_pts, s_pairs = {}, {}, {}
    for f, m in models.items():
        t = time.perf_counter()
        s_pairs[f] = m.self_distances(Q)
        s_self[f] = s_pairs[f].min(1)
        s_pts[f] = m.point_distances(Q, scene.points, scene.radii).min(axis=(1, 2))
        print(f"{f}: {m.n_spheres} spheres, {m.pairs} self pairs; {args.n:,} configurations in {time.perf_counter() - t:.1f} s")
    print(f"exact: {t_exact:.1f} s (both cores)\n")
    for d_safe in (0.005, 0.0):
        print(f"#### d_safe = {d_safe * 1e3:.0f} mm, {args.n:,} uniform configurations (seed {args.seed})\n")
        print("| sample | exactly free | model | rejects of the exactly free | false free (accepted of the exactly colliding) |")
        print("|---|---|---|---|---|")
        e_all = np.minimum(e_self, e_pts)
        near = e_pts <= d_safe + 0.010
        for label, e, sel, s_of in (("self-collision only", e_self, slice(None), lambda f: s_self[f]),
                                    ("16d_static obstacles", e_all, slice(None), lambda f: np.minimum(s_self[f], s_pts[f])),
                                    ("obstacle distance ≤ d_safe + 10 mm", e_all, near,
                                     lambda f: np.minimum(s_self[f], s_pts[f]))):
            ee = e[sel]
            free = ee > d_safe
            for f in FLAVOURS:
                ss = s_of(f)[sel]
                rej = float(np.mean(ss[free] <= d_safe)) if free.any() else float("nan")
                ff = int(np.sum(ss[~free] > d_safe))
                print(f"| {label} ({len(ee):,}) | {free.mean():.3f} | {f} | {rej:.3f} | {ff:,} / {int((~free).sum()):,}"
                      f" ({ff / max(1, (~free).sum()):.4f}) |")
        print()
        print(f"per group pair (self-collision), d_safe = {d_safe * 1e3:.0f} mm: exactly colliding fraction; "
              "per model: colliding fraction, rejects of the exactly free, false free\n")
        print("| group pair | exact | " + " | ".join(f"{f}: colliding, rejects, false free" for f in FLAVOURS) + " |")
        print("|---|---|" + "---|" * len(FLAVOURS))
        for k, (a, b) in enumerate(hand.group_pairs):
            free = e_pairs[:, k] > d_safe
            cells = []
            for f in FLAVOURS:
                sp = s_pairs[f][:, k]
                cells.append(f"{np.mean(sp <= d_safe):.3f}, {np.mean(sp[free] <= d_safe):.3f}, "
                             f"{int(np.sum(sp[~free] > d_safe)):,} / {int((~free).sum()):,}")
            print(f"| {a}-{b} | {1 - free.mean():.3f} | " + " | ".join(cells) + " |")
        print()


if __name__ == "__main__":
    main()
