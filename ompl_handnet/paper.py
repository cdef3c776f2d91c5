"""The paper's reported figures, in one place (the comparisons in docs and reports read them here).

``PLANNING``: Tables VI (2-D) and VII (16-D), planner -> (success, time s, length rad);
``LATENCY_S``: the dynamic replanning target; ``MODEL``: Tables III and IV (the learned model);
``QUERY_MS``: Table V, batch size -> (ground truth, CPU, GPU) ms.
"""
from __future__ import annotations

__all__ = ["PLANNING", "LATENCY_S", "MODEL", "QUERY_MS"]

PLANNING = {
    "2d_static": {"RRTstar": (1.0, 1.56, 3.73), "PRRTstar": (1.0, 1.88, 3.70), "VariableStepRRTstar": (1.0, 1.06, 3.82),
                  "DSRRTstar": (1.0, 0.99, 4.06), "PRMstar": (0.55, 0.10, 3.66), "DynamicPRMstar": (0.7, 0.17, 3.65),
                  "ILQR": (0.0, None, None)},
    "16d_static": {"RRTstar": (0.02, None, None), "PRRTstar": (0.02, None, None),
                   "VariableStepRRTstar": (0.17, 47.81, 6.33), "DSRRTstar": (1.0, 1.61, 13.28),
                   "PRMstar": (0.8, 0.15, 8.64), "DynamicPRMstar": (0.8, 0.15, 8.47), "ILQR": (0.0, None, None)},
}

#: "update all nodes' collision state and query a path within 30 ms" (s)
LATENCY_S = 0.030

# The paper's FP and FN are rates within each class; its self test set is balanced, so its accuracy is
# the balanced one. (Table IV prints FP at 5 mm as 2.8e-6 and 8.9e-6 in percent; stored as fractions.)
MODEL = {
    "self": {"accuracy": 0.965, "fp": 0.0261, "fn": 0.0412, "mae_mm": 0.63, "std_mm": 0.94, "fp_3mm": 0.0022,
             "fp_5mm": 0.00029, "balanced_accuracy": 0.965},
    "object.palm": {"accuracy": 0.980, "fp": 0.0023, "fn": 0.023, "mae_mm": 0.74, "std_mm": 0.63, "fp_5mm": 0.0},
    "object.index": {"accuracy": 0.964, "fp": 0.029, "fn": 0.037, "mae_mm": 0.86, "std_mm": 0.75, "fp_5mm": 2.8e-8},
    "object.thumb": {"accuracy": 0.954, "fp": 0.029, "fn": 0.053, "mae_mm": 1.02, "std_mm": 0.97, "fp_5mm": 8.9e-8},
}

QUERY_MS = {1: (11.0, 1.3, 5.4), 10: (110.2, 1.7, 5.4), 100: (238.4, 2.8, 5.8), 1_000: (1167.3, 8.3, 5.8),
            10_000: (11448.5, 31.4, 8.5), 100_000: (122005.7, 458.5, 45.7), 1_000_000: (1189485.1, 4531.8, 412.4)}
