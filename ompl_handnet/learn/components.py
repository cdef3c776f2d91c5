"""Trained components (one network each) and their assembly into a :class:`DistanceModel`.

``ompl-handnet train`` writes each network to a model folder as ``<component>.pt`` plus its report;
:func:`assemble` builds the DistanceModel from a folder holding ``self`` and ``object.<model>`` for
every object model of the hand.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch

from ..hand import Hand
from .model import DistanceModel
from .networks import DistanceNet, PairNet, network_from_architecture

__all__ = ["component_name", "load_component", "assemble"]


def component_name(kind: str, model: str | None = None) -> str:
    return "self" if kind == "self" else f"object.{model}"


def load_component(folder: Path, name: str) -> tuple[DistanceNet | PairNet, dict]:
    rep_file = folder / f"{name}_report.json"
    if not rep_file.exists():
        raise ValueError(f"{folder} has no trained component {name!r} (missing {rep_file.name})")
    report = json.loads(rep_file.read_text())
    state = torch.load(folder / f"{name}.pt", map_location="cpu", weights_only=True)
    arch = report.get("architecture") or {"d_in": state["in_center"].numel(), "d_out": state["out_up"].numel(),
                                           "hidden": report["config"]["hidden"]}  # reports before PairNet
    net = network_from_architecture(arch)
    net.load_state_dict(state)
    return net, report


def assemble(hand: Hand, folder: str | Path, base: DistanceModel | None = None) -> DistanceModel:
    """A DistanceModel from the components in ``folder``; training reports go into its metadata.

    With ``base`` (a model of the same hand), a component missing from ``folder`` is taken from it,
    with its training record: retrain one network and ship it beside the others unchanged."""
    folder = Path(folder)
    if base is not None and base.hand.name != hand.name:
        raise ValueError(f"the base model is for {base.hand.name!r}, not {hand.name!r}")
    nets, training = {}, {}
    for name in ["self"] + [f"object.{m}" for m in hand.spec.object_models]:
        if base is not None and not (folder / f"{name}_report.json").exists():
            if name not in base.networks or name not in base.metadata.get("training", {}):
                raise ValueError(f"neither {folder} nor the base model has the component {name!r}")
            nets[name], training[name] = base.networks[name], base.metadata["training"][name]
            continue
        nets[name], r = load_component(folder, name)
        if r["dataset"]["metadata"]["geometry_hash"] != _geometry_hash(hand):
            raise ValueError(f"component {r['name']} was trained on data of other geometry")
        training[name] = {"command": r.get("command"), "config": r["config"], "best_epoch": r["best_epoch"],
                          "train_time_s": r["train_time_s"], "dataset": r["dataset"]["metadata"]["spec"],
                          "final_val": {k: r["history"][r["best_epoch"] - 1][k]
                                        for k in ("val_loss", "val_accuracy", "val_fp", "val_fn", "val_mae_mm")}}
    self_net = nets.pop("self")
    return DistanceModel(hand, self_net, {k.split(".", 1)[1]: v for k, v in nets.items()}, {"training": training})


def _geometry_hash(hand: Hand) -> str:
    from ..geometry import HandGeometry

    return HandGeometry(hand).hash
