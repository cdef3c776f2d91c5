"""The learned model's small-batch paths (issue 14): the compiled call against torch, per batch size.

``DistanceModel.min_distance`` on numpy inputs runs batches of up to ``compiled_max_rows`` states as
one compiled call (``ompl_handnet/learn/compiled.py``) and larger ones through torch. This measures
both on the same states and says where the dispatch should switch: microseconds per state, float32,
one thread, with and without gradients, for three obstacle sets of the shipped 16d_static problem:
none (self-collision only), its 4 spheres, and the same spheres as 48 surface points. States: the
straight start-goal path plus N(0, 0.1 rad) noise, clipped to the limits (where planners query).
Also the largest difference between the two paths' distances (m), the states where it exceeds 1e-6 m
and the largest difference of their gradients: the pruning of the compiled call uses float64 capsule
bounds, torch's float32 ones lowered by a rounding guard (~0.03 mm at 14 mm), so where a network row
predicts below its own bound by less than the guard, torch keeps the row and the compiled call drops it
(the pruning's promise holds for both: never below the unpruned answer), and with it the gradient.

    python benchmarks/small_batch.py [--repeats 7] [--max-batch 4096]
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.scenefile import load_scene
from timing import median_seconds  # benchmarks/timing.py
from verify_speed import surface_points  # benchmarks/verify_speed.py

SIZES = (1, 4, 16, 64, 256, 1024, 2048, 4096)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(1)
    model = DistanceModel.load("allegro_left", device="cpu", precision="float32")
    hand, p = model.hand, load_scene("16d_static")
    rng = np.random.default_rng(a.seed)
    path = p.start + np.linspace(0, 1, max(SIZES))[:, None] * (p.goal - p.start)
    pool = np.clip(path + rng.normal(0, 0.1, path.shape), hand.lower, hand.upper)
    scenes = {"self only": (None, None), "4 spheres": (p.scene.points, p.scene.radii)}
    pts = surface_points(p.scene)
    scenes["48 points"] = (pts.points, pts.radii)
    model.min_distance(pool[:2], scenes["4 spheres"][0], grad=True, radii=scenes["4 spheres"][1])  # compile / load

    def run(Q, X, r, grad, compiled: bool):
        saved = model.compiled_max_rows
        model.compiled_max_rows = len(Q) if compiled else 0
        try:
            return model.min_distance(Q, X, grad=grad, radii=r)
        finally:
            model.compiled_max_rows = saved

    print(f"# small_batch: µs per state (median of {a.repeats}), compiled / torch float32, 1 thread; "
          f"dispatch now: compiled up to {model.compiled_max_rows} states\n")
    print("| obstacles | batch | compiled | torch | compiled +grad | torch +grad | faster | max |Δd| (m) | states with "
          "|Δd| > 1e-6 m | max |Δ∂d/∂q| (m/rad) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, (X, r) in scenes.items():
        for B in (s for s in SIZES if s <= a.max_batch):
            Q = pool[rng.choice(len(pool), B, replace=False)]
            reps = max(a.repeats, 200 // B)
            t = {}
            for grad in (False, True):
                for comp in (True, False):
                    t[grad, comp] = median_seconds(lambda: run(Q, X, r, grad, comp), reps) / B * 1e6
            dc, dt = run(Q, X, r, True, True), run(Q, X, r, True, False)
            diff = float(np.abs(dc[0] - dt[0]).max())  # the distances
            off = int(np.sum(np.abs(dc[0] - dt[0]) > 1e-6))
            gdiff = float(np.abs(dc[1] - dt[1]).max())  # ∂d/∂q: differs wholly where the minimum's row differs
            faster = "compiled" if t[True, True] < t[True, False] else "torch"
            print(f"| {name} | {B} | {t[False, True]:.1f} | {t[False, False]:.1f} | {t[True, True]:.1f} | "
                  f"{t[True, False]:.1f} | {faster} | {diff:.1e} | {off} | {gdiff:.1e} |")


if __name__ == "__main__":
    main()
