"""Render docs/images/hand_spheres.png: the two sphere models on the collision hulls (issue 18).

    python docs/scripts/spheres_figure.py [--out docs/images/hand_spheres.png]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from ompl_handnet import Hand
from ompl_handnet.geometry import HandGeometry
from ompl_handnet.spheres import SphereModel


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "images" / "hand_spheres.png"))
    ap.add_argument("--hand", default="allegro_left")
    args = ap.parse_args()
    hand = Hand.load(args.hand)
    geo = HandGeometry(hand)
    q = np.clip(np.zeros(hand.dof), hand.lower, hand.upper)
    q[12] = 0.9  # thumb turned in a little, so that it is seen beside the palm
    poses = geo.body_poses(q[None])[0]
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1)
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(12, 6.4))
    for k, flavour in enumerate(("coarse", "covering")):
        m = SphereModel(hand, flavour, geometry=geo)
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for b, T in zip(geo.bodies, poses):
            V = b.vertices @ T[:3, :3].T + T[:3, 3]
            ax.add_collection3d(Poly3DCollection(V[b.faces], facecolor=(0.3, 0.3, 0.3, 0.25), edgecolor="none"))
        C, R = m.world_spheres(q)
        for c, r, g in zip(C, R, m.group):
            P = c + r * unit
            ax.plot_surface(P[..., 0], P[..., 1], P[..., 2], color=colours(int(g)), alpha=0.3, linewidth=0,
                            shade=False)
        lo, hi = np.array([-0.09, -0.11, -0.1]), np.array([0.09, 0.11, 0.2])
        ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo)
        ax.view_init(elev=22, azim=-50)
        ax.set_axis_off()
        what = ("the peers' density; the palm as one sphere" if flavour == "coarse"
                else "every hull inside its spheres (12 per body)")
        ax.set_title(f"{flavour}: {m.n_spheres} spheres, {m.pairs:,} self pairs\n{what}", fontsize=10)
    fig.suptitle(f"{hand.name}: sphere models on the convex collision hulls (grey), open hand; colour = group",
                 fontsize=11, y=0.98)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.86, wspace=0.0)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
