"""Declarative planning scenes (TOML): hand, active joints, start, goal, obstacles, and their motion.

The shipped scenes are in ``ompl_handnet/scenes/`` (``scene_names()``); any other file is loaded by
path. Format::

    name = "16d_static"
    description = "..."
    hand = "allegro_left"            # a hand name or a hand.toml path
    d_safe = 0.005                   # m
    joints = ["joint_5.0", ...]      # active joints (optional: all); the others stay at start's values
    start = [16 values]              # rad, canonical joint order
    goal = [16 values]

    [[obstacle]]                     # any number; all in the hand's base frame, metres
    type = "sphere"                  # center, radius
    # "spheres": centers, radius (or radii) | "points": points, radius (default 0)
    # "capsule": p0, p1, radius, n (100) | "glue_stick": center, axis, length (0.147), radius (0.008), n (100)
    # "mesh": file (relative to this file), n (200), seed (0), transform (4 x 4, optional)

    [motion]                         # optional: a dynamic scene
    type = "sinusoid"                # every point moves by direction * amplitude * sin(step / steps_per_radian)
    direction = [1, 0, 0]
    amplitude = 0.018
    steps_per_radian = 20
    dt = 0.005                       # s per step

Loading checks (``validate=True``) that start and goal are collision-free with the margin on the exact
ground truth (for dynamic scenes at every step of one period of the motion) and that the straight
line between them is not (else it is no planning problem). Errors name the file and the key.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .problems import Problem
from .scene import Scene

__all__ = ["Motion", "load_scene", "scene_names", "scene_path"]

_TOP = {"name", "description", "hand", "d_safe", "joints", "start", "goal", "obstacle", "motion"}
_OBSTACLE_KEYS = {
    "sphere": ({"center", "radius"}, set()),
    "spheres": ({"centers"}, {"radius", "radii"}),
    "points": ({"points"}, {"radius"}),
    "capsule": ({"p0", "p1", "radius"}, {"n"}),
    "glue_stick": ({"center", "axis"}, {"length", "radius", "n"}),
    "mesh": ({"file"}, {"n", "seed", "transform"}),
}


@dataclass
class Motion:
    """Known obstacle motion: each point moves by ``direction * amplitude * sin(step / steps_per_radian)``."""

    direction: np.ndarray
    amplitude: float
    steps_per_radian: float
    dt: float

    def offset(self, step: int) -> np.ndarray:
        return self.direction * self.amplitude * np.sin(step / self.steps_per_radian)

    @property
    def period_steps(self) -> int:
        return int(np.ceil(2 * np.pi * self.steps_per_radian))


def scene_names() -> list[str]:
    """Names of the scenes shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("ompl_handnet").joinpath("scenes").iterdir()
                  if p.name.endswith(".toml"))


def scene_path(name_or_path: str | Path) -> Path:
    """A shipped scene's file by name, or the given path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ValueError(f"scene file {p} does not exist")
        return p
    f = resources.files("ompl_handnet").joinpath("scenes", f"{name_or_path}.toml")
    if not f.is_file():
        raise ValueError(f"unknown scene {name_or_path!r}; shipped scenes: {', '.join(scene_names())}")
    return Path(str(f))


def _vec(raw, key: str, where: str, shape: tuple) -> np.ndarray:
    try:
        a = np.asarray(raw[key], dtype=float)
    except KeyError:
        raise ValueError(f"{where}: missing key {key!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key!r} must be numbers") from None
    if any(s != -1 and s != a for s, a in zip(shape, a.shape)) or a.ndim != len(shape):
        raise ValueError(f"{where}: {key!r} must have shape {tuple('N' if s == -1 else s for s in shape)}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{where}: {key!r} contains NaN or inf")
    return a


def _num(raw, key: str, where: str, default=None, positive: bool = True) -> float:
    if key not in raw:
        if default is None:
            raise ValueError(f"{where}: missing key {key!r}")
        return float(default)
    v = raw[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v < 0):
        raise ValueError(f"{where}: {key!r} must be a {'non-negative ' if positive else ''}number, got {v!r}")
    return float(v)


def _obstacle(raw: dict, where: str, folder: Path) -> Scene:
    kind = raw.get("type")
    if kind not in _OBSTACLE_KEYS:
        raise ValueError(f"{where}: type must be one of {', '.join(_OBSTACLE_KEYS)}, got {kind!r}")
    need, opt = _OBSTACLE_KEYS[kind]
    unknown = set(raw) - need - opt - {"type"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)} for a {kind}")
    if kind == "sphere":
        return Scene.sphere(_vec(raw, "center", where, (3,)), _num(raw, "radius", where))
    if kind == "spheres":
        c = _vec(raw, "centers", where, (-1, 3))
        r = _vec(raw, "radii", where, (len(c),)) if "radii" in raw else _num(raw, "radius", where, 0.0)
        return Scene(c, r)
    if kind == "points":
        return Scene(_vec(raw, "points", where, (-1, 3)), _num(raw, "radius", where, 0.0))
    if kind == "capsule":
        return Scene.capsule(_vec(raw, "p0", where, (3,)), _vec(raw, "p1", where, (3,)), _num(raw, "radius", where),
                             int(_num(raw, "n", where, 100)))
    if kind == "glue_stick":
        return Scene.glue_stick(_vec(raw, "center", where, (3,)), _vec(raw, "axis", where, (3,)),
                                _num(raw, "length", where, 0.147), _num(raw, "radius", where, 0.008),
                                int(_num(raw, "n", where, 100)))
    import trimesh

    f = folder / str(raw["file"])
    if not f.exists():
        raise ValueError(f"{where}: mesh file {f} does not exist")
    T = _vec(raw, "transform", where, (4, 4)) if "transform" in raw else None
    return Scene.mesh(trimesh.load(f, force="mesh"), int(_num(raw, "n", where, 200)), int(_num(raw, "seed", where, 0)), T)


def load_scene(name_or_path: str | Path, validate: bool = True, groundtruth=None) -> Problem:
    """Load a scene file (or a shipped scene by name) into a :class:`Problem` (``problem.motion`` is a
    :class:`Motion` for dynamic scenes, and ``problem.scene_at(step)`` gives the obstacles at a step)."""
    from ..hand import Hand

    path = scene_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    unknown = set(raw) - _TOP
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)}; known: {sorted(_TOP)}")
    hand = Hand.load(raw.get("hand", "allegro_left"))
    start = _vec(raw, "start", str(path), (hand.dof,))
    goal = _vec(raw, "goal", str(path), (hand.dof,))
    for key, q in (("start", start), ("goal", goal)):
        if not hand.within_limits(q[None])[0]:
            raise ValueError(f"{path}: {key} is outside the joint limits of {hand.name}")
    joints = raw.get("joints")
    if joints is not None:
        bad = [j for j in joints if j not in hand.joint_names]
        if bad or not joints:
            raise ValueError(f"{path}: joints must be names of {hand.name}'s joints, got {bad or joints}")
        joints = [hand.joint_names.index(j) for j in joints]
        fixed = np.setdiff1d(np.arange(hand.dof), joints)
        if not np.allclose(start[fixed], goal[fixed]):
            raise ValueError(f"{path}: start and goal differ in joints that are not active")
    scene = Scene()
    for k, ob in enumerate(raw.get("obstacle", [])):
        scene = scene + _obstacle(ob, f"{path}: obstacle {k + 1}", path.parent)
    motion = None
    if "motion" in raw:
        m = raw["motion"]
        where = f"{path}: [motion]"
        if m.get("type") != "sinusoid":
            raise ValueError(f"{where}: type must be 'sinusoid', got {m.get('type')!r}")
        extra = set(m) - {"type", "direction", "amplitude", "steps_per_radian", "dt"}
        if extra:
            raise ValueError(f"{where}: unknown keys {sorted(extra)}")
        d = _vec(m, "direction", where, (3,))
        if np.linalg.norm(d) == 0:
            raise ValueError(f"{where}: direction must not be zero")
        motion = Motion(d / np.linalg.norm(d), _num(m, "amplitude", where), _num(m, "steps_per_radian", where),
                        _num(m, "dt", where))
    p = Problem(str(raw.get("name", path.stem)), start, goal, scene, _num(raw, "d_safe", str(path), 0.005), joints,
                str(raw.get("description", "")).strip(), {"file": str(path), "hand": hand.name})
    p.motion = motion
    if validate:
        _validate(p, hand, groundtruth, path)
    return p


def _validate(p: Problem, hand, groundtruth, path: Path) -> None:
    from ..groundtruth import GroundTruth

    gt = groundtruth or GroundTruth(hand, progress=False)
    steps = range(p.motion.period_steps) if p.motion is not None else [0]
    for k in steps:
        sc = p.scene_at(k)
        X, r = (None, None) if sc.empty else (sc.points, sc.radii)
        d = np.atleast_1d(gt.min_distance(np.stack([p.start, p.goal]), X, r))
        for name, v in zip(("start", "goal"), d):
            if v <= p.d_safe:
                at = f" at step {k} of the motion" if p.motion is not None else ""
                raise ValueError(f"{path}: the {name} is not collision-free with the margin{at} "
                                 f"(exact distance {1e3 * v:.2f} mm, d_safe {1e3 * p.d_safe:.1f} mm)")
    sc = p.scene
    n = max(2, int(np.ceil(np.abs(p.goal - p.start).max() / 0.01)) + 1)
    line = np.linspace(p.start, p.goal, n)
    d = np.atleast_1d(gt.min_distance(line, None if sc.empty else sc.points, None if sc.empty else sc.radii))
    if d.min() > p.d_safe:
        raise ValueError(f"{path}: the straight line from start to goal is collision-free (min exact distance "
                         f"{1e3 * d.min():.2f} mm): not a planning problem")
