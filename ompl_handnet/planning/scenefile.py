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
    # or type = "tracks": per obstacle point, moved by velocity t + amplitude sin(2 pi t / period + phase)
    # (t = step dt): dt, horizon (s: start and goal are checked over it), velocity (N x 3, m/s),
    # amplitude (N x 3, m), period (N, s), phase (N, rad); velocity and amplitude optional

    [suite]                          # optional: written by ompl_handnet.suite for its problems
    family = "fist16"                # seed, index, exact_baseline_s (s), exact_baseline_planner

Loading checks (``validate=True``) that start and goal are collision-free with the margin on the exact
ground truth (for dynamic scenes at every step of one period of the motion) and that the straight
line between them is not (else it is no planning problem). Errors name the file and the key.

JSON problem files (``ompl-handnet plan FILE``, :func:`load_problem_file`)::

    {"start": [16 rad], "goal": [16 rad],
     "obstacles": {"points": [[x, y, z], ...], "radii": r or [r, ...]},   (optional; m, hand frame)
     "joints": ["joint_5.0", 6, ...],                                     (optional: names or indices)
     "d_safe": 0.005, "name": "...", "description": "..."}                 (optional)

Every file is read through :func:`~ompl_handnet.resources.read_text`: a missing, unreadable or undecodable file is a
``ValueError`` naming it. Unknown keys and values of the wrong type or shape are errors too.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..resources import read_text, read_toml
from .problem import Problem
from .scene import Scene

__all__ = ["Motion", "load_problem_file", "load_scene", "problem_issue", "save_scene", "scene_names", "scene_path"]

_PROBLEM_KEYS = {"name", "description", "start", "goal", "obstacles", "joints", "d_safe"}
_TOP = {"name", "description", "hand", "d_safe", "joints", "start", "goal", "obstacle", "motion", "suite"}
#: a problem suite's record of where a problem came from and its exact baseline (ompl_handnet.suite)
_SUITE_KEYS = {"family": str, "seed": int, "index": int, "exact_baseline_s": float, "exact_baseline_planner": str}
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
    """Known obstacle motion, per point: at ``t = step * dt`` (s) a point has moved by
    ``velocity * t + amplitude * sin(2 pi t / period + phase)`` (m).

    Attributes
    ----------
    dt : s per step
    velocity : (N, 3) or (3,) m/s (a linear drift)
    amplitude : (N, 3) or (3,) m (a periodic motion's extent and direction)
    period : (N,) or () s (inf: no periodic part)
    phase : (N,) or () rad
    horizon_steps : steps over which the scene is checked (start and goal valid at every one): a
        periodic motion's period, or the horizon a file gives
    """

    dt: float
    velocity: np.ndarray
    amplitude: np.ndarray
    period: np.ndarray
    phase: np.ndarray
    horizon_steps: int

    @classmethod
    def sinusoid(cls, direction, amplitude: float, steps_per_radian: float, dt: float) -> "Motion":
        """Every point moves by ``direction * amplitude * sin(step / steps_per_radian)``."""
        d = np.asarray(direction, dtype=float)
        return cls(dt, np.zeros(3), d / np.linalg.norm(d) * amplitude, np.asarray(2 * np.pi * steps_per_radian * dt),
                   np.asarray(0.0), int(np.ceil(2 * np.pi * steps_per_radian)))

    def offset(self, step: int) -> np.ndarray:
        """Displacement (m) of every point at ``step``: ``(N, 3)`` (or ``(3,)`` when shared)."""
        t = step * self.dt
        wave = np.asarray(np.sin(2 * np.pi * t / self.period + self.phase))  # () or (N,)
        return self.velocity * t + self.amplitude * wave[..., None]

    def speed(self) -> float:
        """The largest speed of any point (m/s): per point, its drift plus its periodic peak speed (a bound)."""
        v = np.linalg.norm(np.atleast_2d(self.velocity), axis=1)
        a = np.linalg.norm(np.atleast_2d(self.amplitude), axis=1) * 2 * np.pi / np.atleast_1d(self.period)
        return float(np.max(v + a))

    @property
    def period_steps(self) -> int:  # the name older code knows
        return self.horizon_steps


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
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{where}: {key!r} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{where}: {key!r} contains NaN or inf")
    return a


def _num(raw, key: str, where: str, default=None, positive: bool = True, strict: bool = False) -> float:
    """A finite number (``positive``: >= 0; ``strict``: > 0)."""
    if key not in raw:
        if default is None:
            raise ValueError(f"{where}: missing key {key!r}")
        return float(default)
    v = raw[key]
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v < 0)
            or (strict and v <= 0)):
        kind = "positive " if strict else "non-negative " if positive else ""
        raise ValueError(f"{where}: {key!r} must be a finite {kind}number, got {v!r}")
    return float(v)


def _int(raw, key: str, where: str, default: int, minimum: int = 0) -> int:
    """An integer >= ``minimum`` (a float with an integer value is accepted)."""
    if key not in raw:
        return int(default)
    v = raw[key]
    if isinstance(v, float) and np.isfinite(v) and v == int(v):
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"{where}: {key!r} must be an integer >= {minimum}, got {v!r}")
    return v


def _str(raw, key: str, where: str, default: str) -> str:
    v = raw.get(key, default)
    if not isinstance(v, str):
        raise ValueError(f"{where}: {key!r} must be a string, got {v!r}")
    return v


def _joints(value, hand, where: str) -> list[int] | None:
    """Active joints given as a list of joint names or indices -> indices (None: all joints)."""
    if value is None:
        return None
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where}: 'joints' must be a non-empty list of {hand.name}'s joint names or indices, got {value!r}")
    idx = []
    for j in value:
        if isinstance(j, str) and j in hand.joint_names:
            idx.append(hand.joint_names.index(j))
        elif isinstance(j, int) and not isinstance(j, bool) and 0 <= j < hand.dof:
            idx.append(j)
        else:
            raise ValueError(f"{where}: 'joints': {j!r} is not a joint of {hand.name} (names {hand.joint_names[0]} .. "
                             f"{hand.joint_names[-1]}, or indices 0 .. {hand.dof - 1})")
    if len(set(idx)) != len(idx):
        raise ValueError(f"{where}: 'joints' lists a joint twice: {value!r}")
    return idx


def _hand(raw, where: str, default="allegro_left"):
    from ..hand import Hand

    name = raw.get("hand", default)
    if not isinstance(name, str):
        raise ValueError(f"{where}: 'hand' must be a hand name or a hand.toml path, got {name!r}")
    try:
        return Hand.load(name)
    except ValueError as e:
        raise ValueError(f"{where}: 'hand': {e}") from None


def _start_goal(raw, hand, where: str, joints) -> tuple[np.ndarray, np.ndarray]:
    for key in ("start", "goal"):
        if key not in raw:
            raise ValueError(f"{where}: missing key {key!r} ({hand.dof} joint angles, rad, canonical order)")
    start = _vec(raw, "start", where, (hand.dof,))
    goal = _vec(raw, "goal", where, (hand.dof,))
    for key, q in (("start", start), ("goal", goal)):
        if not hand.within_limits(q[None])[0]:
            raise ValueError(f"{where}: {key} is outside the joint limits of {hand.name}")
    if joints is not None:
        fixed = np.setdiff1d(np.arange(hand.dof), joints)
        if not np.allclose(start[fixed], goal[fixed]):
            raise ValueError(f"{where}: start and goal differ in joints that are not active")
    return start, goal


def _obstacle(raw: dict, where: str, folder: Path) -> Scene:
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: an obstacle is a table ([[obstacle]] with type = ...), got {raw!r}")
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
                             _int(raw, "n", where, 100, 2))
    if kind == "glue_stick":
        return Scene.glue_stick(_vec(raw, "center", where, (3,)), _vec(raw, "axis", where, (3,)),
                                _num(raw, "length", where, 0.147), _num(raw, "radius", where, 0.008),
                                _int(raw, "n", where, 100, 2))
    import trimesh

    if not isinstance(raw["file"], str) or not raw["file"]:
        raise ValueError(f"{where}: 'file' must be a mesh file name, got {raw['file']!r}")
    f = folder / raw["file"]
    if not f.is_file():
        raise ValueError(f"{where}: mesh file {f} does not exist")
    T = _vec(raw, "transform", where, (4, 4)) if "transform" in raw else None
    n, seed = _int(raw, "n", where, 200, 1), _int(raw, "seed", where, 0, 0)
    try:
        mesh = trimesh.load(f, force="mesh")
    except Exception as e:  # a user's file: whatever trimesh cannot parse is bad input
        raise ValueError(f"{where}: cannot load mesh file {f}: {e}") from None
    if len(getattr(mesh, "faces", ())) == 0:
        raise ValueError(f"{where}: mesh file {f} has no faces")
    return Scene.mesh(mesh, n, seed, T)


def _suite_record(raw, where: str) -> dict:
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: must be a table")
    unknown = set(raw) - set(_SUITE_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; known: {sorted(_SUITE_KEYS)}")
    for k, v in raw.items():
        kind = _SUITE_KEYS[k]
        ok = isinstance(v, kind) and not isinstance(v, bool) or (kind is float and isinstance(v, int) and not isinstance(v, bool))
        if not ok:
            raise ValueError(f"{where}: {k!r} must be a{'n integer' if kind is int else ' number' if kind is float else ' string'}, got {v!r}")
    return dict(raw)


_MOTION_KEYS = {"sinusoid": ({"type", "direction", "amplitude", "steps_per_radian", "dt"}, set()),
                "tracks": ({"type", "dt", "horizon"}, {"velocity", "amplitude", "period", "phase"})}


def _motion(m: dict, where: str, n_points: int) -> Motion:
    kind = m.get("type")
    if kind not in _MOTION_KEYS:
        raise ValueError(f"{where}: type must be one of {', '.join(_MOTION_KEYS)}, got {kind!r}")
    need, opt = _MOTION_KEYS[kind]
    if set(m) - need - opt:
        raise ValueError(f"{where}: unknown keys {sorted(set(m) - need - opt)} for type {kind!r}")
    if need - set(m):
        raise ValueError(f"{where}: missing keys {sorted(need - set(m))} for type {kind!r}")
    dt = _num(m, "dt", where, strict=True)
    if kind == "sinusoid":
        d = _vec(m, "direction", where, (3,))
        if np.linalg.norm(d) == 0:
            raise ValueError(f"{where}: direction must not be zero")
        return Motion.sinusoid(d, _num(m, "amplitude", where), _num(m, "steps_per_radian", where, strict=True), dt)
    n = n_points
    vel = _vec(m, "velocity", where, (n, 3)) if "velocity" in m else np.zeros((n, 3))
    amp = _vec(m, "amplitude", where, (n, 3)) if "amplitude" in m else np.zeros((n, 3))
    if "amplitude" in m and "period" not in m:
        raise ValueError(f"{where}: 'amplitude' needs 'period' (s, one per obstacle point)")
    period = _vec(m, "period", where, (n,)) if "period" in m else np.full(n, np.inf)
    if (period <= 0).any():
        raise ValueError(f"{where}: period must be > 0 (s)")
    phase = _vec(m, "phase", where, (n,)) if "phase" in m else np.zeros(n)
    horizon = _num(m, "horizon", where, strict=True)
    return Motion(dt, vel, amp, period, phase, int(np.ceil(horizon / dt)))


def load_scene(name_or_path: str | Path, validate: bool = True, groundtruth=None) -> Problem:
    """Load a scene file (or a shipped scene by name) into a :class:`Problem` (``problem.motion`` is a
    :class:`Motion` for dynamic scenes, and ``problem.scene_at(step)`` gives the obstacles at a step)."""
    path = scene_path(name_or_path)
    raw = read_toml(path, "scene file")
    unknown = set(raw) - _TOP
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)}; known: {sorted(_TOP)}")
    hand = _hand(raw, str(path))
    joints = _joints(raw.get("joints"), hand, str(path))
    start, goal = _start_goal(raw, hand, str(path), joints)
    name, description = _str(raw, "name", str(path), path.stem), _str(raw, "description", str(path), "")
    obstacles = raw.get("obstacle", [])
    if not isinstance(obstacles, list):
        raise ValueError(f"{path}: 'obstacle' must be an array of tables ([[obstacle]], one per obstacle)")
    scene = Scene()
    for k, ob in enumerate(obstacles):
        scene = scene + _obstacle(ob, f"{path}: obstacle {k + 1}", path.parent)
    motion = None
    if "motion" in raw:
        m = raw["motion"]
        where = f"{path}: [motion]"
        if not isinstance(m, dict):
            raise ValueError(f"{where}: must be a table ([motion] with type = \"sinusoid\", ...)")
        motion = _motion(m, where, len(scene))
    p = Problem(name, start, goal, scene, _num(raw, "d_safe", str(path), 0.005), joints,
                description.strip(), {"file": str(path), "hand": hand.name})
    if "suite" in raw:
        p.extra["suite"] = _suite_record(raw["suite"], f"{path}: [suite]")
    p.motion = motion
    if validate:
        _validate(p, hand, groundtruth, path)
    return p


def _toml_value(v) -> str:
    """A TOML literal for a string, a number or a nested list of numbers."""
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON's string escapes are TOML's basic-string escapes
    a = np.asarray(v)
    if a.ndim == 0:
        return repr(round(float(a), 9))
    return "[" + ", ".join(_toml_value(x) for x in a) + "]"


def save_scene(problem: Problem, path: str | Path, hand=None) -> Path:
    """Write ``problem`` as a scene file that :func:`load_scene` reads back to the same problem
    (obstacles as one ``spheres`` table, a motion as ``tracks``). Written to a temporary file and
    renamed: a scene file is either whole or absent."""
    from ..hand import Hand

    hand = hand if isinstance(hand, Hand) else Hand.load(hand or problem.extra.get("hand", "allegro_left"))
    lines = [f"name = {_toml_value(problem.name)}"]
    if problem.description:
        lines.append(f"description = {_toml_value(problem.description)}")
    lines += [f"hand = {_toml_value(hand.name)}", f"d_safe = {_toml_value(problem.d_safe)}"]
    if problem.joints is not None:
        lines.append("joints = [" + ", ".join(f'"{hand.joint_names[int(j)]}"' for j in problem.joints) + "]")
    lines += [f"start = {_toml_value(problem.start)}", f"goal = {_toml_value(problem.goal)}"]
    sc = problem.scene
    if not sc.empty:
        lines += ["", "[[obstacle]]", 'type = "spheres"', f"centers = {_toml_value(sc.points)}",
                  f"radii = {_toml_value(sc.radii)}"]
    if "suite" in problem.extra:
        lines += ["", "[suite]"] + [f"{k} = {_toml_value(v) if not isinstance(v, int) else v}"
                                    for k, v in problem.extra["suite"].items()]
    m = problem.motion
    if m is not None:
        n = len(sc)
        lines += ["", "[motion]", 'type = "tracks"', f"dt = {_toml_value(m.dt)}",
                  f"horizon = {_toml_value(m.horizon_steps * m.dt)}",
                  f"velocity = {_toml_value(np.broadcast_to(m.velocity, (n, 3)))}"]
        if np.any(m.amplitude != 0):
            lines += [f"amplitude = {_toml_value(np.broadcast_to(m.amplitude, (n, 3)))}",
                      f"period = {_toml_value(np.broadcast_to(m.period, (n,)))}",
                      f"phase = {_toml_value(np.broadcast_to(m.phase, (n,)))}"]
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path


def load_problem_file(path: str | Path, hand="allegro_left") -> Problem:
    """Load a JSON problem file (the format in this module's docstring) into a :class:`Problem` for
    ``hand`` (a name or a :class:`~ompl_handnet.hand.Hand`). Unknown keys, wrong types or shapes,
    NaN/inf, joints that are not the hand's and a negative ``d_safe`` are errors naming the file and
    the key. The problem is not checked for collisions (``plan`` verifies its answer)."""
    path = Path(path)
    text = read_text(path, "problem file")
    def no_duplicates(pairs):
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"{path}: keys given twice: {twice}")
        return dict(pairs)

    try:
        raw = json.loads(text, object_pairs_hook=no_duplicates)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}:{e.lineno}: not valid JSON: {e.msg} (column {e.colno})") from None
    where = str(path)
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: a problem file is a JSON object {{\"start\": [...], \"goal\": [...], ...}}, "
                         f"got {type(raw).__name__}")
    unknown = set(raw) - _PROBLEM_KEYS
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; known: {sorted(_PROBLEM_KEYS)}")
    from ..hand import Hand

    hand = hand if isinstance(hand, Hand) else Hand.load(hand)  # the caller's, not the file's: no file prefix
    joints = _joints(raw.get("joints"), hand, where)
    start, goal = _start_goal(raw, hand, where, joints)
    scene = Scene()
    obs = raw.get("obstacles")
    if obs is not None:
        ow = f"{where}: 'obstacles'"
        if not isinstance(obs, dict):
            raise ValueError(f"{ow} must be an object {{\"points\": [[x, y, z], ...], \"radii\": r or [r, ...]}}, "
                             f"got {type(obs).__name__}")
        extra = set(obs) - {"points", "radii"}
        if extra:
            raise ValueError(f"{ow}: unknown keys {sorted(extra)}; known: ['points', 'radii']")
        pts = np.zeros((0, 3)) if obs.get("points") == [] else _vec(obs, "points", ow, (-1, 3))
        if isinstance(obs.get("radii"), list):
            radii = _vec(obs, "radii", ow, (len(pts),))
            if (radii < 0).any():
                raise ValueError(f"{ow}: 'radii' must be >= 0")
        else:
            radii = _num(obs, "radii", ow, 0.0)
        scene = Scene(pts, radii) if len(pts) else Scene()
    return Problem(_str(raw, "name", where, path.stem), start, goal, scene, _num(raw, "d_safe", where, 0.005), joints,
                   _str(raw, "description", where, ""), {"file": str(path), "hand": hand.name})


def _validate(p: Problem, hand, groundtruth, path: Path) -> None:
    from ..groundtruth import GroundTruth

    issue = problem_issue(p, groundtruth or GroundTruth(hand, progress=False))
    if issue is not None:
        raise ValueError(f"{path}: {issue}")


def problem_issue(p: Problem, gt) -> str | None:
    """Why ``p`` is not a planning problem on the exact geometry ``gt`` (a GroundTruth), or None: the
    start and the goal must be collision-free with the margin (a moving scene: at every step of its
    horizon), the straight segment between them must not be (checked every 0.01 rad; a moving scene:
    at one of five instants of its horizon)."""
    from .verify import densify

    steps = range(p.motion.horizon_steps) if p.motion is not None else [0]
    ends = np.stack([p.start, p.goal])
    for k in steps:
        sc = p.scene_at(k)
        d = np.atleast_1d(gt.min_distance(ends, None if sc.empty else sc.points, None if sc.empty else sc.radii))
        for name, v in zip(("start", "goal"), d):
            if v <= p.d_safe:
                at = f" at step {k} of the motion" if p.motion is not None else ""
                return (f"the {name} is not collision-free with the margin{at} "
                        f"(exact distance {1e3 * v:.2f} mm, d_safe {1e3 * p.d_safe:.1f} mm)")
    line = densify(ends, 0.01)
    best = np.inf
    for k in (np.linspace(0, steps[-1], 5).astype(int) if p.motion is not None else [0]):
        sc = p.scene_at(int(k))
        best = min(best, float(np.min(gt.min_distance(line, None if sc.empty else sc.points,
                                                      None if sc.empty else sc.radii))))
        if best <= p.d_safe:
            return None
    return (f"the straight line from start to goal is collision-free (min exact distance {1e3 * best:.2f} mm): "
            "not a planning problem")
