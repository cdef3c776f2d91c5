"""A mirror-image hand's learned model from the other hand's, with no training: :func:`mirror_model`.

Where hand B mirrors hand A (:class:`~ompl_handnet.mirror.Mirror`), ``d_B(q) = d_A(S q)`` and
``d_B(q, x) = d_A(S q, P x)`` with ``S``, ``P`` diagonal matrices of signs (x in a group's base frame
reflects like x in the hand frame: the base frames are each other's reflections, which
:meth:`Mirror.check` verifies). A network of A composed with those sign flips is a network of B of the
same size: the flips go into its first layer's columns and its input centre, so B's model answers
exactly as A's does on mirrored inputs (same float32 arithmetic; the compiled and bfloat16 paths work
unchanged), and costs the same per query. Its accuracy against B's own ground truth is measured by
``ompl-handnet evaluate`` like any model (docs/model_evaluation_allegro_right.md).
"""
from __future__ import annotations

import hashlib

import numpy as np

from ..hand import Hand
from ..mirror import Mirror
from .model import DistanceModel

__all__ = ["mirror_model", "input_signs"]


def input_signs(mirror: Mirror, hand: Hand) -> dict[str, np.ndarray]:
    """Per network key (``"self"``, ``"object.<model>"``) the signs its raw inputs flip under ``mirror``:
    the self network's ``q`` (dof,), an object network's ``[q_group, x]`` (J + 3,)."""
    signs = {"self": mirror.joint_signs.copy()}
    for model, served in hand.spec.object_models.items():
        per_group = [np.concatenate([mirror.joint_signs[hand.group_joints[g]], mirror.point_signs]) for g in served]
        if any(not np.array_equal(per_group[0], s) for s in per_group[1:]):
            raise ValueError(f"object model {model!r} serves groups whose joints mirror differently: "
                             f"it cannot be mirrored as one network")
        signs[f"object.{model}"] = per_group[0]
    return signs


def mirror_model(model: DistanceModel, hand: Hand | str) -> DistanceModel:
    """The learned model of ``hand`` made from ``model``, the model of the hand it mirrors.

    Parameters
    ----------
    model : DistanceModel of the mirrored hand (``allegro_left`` for ``allegro_right``)
    hand : the mirror-image hand (a name or Hand); its description declares ``[mirror] of = model.hand``

    Returns
    -------
    DistanceModel for ``hand``: the same networks with mirrored first layers, on the model's device,
    dtype and precision; its metadata says where it came from (``mirrored_from``: the hand and, for a
    model loaded from a file, that file's name and SHA-256) and carries no evaluation figures (they
    were the other hand's).
    """
    hand = hand if isinstance(hand, Hand) else Hand.load(hand)
    mirror = Mirror(hand)
    if model.hand.name == hand.name:
        raise ValueError(f"the model is already for {hand.name!r}")
    if model.hand.name != mirror.source.name:
        raise ValueError(f"{hand.name} mirrors {mirror.source.name}, not {model.hand.name} (the model's hand)")
    if set(model.hand.spec.object_models) != set(hand.spec.object_models):
        raise ValueError(f"{hand.name} and {model.hand.name} have different object models")
    signs = input_signs(mirror, hand)
    nets = {k: n.flip_inputs(signs[k]) for k, n in model.networks.items()}
    meta = {k: v for k, v in model.metadata.items() if k not in ("evaluation", "safety_margin")}  # the other hand's figures
    record = {"hand": model.hand.name, "axis": hand.spec.mirror.axis, "negated": list(hand.spec.mirror.negate)}
    if model.path is not None:  # the file it came from, by name and content
        record["weights"] = model.path.name
        record["sha256"] = hashlib.sha256(model.path.read_bytes()).hexdigest()
    meta["mirrored_from"] = record
    return DistanceModel(hand, nets.pop("self"), {k.split(".", 1)[1]: v for k, v in nets.items()}, meta,
                         model.device, model.dtype, model.precision)  # sphere bounds built from hand when first needed
