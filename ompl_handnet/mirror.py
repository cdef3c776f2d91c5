"""Mirror-image hands: the map between a hand and the hand it mirrors (``[mirror]`` in its hand.toml).

The right Allegro hand is the left one reflected in the hand frame's x-z plane (``y -> -y``) with the
abduction joints turning the other way. So each body of the right hand at ``q`` is the reflection of
the same body of the left hand at ``S q`` (``S`` flips the declared joints' signs), and every signed
distance carries over:

    d_right(q) = d_left(S q)          (between groups; same group pairs)
    d_right(q, x) = d_left(S q, P x)  (to a point x in the hand frame; P negates one coordinate)

up to the two hands' mesh differences (measured: docs/hand.md). Both maps are their own inverses, so
one :class:`Mirror` takes configurations, points, scenes and problems either way. The right hand's
learned model is the left one's with its first layers mirrored (:mod:`ompl_handnet.learn.mirror`).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .hand import Hand
from .validation import as_configurations, as_float_array

__all__ = ["Mirror", "problem_for"]


class Mirror:
    """The map between ``hand`` (a hand whose description declares ``[mirror]``) and the hand it mirrors.

    Parameters
    ----------
    hand : Hand declaring ``[mirror] of = ...``
    source : Hand, optional
        The mirrored hand (default: loaded from the declaration's ``of``).
    check : bool, default True
        Verify the declaration on the two hands' kinematics (:meth:`check`); a ``ValueError`` if it is wrong.

    Attributes
    ----------
    hand, source : Hand
    joint_signs : (dof,) float, +1 or -1 per canonical joint: ``q_source = joint_signs * q_hand``
    point_signs : (3,) float, +1 or -1 per hand-frame axis: ``x_source = point_signs * x_hand``
    """

    def __init__(self, hand: Hand, source: Hand | None = None, check: bool = True):
        spec = hand.spec.mirror
        if spec is None:
            raise ValueError(f"hand {hand.name!r} is not declared as another hand's mirror image "
                             f"(no [mirror] table in {hand.spec.source})")
        self.hand = hand
        self.source = source if source is not None else Hand.load(spec.of)
        if self.source.joint_names != hand.joint_names:
            raise ValueError(f"{hand.name} mirrors {self.source.name}, but their joints differ")
        self.joint_signs = np.where(np.isin(hand.joint_names, spec.negate), -1.0, 1.0)
        self.point_signs = np.where(np.array(["x", "y", "z"]) == spec.axis, -1.0, 1.0)
        if check:
            self.check()

    def __repr__(self) -> str:
        return f"Mirror({self.hand.name!r} <-> {self.source.name!r}, axis {self.hand.spec.mirror.axis!r})"

    def other(self, name: str) -> str:
        """The name of the hand a configuration of hand ``name`` maps onto."""
        if name not in (self.hand.name, self.source.name):
            raise ValueError(f"{self!r} maps {self.hand.name} and {self.source.name}, not {name!r}")
        return self.source.name if name == self.hand.name else self.hand.name

    # ------------------------------------------------------------------ the maps (either way)
    def q(self, Q) -> np.ndarray:
        """Configurations ``(..., dof)`` (rad, canonical order) of one hand -> the other's."""
        return _checked(Q, len(self.joint_signs), "Q") * self.joint_signs

    def points(self, X) -> np.ndarray:
        """Points ``(..., 3)`` (m, hand frame) of one hand's scene -> the other's."""
        return _checked(X, 3, "X") * self.point_signs

    def poses(self, T) -> np.ndarray:
        """Poses ``(..., 4, 4)`` in one hand's frame -> the mirrored poses in the other's: ``P T P``
        (a proper rigid transform again: the reflection applied on both sides)."""
        p = np.append(self.point_signs, 1.0)
        return np.asarray(T) * p[:, None] * p[None, :]

    def scene(self, scene):
        """A :class:`~ompl_handnet.planning.scene.Scene` reflected into the other hand's frame."""
        from .planning.scene import Scene

        return Scene(None if scene.empty else self.points(scene.points), scene.radii, t=scene.t)

    def problem(self, problem, name: str | None = None):
        """A :class:`~ompl_handnet.planning.problems.Problem` of one hand as the other hand's problem:
        start and goal mirrored, obstacles (and their motion) reflected, ``extra["hand"]`` the other
        hand, no stored exact baseline (it was timed on the other hand); named ``name`` (default: the same)."""
        extra = {k: v for k, v in problem.extra.items() if k not in ("hand", "file")}
        if "suite" in extra:
            extra["suite"] = {k: v for k, v in extra["suite"].items() if not k.startswith("exact")}
        extra["hand"] = self.other(problem.extra.get("hand", self.source.name))
        motion = problem.motion
        if motion is not None:
            motion = dataclasses.replace(motion, velocity=self.points(motion.velocity), amplitude=self.points(motion.amplitude))
        return dataclasses.replace(problem, name=name or problem.name, start=self.q(problem.start),
                                   goal=self.q(problem.goal), scene=self.scene(problem.scene), extra=extra,
                                   motion=motion)

    # ------------------------------------------------------------------ verification
    def check(self, n: int = 32, seed: int = 0, atol: float = 1e-9) -> None:
        """Raise ``ValueError`` unless the declaration holds on the kinematics: the same links and
        groups, mirrored joint limits, and every link frame of :attr:`hand` at ``q`` equal to the
        reflected frame of :attr:`source` at ``joint_signs * q`` (``n`` random configurations, to
        ``atol`` m / rad), and every group's base frame the reflection of the other hand's (the frames
        the object models take points in). The meshes' agreement is measured, not assumed (docs/hand.md)."""
        a, b = self.source, self.hand
        if a.link_names != b.link_names or a.groups != b.groups:
            raise ValueError(f"{b.name} cannot mirror {a.name}: their links or groups differ")
        s = self.joint_signs
        lo, hi = np.where(s < 0, -a.upper, a.lower), np.where(s < 0, -a.lower, a.upper)
        if not (np.allclose(lo, b.lower, atol=atol) and np.allclose(hi, b.upper, atol=atol)):
            raise ValueError(f"{b.name} cannot mirror {a.name}: the joint limits are not mirrored by the negated joints")
        q = b.sample(n, seed)
        err = np.abs(self.poses(a.fk(q * s)) - b.fk(q)).max()
        if err > atol:
            raise ValueError(f"{b.name} is not {a.name}'s mirror image as declared in {b.spec.source}: a link frame "
                             f"differs from the reflected one by {err:.3g}")
        for g in b.groups:  # the object models' input frames: x in them reflects like x in the hand frame
            if not np.allclose(self.poses(a.group_base[g]), b.group_base[g], atol=atol):
                raise ValueError(f"group {g!r}'s base frame of {b.name} is not the reflection of {a.name}'s")


def problem_for(problem, hand: Hand):
    """``problem`` as a problem of ``hand``: itself when it is ``hand``'s (``extra["hand"]``, default
    ``allegro_left``), mirrored when one of the two hands is declared the other's mirror image, else a
    ``ValueError``."""
    own = problem.extra.get("hand", "allegro_left")
    if own == hand.name:
        return problem
    if hand.spec.mirror is not None and Hand.load(hand.spec.mirror.of).name == own:
        return Mirror(hand).problem(problem)
    other = Hand.load(own)
    if other.spec.mirror is not None and Hand.load(other.spec.mirror.of).name == hand.name:
        return Mirror(other, source=hand).problem(problem)
    raise ValueError(f"problem {problem.name!r} is for hand {own!r}, and {hand.name!r} is not its mirror image")


def _checked(A, n: int, name: str) -> np.ndarray:
    """``A`` ``(..., n)`` as float64, refused (``ValueError``) for another last axis, NaN or inf."""
    a = as_float_array(A, name)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    as_configurations(a.reshape(-1, n), n, name)  # the project's finite check
    return a
