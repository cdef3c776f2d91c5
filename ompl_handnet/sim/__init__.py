"""MuJoCo: a model of the hand with the same convex hulls as the ground truth, and simulation."""
from .model import build_mjcf, load_model, joint_qpos_index
from .distance import MujocoDistances

__all__ = ["build_mjcf", "load_model", "joint_qpos_index", "MujocoDistances"]
