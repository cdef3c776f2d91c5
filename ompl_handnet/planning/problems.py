"""Reference planning problems on the Allegro hand (used by tests, the demo and the benchmarks).

The problems are the shipped scene files (``ompl_handnet/scenes/*.toml``, see
:mod:`~ompl_handnet.planning.scenefile`): ``open_hand_to_fist`` is ``16d_static`` (the paper's 16-D
problem, adapted to this model) and ``middle_finger_2d`` is ``2d_static`` (the paper's 2-D problem).
Their descriptions say what was changed from the authors' coordinates and why.
"""
from __future__ import annotations

from .problem import Problem
from .scenefile import load_scene

__all__ = ["Problem", "open_hand_to_fist", "middle_finger_2d"]


def open_hand_to_fist() -> Problem:
    """Open hand -> fist with four obstacles in the fingers' way and self-collision (16-D): scene ``16d_static``."""
    return load_scene("16d_static", validate=False)


def middle_finger_2d() -> Problem:
    """The paper's 2-D problem (joint_5.0, joint_6.0 of the middle finger, one sphere): scene ``2d_static``."""
    return load_scene("2d_static", validate=False)
