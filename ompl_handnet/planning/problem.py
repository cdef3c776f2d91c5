"""A planning problem: start, goal, obstacles, margin, and the obstacles' motion."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scene import Scene

__all__ = ["Problem"]


@dataclass
class Problem:
    """A planning problem: full start/goal configurations (canonical order, rad), obstacles, margin.

    ``motion`` (a :class:`~ompl_handnet.planning.scenefile.Motion`, optional) moves the obstacles:
    :meth:`scene_at` gives them at a step. ``scene`` holds the points' reference positions (a periodic
    track's centre), not necessarily where they are at step 0: a plan made at step 0 is made on
    ``scene_at(0)``.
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
