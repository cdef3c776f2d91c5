"""MuJoCo: a model of the hand with the same convex hulls as the ground truth, and simulation."""
import os

# headless rendering: MuJoCo picks its OpenGL backend when it is first imported
os.environ.setdefault("MUJOCO_GL", "egl")
from .model import build_mjcf, load_model, joint_qpos_index
from .distance import MujocoDistances

__all__ = ["build_mjcf", "load_model", "joint_qpos_index", "MujocoDistances"]
