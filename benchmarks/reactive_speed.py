"""Time per control step of the reactive loop (model query + gradient + DS modulation), one state.

The paper's hand runs at 200 Hz: a step must take <= 5 ms. Scenes: the glue stick (100 spheres, the
avoidance experiment), the four spheres of 16d_static, and self-collision only. Median of --repeats
steps, each a fresh state (the open hand plus noise), as in the live loop.

    python benchmarks/reactive_speed.py [--repeats 2000]
"""
from __future__ import annotations

import argparse

import numpy as np
from ompl import base as ob

from ompl_handnet import Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import HandValidityChecker, Scene, make_space
from ompl_handnet.planning.ds import reactive_velocity
from ompl_handnet.planning.problems import open_hand_to_fist

from timing import median_seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2000)
    args = ap.parse_args()
    hand = Hand.load("allegro_left")
    model = DistanceModel.load("allegro_left")
    home = open_hand_to_fist().start
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    scenes = {"glue stick (100 spheres)": Scene.glue_stick([0.0, -0.06, 0.165], [0, 0, 1]),
              "four spheres (16d_static)": open_hand_to_fist().scene, "self-collision only": Scene()}
    rng = np.random.default_rng(0)
    print("| scene | median ms per control step | max rate (Hz) |\n|---|---|---|")
    for name, scene in scenes.items():
        chk = HandValidityChecker(si, model, scene, 0.005, space=space)
        Q = np.clip(home + rng.normal(0, 0.05, (args.repeats + 1, hand.dof)), hand.lower, hand.upper)
        it = iter(Q)
        t = median_seconds(lambda: reactive_velocity(next(it)[None], home, chk), args.repeats)
        print(f"| {name} | {1e3 * t:.2f} | {1 / t:.0f} |")


if __name__ == "__main__":
    main()
