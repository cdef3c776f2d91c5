"""Render docs/images/hand_hulls.png: the collision hulls (what the ground truth measures) in MuJoCo.

    MUJOCO_GL=egl python docs/scripts/hand_figure.py [--out docs/images/hand_hulls.png]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ompl_handnet import GroundTruth, Hand
from ompl_handnet.sim.render import render


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "images" / "hand_hulls.png"))
    ap.add_argument("--hand", default="allegro_left")
    args = ap.parse_args()
    hand = Hand.load(args.hand)
    gt = GroundTruth(hand, workers=0)
    open_q = np.clip(np.zeros(16), hand.lower, hand.upper)
    pinch = open_q.copy()
    pinch[:4] = [0.0, 1.3, 1.0, 1.0]
    pinch[12:] = [1.25, 0.2, -0.1, 1.7]
    fist = np.array([-0.19693, 1.3903904, 1.3273159, 0.358972, -0.069842, 1.3148996, 1.27591, 0.43,
                     0.0, 1.3293476, 1.2510544, 0.55, 1.1357499, 0.9659528, 1.5200892, 0.6767379])

    def worst(q):
        d = gt.self_distances(q)
        k = int(np.argmin(d))
        a, b = hand.group_pairs[k]
        return f"min self-distance {d[k] * 1e3:+.1f} mm ({a}-{b})"

    panels = [
        (open_q, "oblique", f"open hand\n{worst(open_q)}"),
        (open_q, dict(lookat=(0, -0.02, -0.03), distance=0.3, azimuth=120, elevation=-10),
         "thumb side: the palm cut into 3 convex slabs\nkeeps the thumb's recess free"),
        (pinch, dict(lookat=(0.02, -0.02, 0.06), distance=0.3, azimuth=120, elevation=-30),
         f"thumb-index pinch pushed through\n{worst(pinch)}"),
        (fist, "oblique", f"fist (authors' 16-D goal)\n{worst(fist)}"),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 4.6))
    for ax, (q, view, title) in zip(axes, panels):
        ax.imshow(render(hand, q, view, 480, 480))
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.suptitle(f"{hand.name}: {len(gt.geometry.bodies)} convex collision bodies "
                 f"(palm grey, thumb orange, index blue, middle green, ring yellow)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
