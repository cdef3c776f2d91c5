"""Training and evaluation datasets for the learned distance models (generated from GroundTruth)."""
from .datasets import Dataset, DatasetSpec, dataset_path, generate, load

__all__ = ["Dataset", "DatasetSpec", "dataset_path", "generate", "load"]
