"""Evaluation of a DistanceModel on held-out data (the paper's Tables III and IV) and its safety margin.

The paper's definitions (:func:`~.train.classification_metrics`): positive class = collision-free;
the FP rate = predicted free among the colliding samples (the unsafe error), the FN rate = predicted
colliding among the free samples, each within its class; balanced accuracy = 1 - (FP + FN) / 2,
which is the paper's accuracy on its balanced test set (96.5 % = 100 - (2.61 + 4.12) / 2).
"FP with margin m": a sample counts as predicted free only if its predicted minimum exceeds m.
Regression errors are |predicted - true|: of d_min (the minimum over the outputs, what the
planners use) and over every output, and of d_min binned by the true d_min.
"""
from __future__ import annotations

import numpy as np
import torch

from ..data import Dataset
from ..paper import MODEL
from .model import DistanceModel
from .train import classification_metrics

__all__ = ["PAPER", "BINS_MM", "evaluate_component", "calibrated_margin", "predict_component", "evaluation_markdown"]

#: bins of the true d_min (mm) for the binned regression error
BINS_MM = ((-np.inf, 0.0), (0.0, 5.0), (5.0, 15.0), (15.0, 50.0))

#: the paper's Tables III and IV (:data:`ompl_handnet.paper.MODEL`)
PAPER = MODEL


def predict_component(model: DistanceModel, component: str, inputs: np.ndarray, batch: int = 65536) -> np.ndarray:
    """Raw predictions of one network (``"self"`` or ``"object.<model>"``) for dataset inputs, metres."""
    net = model.nets(torch.device("cpu"), torch.float32)[component]
    x = torch.as_tensor(inputs, dtype=torch.float32)
    with torch.inference_mode(), model.precision_scope(x, len(x)):  # as the model runs batches this size
        return torch.cat([net(x[s : s + batch]).float() for s in range(0, len(x), batch)]).numpy().astype(np.float64)


def calibrated_margin(pred_min: np.ndarray, true_min: np.ndarray, max_fp: float = 1e-4) -> float:
    """Smallest margin m >= 0 with FP rate ``#(pred_min > m and true_min <= 0) / #(true_min <= 0) <= max_fp`` (m)."""
    colliding = np.sort(pred_min[true_min <= 0])[::-1]
    k = int(np.floor(max_fp * len(colliding)))
    if k >= len(colliding):
        return 0.0
    return float(max(colliding[k], 0.0))


def _binned_errors(pm: np.ndarray, tm: np.ndarray) -> list[dict]:
    out = []
    for lo, hi in BINS_MM:
        sel = (tm * 1e3 >= lo) & (tm * 1e3 < hi)
        e = np.abs(pm[sel] - tm[sel]) * 1e3
        out.append({"range_mm": [lo if np.isfinite(lo) else None, hi], "n": int(sel.sum()),
                    "mae_mm": float(e.mean()) if len(e) else None, "max_mm": float(e.max()) if len(e) else None})
    return out


def evaluate_component(model: DistanceModel, component: str, data: Dataset) -> dict:
    """Metrics of one network on a held-out dataset of its kind (definitions: the module docstring)."""
    pred = predict_component(model, component, data.inputs)
    true = data.targets.astype(np.float64)
    pm, tm = pred.min(axis=1), true.min(axis=1)
    err = np.abs(pred - true)
    at = {m: classification_metrics(pred, true, m / 1e3) for m in (3, 5)}
    return {
        **classification_metrics(pred, true),
        "mae_mm": float(err.mean() * 1e3),
        "std_mm": float(err.std() * 1e3),
        "min_mae_mm": float(np.abs(pm - tm).mean() * 1e3),
        "min_std_mm": float(np.abs(pm - tm).std() * 1e3),
        "min_error_bins": _binned_errors(pm, tm),
        "fp_3mm": at[3]["fp"], "fn_3mm": at[3]["fn"],
        "fp_5mm": at[5]["fp"], "fn_5mm": at[5]["fn"],
        "margin_fp_1e-4": calibrated_margin(pm, tm, 1e-4),
        "collision_fraction": float((tm <= 0).mean()),
        "dataset": data.metadata["spec"],
    }


def _set_name(r: dict) -> str:
    spec = r.get("dataset", {})
    if spec.get("kind") == "self":
        return "balanced" if spec.get("balance") else "uniform"
    return "uniform in the hulls"


def _rows(report: dict):
    """``(paper key, result, row label)`` per table row: the model's results and, after its last self
    row, the baseline's (``--baseline``). The paper key names the paper row that follows ("": none)."""
    base, self_arch = report.get("baseline"), report.get("self_architecture")
    items = list(report["results"].items())
    last_self = max((i for i, (c, _) in enumerate(items) if c.split("@")[0] == "self"), default=None)
    for i, (comp, r) in enumerate(items):
        name = comp.split("@")[0]
        label = f"self, {_describe(self_arch)} (ours)" if name == "self" and base and self_arch else f"{name} (ours)"
        yield ("" if "@" in comp else name), r, label
        if base and i == last_self:
            for br in base["results"].values():
                yield "", br, f"self, {_describe(base['self'])} (baseline: {base['weights']})"


def _describe(arch: dict) -> str:
    """A network architecture in words (from :func:`~.networks.architecture`)."""
    widths = "-".join(map(str, arch["hidden"]))
    if arch.get("kind") == "pairs":
        return f"one network per group pair ({len(arch['pair_joints'])} x {widths})"
    return f"one network ({widths}, the paper's architecture)" if arch["hidden"] == [350, 175, 90] else f"one network ({widths})"


def evaluation_markdown(report: dict) -> str:
    """docs/model_evaluation.md from an evaluation report (``ompl-handnet evaluate``)."""
    pct = lambda v: "-" if v is None else f"{100 * v:.3g} %"
    mm = lambda v: "-" if v is None else f"{v:.2f}"
    lines = [f"# Learned model evaluation: {report['hand']} ({report.get('precision', 'float32')})", "",
             "Generated by `ompl-handnet evaluate` on held-out datasets never used in training. "
             "**Definitions as the paper's**: positive = collision-free; **FP rate** = predicted free among the "
             "colliding samples (the unsafe error), **FN rate** = predicted colliding among the free samples, each "
             "within its class; **balanced accuracy** = 1 - (FP + FN) / 2 (the paper's accuracy: its self-collision "
             "test set is balanced, 96.5 % = 100 - (2.61 + 4.12) / 2); accuracy = all samples classified right "
             "(depends on the class mix). FP / FN with a margin m: predicted free only when the predicted d_min "
             "exceeds m. The margin column: the smallest m with an FP rate <= 0.01 %.", "",
             "| model | test set | samples | colliding | balanced accuracy | accuracy | FP rate | FN rate | "
             "FP rate, 3 mm margin | FN rate, 3 mm | FP rate, 5 mm margin | FN rate, 5 mm | margin for FP rate <= 0.01 % |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for comp, r, name in _rows(report):
        lines.append(f"| {name} | {_set_name(r)} | {r['n']:,} | {pct(r['collision_fraction'])} | "
                     f"{pct(r.get('balanced_accuracy'))} | {pct(r['accuracy'])} | {pct(r['fp'])} | {pct(r['fn'])} | "
                     f"{pct(r['fp_3mm'])} | {pct(r.get('fn_3mm'))} | {pct(r['fp_5mm'])} | {pct(r.get('fn_5mm'))} | "
                     f"{r['margin_fp_1e-4'] * 1e3:.2f} mm |")
        p = report["paper"].get(comp)
        if p:
            lines.append(f"| {comp} (paper) | {'balanced' if comp == 'self' else '-'} | | | "
                         f"{pct(p.get('balanced_accuracy'))} | {pct(p['accuracy'])} | {pct(p['fp'])} | {pct(p['fn'])} | "
                         f"{pct(p.get('fp_3mm'))} | - | {pct(p.get('fp_5mm'))} | - | - |")
    lines += ["", "Regression, |predicted - true| in mm, mean (std): of **d_min** (the minimum over the outputs, what "
              "the planners use), over **every output**, and of d_min binned by the true d_min (mean; samples).", "",
              "| model | test set | d_min error | every output | " + " | ".join(
                  f"true d_min {'< 0' if not np.isfinite(lo) else f'{lo:g}-{hi:g}'} mm" for lo, hi in BINS_MM) + " |",
              "|---|---|---|---|" + "---|" * len(BINS_MM)]
    for comp, r, name in _rows(report):
        bins = r.get("min_error_bins") or []
        cells = [f"{mm(b['mae_mm'])} ({b['n']:,})" for b in bins] or ["-"] * len(BINS_MM)
        lines.append(f"| {name} | {_set_name(r)} | {r['min_mae_mm']:.2f} ({r.get('min_std_mm', float('nan')):.2f}) | "
                     f"{r['mae_mm']:.2f} ({r['std_mm']:.2f}) | " + " | ".join(cells) + " |")
        p = report["paper"].get(comp)
        if p:
            lines.append(f"| {comp} (paper) | | - | {p['mae_mm']:.2f} ({p['std_mm']:.2f}) | " + " | ".join(["-"] * len(BINS_MM)) + " |")
    lines += ["", "The paper's regression error is over its network's outputs (its Table III/IV column).", "",
              f"Calibrated safety margin (largest over the models): **{report['safety_margin'] * 1e3:.2f} mm**.", ""]
    for label, f in report.get("cspace_slices", {}).items():
        lines += [f"![{label} slice]({f['file']})", "",
                  f"{label}: {f['joints'][0]} / {f['joints'][1]}, mean |error| {f['mae_mm']:.2f} mm, "
                  f"max {f['max_abs_error_mm']:.2f} mm, boundary disagreement {100 * f['boundary_disagreement']:.2f} % of the slice.", ""]
    return "\n".join(lines)
