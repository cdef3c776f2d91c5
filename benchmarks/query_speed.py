"""Query speed of the learned model vs the exact ground truth (the paper's Table V).

Time per batch of 1, 10, 100, 1k, 10k, 100k and 1M configurations, each with one obstacle point
(self-collision plus one point, as the paper counts), for:

- the exact ground truth (GroundTruth, all cores; batches >= 100k are timed on 10k and scaled);
- the learned DistanceModel on CPU in float32 and in bfloat16 (where the CPU has AMX/AVX512-BF16; the
  default precision "auto" is bfloat16 from 8,192 network rows on, i.e. from ~1,400 configurations), and
  on the GPU if there is one; each without and with gradients (∂d/∂q and ∂d/∂x).

Medians of repeated runs; the last column is the ratio learned (float32, no gradients) / exact.

    python benchmarks/query_speed.py [--weights allegro_left] [--max-batch 1000000]
"""
from __future__ import annotations

import argparse
import os

import numpy as np
import torch

from ompl_handnet import GroundTruth
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.paper import QUERY_MS
from timing import median_seconds  # benchmarks/timing.py

SIZES = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000]
PAPER = QUERY_MS  # the paper's Table V


def timed(fn, repeats: int) -> float:
    """Median time in ms (after one warm-up run)."""
    return median_seconds(fn, repeats, sync=torch.cuda.synchronize if torch.cuda.is_available() else None) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="allegro_left")
    ap.add_argument("--max-batch", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    models = {"cpu fp32": DistanceModel.load(args.weights, device="cpu", precision="float32")}
    models["cpu bf16"] = DistanceModel.load(args.weights, device="cpu", precision="bfloat16")
    if torch.cuda.is_available():
        models["gpu fp32"] = DistanceModel.load(args.weights, device="cuda")
    hand = models["cpu fp32"].hand
    gt = GroundTruth(hand, workers=os.cpu_count(), progress=False)
    rng = np.random.default_rng(args.seed)
    cols = ["exact"] + [f"{k}{g}" for k in models for g in ("", " +grad")]
    print(f"query time (ms) per batch, {hand.name}, self-collision + 1 point; {os.cpu_count()} CPU cores, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'batch':>9s} " + " ".join(f"{c:>14s}" for c in cols) + f" {'fp32/exact':>11s}   paper: FCL / NN CPU / NN GPU")
    for B in [s for s in SIZES if s <= args.max_batch]:
        Q = hand.sample(B, rng)
        X = rng.uniform([-0.02, -0.08, 0.0], [0.12, 0.08, 0.2], size=(B, 1, 3))
        reps = 20 if B <= 1_000 else (5 if B <= 100_000 else 3)
        row = {}
        n_exact = min(B, 10_000)
        t = timed(lambda: gt.min_distance(Q[:n_exact], X[:n_exact]), 3 if n_exact > 100 else 10)
        row["exact"] = t * B / n_exact
        for k, m in models.items():
            row[k] = timed(lambda: m.min_distance(Q, X), reps)
            row[f"{k} +grad"] = timed(lambda: m.min_distance(Q, X, grad=True), reps)
        scaled = "*" if B > n_exact else " "
        p = PAPER[B]
        print(f"{B:>9,d} " + " ".join(f"{row[c]:>13.2f}{scaled if c == 'exact' else ' '}" for c in cols)
              + f" {row['cpu fp32'] / row['exact']:>11.5f}   {p[0]} / {p[1]} / {p[2]}")
    gt.close()
    print("* exact time measured on 10,000 configurations and scaled linearly")
    print("targets: 10,000 configurations + 1 point with gradients <= 30 ms; a single query <= 0.3 ms")


if __name__ == "__main__":
    main()
