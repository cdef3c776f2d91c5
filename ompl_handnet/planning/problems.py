"""Reference planning problems on the Allegro hand (used by tests, the demo and the benchmarks).

The problems are the shipped scene files (``ompl_handnet/scenes/*.toml``, see
:mod:`~ompl_handnet.planning.scenefile`): ``open_hand_to_fist`` is ``16d_static`` (the paper's 16-D
problem, adapted to this model) and ``middle_finger_2d`` is ``2d_static`` (the paper's 2-D problem).
Their descriptions say what was changed from the authors' coordinates and why.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scene import Scene

__all__ = ["Problem", "open_hand_to_fist", "middle_finger_2d"]


@dataclass
class Problem:
    """A planning problem: full start/goal configurations (canonical order, rad), obstacles, margin.

    ``motion`` (a :class:`~ompl_handnet.planning.scenefile.Motion`, optional) moves the obstacles:
    :meth:`scene_at` gives them at a step.
    """

    name: str
    start: np.ndarray
    goal: np.ndarray
    scene: Scene
    d_safe: float = 0.005
    joints: list[int] | None = None  # active joints (None: all)
    description: str = ""
    extra: dict = field(default_factory=dict)
    motion: Any = None

    def scene_at(self, step: int) -> Scene:
        """The obstacles at ``step`` (the static scene when there is no motion)."""
        if self.motion is None or self.scene.empty:
            return self.scene
        return Scene(self.scene.points + self.motion.offset(step), self.scene.radii, t=step * self.motion.dt)


def open_hand_to_fist() -> Problem:
    """Open hand -> fist with four obstacles in the fingers' way and self-collision (16-D): scene ``16d_static``."""
    from .scenefile import load_scene

    return load_scene("16d_static", validate=False)


def middle_finger_2d() -> Problem:
    """The paper's 2-D problem (joint_5.0, joint_6.0 of the middle finger, one sphere): scene ``2d_static``."""
    from .scenefile import load_scene

    return load_scene("2d_static", validate=False)
