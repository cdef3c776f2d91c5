"""OMPL integration: spaces, scenes, validity checkers, motion validation, path verification."""
from .scene import Scene
from .space import HandSpace, StateBuffer, make_space
from .validity import BatchMotionValidator, ExactValidityChecker, HandValidityChecker
from .verify import PathCheck, densify, verify_path

__all__ = ["Scene", "HandSpace", "StateBuffer", "make_space", "HandValidityChecker", "ExactValidityChecker",
           "BatchMotionValidator", "PathCheck", "densify", "verify_path"]
