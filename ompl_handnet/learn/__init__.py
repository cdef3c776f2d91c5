"""Learned C-space: networks, training, evaluation and the DistanceModel planners use."""
from .model import DistanceModel

__all__ = ["DistanceModel"]
