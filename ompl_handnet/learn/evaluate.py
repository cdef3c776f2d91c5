"""Evaluation of a DistanceModel on held-out data (the paper's Tables III and IV) and its safety margin.

Positive class = collision-free. FP = predicted free but colliding (the unsafe error), FN = predicted
colliding but free; both as fractions of all samples. "FP with margin m": a sample counts as
predicted free only if its predicted minimum exceeds m.
"""
from __future__ import annotations

import numpy as np
import torch

from ..data import Dataset
from .model import DistanceModel
from .train import classification_metrics

__all__ = ["PAPER", "evaluate_component", "calibrated_margin", "predict_component"]

#: the paper's figures (Tables III and IV)
PAPER = {
    "self": {"accuracy": 0.965, "fp": 0.0261, "fn": 0.0412, "mae_mm": 0.63, "std_mm": 0.94, "fp_3mm": 0.0022, "fp_5mm": 0.00029},
    "object.palm": {"accuracy": 0.980, "fp": 0.0023, "fn": 0.023, "mae_mm": 0.74, "std_mm": 0.63, "fp_5mm": 0.0},
    "object.index": {"accuracy": 0.964, "fp": 0.029, "fn": 0.037, "mae_mm": 0.86, "std_mm": 0.75, "fp_5mm": 2.8e-8},
    "object.thumb": {"accuracy": 0.954, "fp": 0.029, "fn": 0.053, "mae_mm": 1.02, "std_mm": 0.97, "fp_5mm": 8.9e-8},
}
# (Table IV prints FP at 5 mm as 2.8e-6 and 8.9e-6 in percent; stored here as fractions.)


def predict_component(model: DistanceModel, component: str, inputs: np.ndarray, batch: int = 65536) -> np.ndarray:
    """Raw predictions of one network (``"self"`` or ``"object.<model>"``) for dataset inputs, metres."""
    net = model.nets(torch.device("cpu"), torch.float32)[component]
    x = torch.as_tensor(inputs, dtype=torch.float32)
    with torch.inference_mode(), model._precision(x, len(x)):  # as the model runs batches this size
        return torch.cat([net(x[s : s + batch]).float() for s in range(0, len(x), batch)]).numpy().astype(np.float64)


def calibrated_margin(pred_min: np.ndarray, true_min: np.ndarray, max_fp: float = 1e-4) -> float:
    """Smallest margin m >= 0 with ``#(pred_min > m and true_min <= 0) / n <= max_fp`` (m)."""
    colliding = np.sort(pred_min[true_min <= 0])[::-1]
    k = int(np.floor(max_fp * len(pred_min)))
    if k >= len(colliding):
        return 0.0
    return float(max(colliding[k], 0.0))


def evaluate_component(model: DistanceModel, component: str, data: Dataset) -> dict:
    """Metrics of one network on a held-out dataset of its kind."""
    pred = predict_component(model, component, data.inputs)
    true = data.targets.astype(np.float64)
    pm, tm = pred.min(axis=1), true.min(axis=1)
    err = np.abs(pred - true)
    res = {
        **classification_metrics(pred, true),
        "mae_mm": float(err.mean() * 1e3),
        "std_mm": float(err.std() * 1e3),
        "min_mae_mm": float(np.abs(pm - tm).mean() * 1e3),
        "fp_3mm": classification_metrics(pred, true, 0.003)["fp"],
        "fp_5mm": classification_metrics(pred, true, 0.005)["fp"],
        "margin_fp_1e-4": calibrated_margin(pm, tm, 1e-4),
        "collision_fraction": float((tm <= 0).mean()),
        "dataset": data.metadata["spec"],
    }
    return res
