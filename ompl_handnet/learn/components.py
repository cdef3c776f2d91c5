"""Trained components (one network each) and their assembly into a :class:`DistanceModel`.

``ompl-handnet train`` writes each network to a model folder as ``<component>.pt`` plus its report;
:func:`assemble` builds the DistanceModel from a folder holding ``self`` and ``object.<model>`` for
every object model of the hand.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..hand import Hand
from .model import DistanceModel
from .networks import DistanceNet

__all__ = ["component_name", "load_component", "assemble"]


def component_name(kind: str, model: str | None = None) -> str:
    return "self" if kind == "self" else f"object.{model}"


def load_component(folder: Path, name: str) -> tuple[DistanceNet, dict]:
    rep_file = folder / f"{name}_report.json"
    if not rep_file.exists():
        raise ValueError(f"{folder} has no trained component {name!r} (missing {rep_file.name})")
    report = json.loads(rep_file.read_text())
    state = torch.load(folder / f"{name}.pt", map_location="cpu", weights_only=True)
    d_in, d_out = state["in_center"].numel(), state["out_up"].numel()
    net = DistanceNet(np.zeros(d_in), np.ones(d_in), np.ones(d_out), np.ones(d_out), report["config"]["hidden"])
    net.load_state_dict(state)
    return net, report


def assemble(hand: Hand, folder: str | Path) -> DistanceModel:
    """A DistanceModel from the components in ``folder``; training reports go into its metadata."""
    folder = Path(folder)
    self_net, rep = load_component(folder, "self")
    reports = {"self": rep}
    objects = {}
    for model in hand.spec.object_models:
        objects[model], reports[f"object.{model}"] = load_component(folder, f"object.{model}")
    for r in reports.values():
        if r["dataset"]["metadata"]["geometry_hash"] != _geometry_hash(hand):
            raise ValueError(f"component {r['name']} was trained on data of other geometry")
    training = {k: {"command": r.get("command"), "config": r["config"], "best_epoch": r["best_epoch"],
                    "train_time_s": r["train_time_s"], "dataset": r["dataset"]["metadata"]["spec"],
                    "final_val": {k2: r["history"][r["best_epoch"] - 1][k2]
                                  for k2 in ("val_loss", "val_accuracy", "val_fp", "val_fn", "val_mae_mm")}}
                for k, r in reports.items()}
    return DistanceModel(hand, self_net, objects, {"training": training})


def _geometry_hash(hand: Hand) -> str:
    from ..geometry import HandGeometry

    return HandGeometry(hand).hash
