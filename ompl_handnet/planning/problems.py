"""Reference planning problems on the Allegro hand (used by tests, the demo and the benchmarks).

``open_hand_to_fist``: the paper's 16-D problem, adapted to this model. Start: the open hand
(q = 0, thumb rotated in to 0.5 rad). Goal: the authors' "fist" moved 3-7 deg until every group pair
is 11.7 mm apart (their fist leaves thumb and middle 0.1 mm apart on this geometry, invalid under
any safety margin). Obstacles: four spheres of radius 8 mm on the straight-line path, each where a
fingertip passes (index at 35 %, middle at 30 %, ring at 40 %, thumb at 40 % of the way): the authors'
four points lie 17-61 mm from that path on this model, so they would not be in the way.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import Scene

__all__ = ["Problem", "open_hand_to_fist", "middle_finger_2d"]


@dataclass
class Problem:
    """A planning problem: full start/goal configurations (canonical order, rad), obstacles, margin."""

    name: str
    start: np.ndarray
    goal: np.ndarray
    scene: Scene
    d_safe: float = 0.005
    joints: list[int] | None = None  # active joints (None: all)
    description: str = ""
    extra: dict = field(default_factory=dict)


FIST_GOAL = np.array([-0.1969, 1.3904, 1.3273, 0.359, -0.0548, 1.2484, 1.2162, 0.4057,
                      0.0208, 1.3026, 1.221, 0.5368, 1.1365, 0.9444, 1.5838, 0.6908])
OPEN_START = np.array([0.0] * 12 + [0.5, 0.0, 0.0, 0.0])
FIST_OBSTACLES = np.array([[0.08, -0.058, 0.097], [0.066, -0.001, 0.113], [0.084, 0.052, 0.091], [0.088, -0.093, -0.02]])


def open_hand_to_fist() -> Problem:
    """Open hand -> fist with four obstacles in the fingers' way and self-collision (16-D)."""
    return Problem("open_hand_to_fist", OPEN_START.copy(), FIST_GOAL.copy(),
                   Scene(FIST_OBSTACLES, 0.008), 0.005, None, __doc__.split("\n\n")[1])


def middle_finger_2d() -> Problem:
    """The paper's 2-D problem: the middle finger's 2nd and 3rd joints (joint_5.0, joint_6.0), start
    (0, 0), goal (1.0, 0.25) rad, one sphere (r = 8 mm) in the way: where the fingertip passes at 60 %
    of the straight line (the authors' point, in their frame, is not on this finger's path here).
    A 60 x 60 grid of the exact C-space confirms that start and goal are connected."""
    start, goal = np.zeros(16), np.zeros(16)
    start[12] = goal[12] = 0.5
    goal[5], goal[6] = 1.0, 0.25
    return Problem("middle_finger_2d", start, goal, Scene.sphere([0.075, 0.0, 0.109], 0.008), 0.005, [5, 6],
                   middle_finger_2d.__doc__)
