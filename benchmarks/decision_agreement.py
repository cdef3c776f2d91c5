"""The learned checker's decision (``DistanceModel.is_free``, what ``isValid`` asks) against the
learned distance's (``min_distance > d_safe``) and the exact geometry's.

``is_free`` ends a state's work at its first value at or below d_safe and runs a point row only where
its exact capsule bound is at most d_safe. Its answer can differ from ``min_distance > d_safe`` only
where a network row undershoots its exact bound to below d_safe; this script counts those states and
checks each on the exact geometry (``GroundTruth``), and gives both rules' error rates against the
exact answer, within each class as the paper defines FP and FN (FP: of the states in collision on the
exact geometry, the share called free; FN: of the free ones, the share called in collision).

States: --states uniform in the limits plus as many near the shipped scene's straight start-goal
segment (N(0, 0.1 rad)); obstacles: the scene's spheres and the same spheres as 12 surface points
each (radius 0).

    python benchmarks/decision_agreement.py [--scene 16d_static] [--states 3000]
"""
from __future__ import annotations

import argparse

import numpy as np

from ompl_handnet import GroundTruth
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.learn.train import classification_metrics
from ompl_handnet.planning.scenefile import load_scene
from verify_speed import surface_points  # benchmarks/verify_speed.py


def rates(free: np.ndarray, d_exact: np.ndarray, d_safe: float) -> tuple[float, float]:
    """(FP, FN) in % within each exact class (``classification_metrics``, the evaluation's definitions)
    of decisions ``free`` against the exact ``d_min > d_safe``."""
    m = classification_metrics(np.where(free, 1.0, -1.0)[:, None], (d_exact - d_safe)[:, None])
    return 100.0 * m["fp"], 100.0 * m["fn"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="16d_static")
    ap.add_argument("--states", type=int, default=3000, help="uniform states (and as many near the path)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hand", default="allegro_left", help="the scene's hand (its shipped model)")
    a = ap.parse_args()
    p = load_scene(a.scene)
    model = DistanceModel.load(a.hand)
    hand = model.hand
    gt = GroundTruth(hand, workers=0, progress=False)
    rng = np.random.default_rng(a.seed)
    t = rng.uniform(0, 1, (a.states, 1))
    near = np.clip(p.start + t * (p.goal - p.start) + rng.normal(0, 0.1, (a.states, hand.dof)), hand.lower, hand.upper)
    Q = np.vstack([hand.sample(a.states, rng), near])
    pts = surface_points(p.scene)
    print(f"# decision_agreement: {a.scene}, d_safe {p.d_safe * 1e3:g} mm, {a.states} uniform + {a.states} near-path "
          f"states (seed {a.seed})\n")
    print("| obstacles | states | is_free ≠ min_distance > d_safe | of those, free on the exact geometry | "
          "FP % (is_free / min_distance) | FN % (is_free / min_distance) |")
    print("|---|---|---|---|---|---|")
    for name, X, r in (("4 spheres", p.scene.points, p.scene.radii), ("48 points", pts.points, pts.radii)):
        by_min = model.min_distance(Q, X, radii=r) > p.d_safe
        free = np.concatenate([model.is_free(Q[i : i + 64], X, p.d_safe, radii=r) for i in range(0, len(Q), 64)])
        d_exact = np.atleast_1d(gt.min_distance(Q, X, r))
        exact_free = d_exact > p.d_safe
        diff = free != by_min
        fp_f, fn_f = rates(free, d_exact, p.d_safe)
        fp_m, fn_m = rates(by_min, d_exact, p.d_safe)
        print(f"| {name} | {len(Q)} | {diff.sum()} ({100 * diff.mean():.2f} %) | {(exact_free[diff]).sum()} of {diff.sum()} | "
              f"{fp_f:.3f} / {fp_m:.3f} | {fn_f:.2f} / {fn_m:.2f} |")


if __name__ == "__main__":
    main()
