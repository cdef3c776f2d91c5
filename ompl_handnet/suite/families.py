"""Problem families: procedural, seeded generators of hand-planning problems.

Each family draws a *candidate* :class:`~ompl_handnet.planning.problems.Problem` from a numpy
generator; :mod:`~ompl_handnet.suite.generate` keeps a candidate only if its start and goal are
collision-free with the margin on the exact geometry (for a moving scene, at every step of its
horizon), the straight segment between them is not, and OMPL's RRTConnect with the exact checker
solves it within the baseline's time limit.

========== ===== =====================================================================================
family      dim   what
========== ===== =====================================================================================
fist16      16    open hand -> a closed pose (power grasp, pinch, tripod, random closed); 2-6 spheres of
                  4-12 mm on or near the fingertips' straight-line sweep
cloud16     16    surface point clouds (radius 0, 30-300 points) of objects (trimesh primitives, the
                  sliding objects) on the fingers' sweep, or held between two fingertips
random16    16    random start and goal; 1-8 spheres near the straight path
regrasp8    8     two fingers move (8 joints) around an object the others hold (like ``8d_regrasp``)
finger2     2     two joints of one finger around a sphere (like ``2d_static``)
dynamic16   16    fist16-like problems with 1-4 spheres crossing the path on linear or periodic tracks
                  (<= 0.2 m/s)
========== ===== =====================================================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..hand import Hand
from ..planning.problem import Problem
from ..planning.scene import Scene
from ..planning.scenefile import Motion

__all__ = ["Family", "FAMILIES", "family_names"]

#: fingers by name: canonical joint indices and the fingertip link
FINGERS = {"index": ([0, 1, 2, 3], "link_3.0_tip"), "middle": ([4, 5, 6, 7], "link_7.0_tip"),
           "ring": ([8, 9, 10, 11], "link_11.0_tip"), "thumb": ([12, 13, 14, 15], "link_15.0_tip")}
#: links whose sweep obstacles are placed on (fingertips and the middle phalanges)
SWEEP_LINKS = ["link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip", "link_2.0", "link_6.0", "link_10.0",
               "link_14.0"]
D_SAFE = 0.005  # m, as the shipped scenes
DT = 0.005  # s per step of a moving scene (200 Hz)
HORIZON = 2.0  # s over which a moving scene's start and goal must stay valid (the replanning run: 400 steps)


@dataclass(frozen=True)
class Family:
    """A problem family: ``draw(rng, hand) -> Problem`` (a candidate, not yet checked)."""

    name: str
    dim: int
    draw: Callable[[np.random.Generator, Hand], Problem]
    description: str


# ------------------------------------------------------------------------------ poses
def open_hand(rng: np.random.Generator, hand: Hand, noise: float = 0.05) -> np.ndarray:
    """The open hand (q = 0, thumb rotated in to 0.5 rad) with small uniform noise, in the limits."""
    q = np.zeros(hand.dof)
    q[12] = 0.5
    return np.clip(q + rng.uniform(-noise, noise, hand.dof), hand.lower, hand.upper)


def closed_pose(rng: np.random.Generator, hand: Hand, kind: str | None = None) -> np.ndarray:
    """A closed pose: ``power`` (every finger flexed, thumb opposed), ``pinch`` (index to thumb),
    ``tripod`` (index and middle to thumb) or ``random`` (every flexion in its upper half)."""
    kind = kind or rng.choice(["power", "pinch", "tripod", "random"])
    u = lambda lo, hi, n=1: rng.uniform(lo, hi, n)  # noqa: E731
    q = open_hand(rng, hand)
    flexed = {"power": ["index", "middle", "ring"], "pinch": ["index"], "tripod": ["index", "middle"]}
    if kind == "random":
        lo, hi = hand.lower, hand.upper
        q = rng.uniform(lo + 0.5 * (hi - lo), hi)
        for f in ("index", "middle", "ring"):  # abduction stays near the middle of its range
            q[FINGERS[f][0][0]] = u(-0.25, 0.25)[0]
        q[12] = u(0.6, hi[12])[0]
        return np.clip(q, lo, hi)
    for f in flexed[kind]:
        j = FINGERS[f][0]
        q[j] = np.concatenate([u(-0.2, 0.2), u(0.7, 1.5), u(0.6, 1.5), u(0.2, 1.1)])
    for f in set(("index", "middle", "ring")) - set(flexed[kind]):
        j = FINGERS[f][0]
        q[j[1:]] = u(0.0, 0.8, 3) if kind != "power" else q[j[1:]]
    q[12:16] = np.concatenate([u(0.9, 1.39), u(0.3, 1.1), u(0.3, 1.4), u(0.3, 1.2)])
    return np.clip(q, hand.lower, hand.upper)


def random_pose(rng: np.random.Generator, hand: Hand) -> np.ndarray:
    return hand.sample(1, rng)[0]


def _sweep_points(hand: Hand, start: np.ndarray, goal: np.ndarray, k: int, rng: np.random.Generator,
                  links=SWEEP_LINKS, t_range=(0.2, 0.8)) -> np.ndarray:
    """``k`` points on the straight-line sweep of random links: link origins at random ``t``, ``(k, 3)``."""
    t = rng.uniform(*t_range, size=k)
    Q = start[None] + t[:, None] * (goal - start)[None]
    names = [links[i] for i in rng.integers(0, len(links), size=k)]
    P = np.stack([hand.fk(Q[i], [names[i]])[0, :3, 3] for i in range(k)])  # k <= 8 calls: set-up, not a hot path
    return P


def _spheres_on_sweep(hand, start, goal, rng, n_range, r_range, links=SWEEP_LINKS) -> Scene:
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    c = _sweep_points(hand, start, goal, n, rng, links)
    r = rng.uniform(*r_range, size=n)
    off = rng.normal(size=(n, 3))
    off *= (rng.uniform(0, 1, size=n) * r)[:, None] / np.linalg.norm(off, axis=1, keepdims=True)  # within a radius
    return Scene(c + off, r)


# ------------------------------------------------------------------------------ families
def _fist16(rng, hand):
    start, goal = open_hand(rng, hand), closed_pose(rng, hand)
    if rng.uniform() < 0.2:  # mostly open -> closed, some closed -> open
        start, goal = goal, start
    scene = _spheres_on_sweep(hand, start, goal, rng, (2, 6), (0.004, 0.012))
    return Problem("fist16", start, goal, scene, D_SAFE)


def _cloud16(rng, hand):
    import trimesh

    from ..objects import primitive, sliding_objects

    start, goal = open_hand(rng, hand), closed_pose(rng, hand)
    if rng.uniform() < 0.3:
        goal = random_pose(rng, hand)
    kinds = ["box", "sphere", "cylinder", "capsule", "banana", "fork", "bottle"]
    kind = kinds[int(rng.integers(len(kinds)))]
    mesh = sliding_objects()[kind].copy() if kind in ("banana", "fork", "bottle") else primitive(kind, rng)
    if kind in ("banana", "fork", "bottle"):
        mesh.apply_scale(float(rng.uniform(0.4, 0.8)))  # fits between the fingers
    T = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))
    if rng.uniform() < 0.35:  # held between two fingertips of the start pose
        a, b = rng.choice(["index", "middle", "ring", "thumb"], size=2, replace=False)
        tips = hand.fk(start, [FINGERS[a][1], FINGERS[b][1]])[:, :3, 3]
        T[:3, 3] = tips.mean(axis=0)
    else:  # on the sweep
        T[:3, 3] = _sweep_points(hand, start, goal, 1, rng)[0]
    n = int(rng.integers(30, 301))
    scene = Scene.mesh(mesh, n, seed=int(rng.integers(2**31)), transform=T)
    return Problem("cloud16", start, goal, scene, D_SAFE, extra={"object": kind})


def _random16(rng, hand):
    start, goal = random_pose(rng, hand), random_pose(rng, hand)
    scene = _spheres_on_sweep(hand, start, goal, rng, (1, 8), (0.004, 0.012))
    return Problem("random16", start, goal, scene, D_SAFE)


TIP_RADIUS = 0.0125  # m, about the fingertips' half-width (the URDF's tip spheres: 12 mm)


def _regrasp8(rng, hand):
    import trimesh

    moving = [("middle", "ring"), ("index", "middle"), ("index", "ring")][int(rng.integers(3))]
    joints = FINGERS[moving[0]][0] + FINGERS[moving[1]][0]
    holder = [f for f in ("index", "middle", "ring") if f not in moving][0]
    base = closed_pose(rng, hand, "pinch")  # the holding finger and the thumb close on the object
    base[FINGERS["index"][0]], base[FINGERS[holder][0]] = base[FINGERS[holder][0]], base[FINGERS["index"][0]]
    tips = hand.fk(base, [FINGERS[holder][1], FINGERS["thumb"][1]])[:, :3, 3]
    axis = tips[1] - tips[0]
    gap = np.linalg.norm(axis) - 2 * TIP_RADIUS - 2 * (D_SAFE + 0.002)  # room for the object between the tips
    radius = float(np.clip(gap / 2, 0.005, 0.015))
    length = float(rng.uniform(0.05, 0.12))
    mesh = (trimesh.creation.cylinder if rng.uniform() < 0.5 else trimesh.creation.capsule)(radius=radius, height=length)
    side = np.cross(axis, rng.normal(size=3))  # the object lies across the tip-to-tip line
    T = trimesh.geometry.align_vectors([0, 0, 1], side)
    T[:3, 3] = tips.mean(axis=0)
    start, goal = base.copy(), base.copy()
    lo, hi = hand.lower[joints], hand.upper[joints]
    start[joints], goal[joints] = rng.uniform(lo, hi), rng.uniform(lo, hi)
    scene = Scene.mesh(mesh, 120, seed=int(rng.integers(2**31)), transform=T)
    return Problem("regrasp8", start, goal, scene, D_SAFE, joints=list(joints), extra={"object": "rod"})


def _finger2(rng, hand):
    finger = ["index", "middle", "ring"][int(rng.integers(3))]
    fj, tip = FINGERS[finger]
    pair = [fj[1], fj[2]] if rng.uniform() < 0.6 else [fj[2], fj[3]]
    base = open_hand(rng, hand, noise=0.0)
    start, goal = base.copy(), base.copy()
    lo, hi = hand.lower[pair], hand.upper[pair]
    start[pair], goal[pair] = rng.uniform(lo, lo + 0.4 * (hi - lo)), rng.uniform(lo + 0.4 * (hi - lo), hi)
    scene = _spheres_on_sweep(hand, start, goal, rng, (1, 1), (0.005, 0.012), links=[tip])
    return Problem("finger2", start, goal, scene, D_SAFE, joints=pair)


def _dynamic16(rng, hand):
    start, goal = open_hand(rng, hand), closed_pose(rng, hand)
    n = int(rng.integers(1, 5))
    meet = _sweep_points(hand, start, goal, n, rng)  # where each sphere crosses the path, at t_meet
    r = rng.uniform(0.005, 0.01, size=n)
    speed = rng.uniform(0.03, 0.2, size=n)  # m/s
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    periodic = rng.uniform(size=n) < 0.5
    t_meet = rng.uniform(0.2, 0.8, size=n) * HORIZON
    vel = np.where(periodic[:, None], 0.0, direction * speed[:, None])
    amp_len = rng.uniform(0.01, 0.03, size=n)
    period = np.where(periodic, 2 * np.pi * amp_len / speed, 1.0)  # peak speed 2 pi A / T; linear tracks: no amplitude
    amp = np.where(periodic[:, None], direction * amp_len[:, None], 0.0)
    phase = np.where(periodic, -2 * np.pi * t_meet / period, 0.0)  # on the path at t_meet
    centers = meet - vel * t_meet[:, None]  # linear: on the path at t_meet
    motion = Motion(DT, vel, amp, period, phase, int(np.ceil(HORIZON / DT)))
    return Problem("dynamic16", start, goal, Scene(centers, r), D_SAFE, motion=motion)


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("fist16", 16, _fist16, "open hand -> closed poses, 2-6 spheres on the fingertips' sweep"),
    Family("cloud16", 16, _cloud16, "object surface point clouds on the sweep or held between fingertips"),
    Family("random16", 16, _random16, "random start/goal, 1-8 spheres near the straight path"),
    Family("regrasp8", 8, _regrasp8, "two fingers move around an object the others hold"),
    Family("finger2", 2, _finger2, "two joints of one finger around a sphere"),
    Family("dynamic16", 16, _dynamic16, "1-4 spheres crossing the path on linear or periodic tracks"),
)}


def family_names() -> list[str]:
    return list(FAMILIES)
