"""OMPL integration: spaces, scenes, validity checkers, motion validation, path verification."""
from .scene import Scene
from .space import HandSpace, StateBuffer, make_space
from .validity import BatchMotionValidator, ExactValidityChecker, HandValidityChecker, RefinedValidityChecker
from .verify import PathCheck, densify, verify_path
from .spheres import SphereValidityChecker
from .planners import allocator, make_planner, planner_names
from .api import PlanResult, make_setup, plan

__all__ = ["Scene", "HandSpace", "StateBuffer", "make_space", "HandValidityChecker", "ExactValidityChecker", "RefinedValidityChecker", "SphereValidityChecker",
           "BatchMotionValidator", "PathCheck", "densify", "verify_path", "planner_names", "make_planner", "allocator", "plan", "make_setup", "PlanResult"]
