"""Benchmark configs in the OMPL benchmark config style (INI), extended with the keys our scenes need.

::

    [problem]
    name = 16d_static            ; experiment name in the database (for a suite: the database's name)
    scene = 16d_static           ; a shipped scene name, or a scene file (relative to this config)
    ; suite = fist16/test        ; instead of scene: a shipped suite (family/split) or a suite folder
    ; problems = 2               ; with a suite: only its first N problems (optional)
    ; hand = allegro_right       ; run a scene on a hand that mirrors the scene's (optional; mirrored)
    resolution = 0.03            ; rad between the states checked on an edge (optional)

    [benchmark]
    time_limit = 5.0             ; s per run
    mem_limit = 4096             ; MB
    run_count = 20
    seed = 1                     ; run k of our planners uses seed + k; OMPL's sampler gets seed + 1 once
    dynamic_steps = 200          ; dynamic scenes only: replanning steps per run (default 200)
    verify_every = 10            ; dynamic: exact check of the current path every N steps (default 10)
    simplify = false             ; OMPL's path simplification after each run (simplified_* columns)

    [planner]
    DSRRTstar =                  ; a planner name; its parameters as key=value pairs
    DynamicPRMstar = n_samples=200
    RRTConnect = range=0.5
    RRTConnect.exact = range=0.5 checker=exact   ; NAME.LABEL: another entry; checker=exact uses the
                                                 ; exact ground truth (its own experiment)
    RRTConnect.sph = range=0.5 checker=spheres:covering  ; the hand as spheres (spheres:coarse | spheres:covering)
    RRTConnect.ref = checker=refined   ; the learned model, exact within 3 mm of d_safe

Errors name the file and line and nothing is run: unknown sections, keys, planners and planner
parameters; values of the wrong type (our planners' parameters must have their default's type, OMPL's
the type their setter takes, tried on a dummy planner); NaN, inf and out-of-range numbers; a scene
that is neither shipped nor a file.
"""
from __future__ import annotations

import ast
import configparser
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BenchmarkConfig", "PlannerEntry", "load_config", "slug"]

_SECTIONS = {"problem": {"name", "scene", "suite", "problems", "resolution", "hand"},
             "benchmark": {"time_limit", "mem_limit", "run_count", "seed", "dynamic_steps", "verify_every", "simplify"},
             "planner": None}


#: how a benchmark's runs are cut into tasks: all planners of a problem and checker, or one planner
SPLITS = ("experiment", "planner")

@dataclass
class PlannerEntry:
    """One ``[planner]`` line: ``label`` (unique, as in the database), ``planner`` (registry name),
    ``params`` (keyword arguments or OMPL setter names), ``checker`` (one of :data:`~ompl_handnet.planning.api.CHECKERS`:
    learned | exact | refined | spheres:coarse | spheres:covering)."""

    label: str
    planner: str
    params: dict = field(default_factory=dict)
    checker: str = "learned"

    def make(self, si, seed: int):
        """The planner on space information ``si``, named :attr:`label`; ours are seeded with ``seed``
        unless the entry sets one."""
        from ..planning.planners import PYTHON_PLANNERS, make_planner

        params = dict(self.params)
        if self.planner in PYTHON_PLANNERS:
            params.setdefault("seed", seed)
        p = make_planner(self.planner, si, **params)
        p.setName(self.label)
        return p


@dataclass
class BenchmarkConfig:
    path: Path
    name: str
    scene: str | None
    resolution: float
    time_limit: float
    mem_limit: float
    run_count: int
    seed: int
    dynamic_steps: int
    verify_every: int
    planners: list[PlannerEntry]
    suite: str | None = None  # a shipped suite (family/split) or a folder relative to the config
    max_problems: int | None = None  # with a suite: its first N problems
    simplify: bool = False
    hand: str | None = None  # run the scene mirrored onto this hand (ompl_handnet.mirror); None: the scene's  # OMPL simplifies each solution (the runs' simplified_* columns)


def slug(name: str) -> str:
    """A file-name-safe form of an experiment name."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name).strip("_")


def _line_of(text: str, section: str, key: str | None) -> int:
    """1-based line of ``key`` in ``[section]`` (or of the section header)."""
    cur = None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s.startswith("[") and s.endswith("]"):
            cur = s[1:-1].strip().lower()
            if key is None and cur == section:
                return n
        elif cur == section and key is not None and s.split("=", 1)[0].strip().lower() == key.lower():
            return n
    return 0


def _value(text: str) -> object:
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _type_error(v, kind: str) -> str | None:
    """Why ``v`` is not a value of ``kind`` (bool | int | float: what OMPL's setters take), or None."""
    if kind == "bool":
        return None if isinstance(v, bool) else "must be True or False"
    if kind == "int":
        return None if isinstance(v, int) and not isinstance(v, bool) else "must be an integer"
    if kind == "float":
        if not _is_number(v):
            return "must be a number"
        return None if math.isfinite(v) else "must be finite"
    return None


def _dummy_si():
    """A tiny space information to try planner constructors and setters on (nothing is planned)."""
    from ompl import base as ob

    space = ob.RealVectorStateSpace(2)
    b = ob.RealVectorBounds(2)
    b.setLow(0.0)
    b.setHigh(1.0)
    space.setBounds(b)
    return space, ob.SpaceInformation(space)


_SETTER = re.compile(r"^set\w*\(self, \w+: (float|int|bool)\) -> None$")


def _bad_params(name: str, params: dict, raw: dict) -> str | None:
    """Why the parameters of planner ``name`` are bad (type, value, or rejected by the planner), or None.
    ``raw`` holds the values as written."""
    from ompl import geometric as og

    from ..planning.planners import PYTHON_PLANNERS, make_planner

    if name in PYTHON_PLANNERS:
        try:  # the planners' own check, the one their constructor makes
            PYTHON_PLANNERS[name].Settings.from_params(params, name)
        except ValueError as e:
            return str(e)
    else:
        cls = getattr(og, name)
        for k, v in params.items():
            setter = "set" + k[:1].upper() + k[1:]
            doc = (getattr(cls, setter).__doc__ or "").strip()
            m = _SETTER.match(doc.splitlines()[0] if doc else "")
            if m is None:
                return f"{name} parameter {k}: {setter} does not take one number or boolean"
            why = _type_error(v, m.group(1))
            if why:
                return f"{name} parameter {k}={raw[k]}: {why} ({setter} takes a {m.group(1)})"
    space, si = _dummy_si()
    try:
        make_planner(name, si, **params)
    except (TypeError, ValueError, RuntimeError, OverflowError) as e:
        return f"{name} rejects its parameters {' '.join(f'{k}={raw[k]}' for k in params)}: {e}"
    return None


def _unknown_params(name: str, params: dict) -> list[str]:
    from ompl import geometric as og

    from ..planning.planners import PYTHON_PLANNERS

    if name in PYTHON_PLANNERS:
        return sorted(set(params) - set(PYTHON_PLANNERS[name].Settings.names()))
    cls = getattr(og, name)
    return sorted(k for k in params if not hasattr(cls, "set" + k[:1].upper() + k[1:]))


def _parse_error(path: Path, e: configparser.Error) -> str:
    """``file:line: what`` for configparser's errors."""
    if isinstance(e, configparser.DuplicateSectionError):
        return f"{path}:{e.lineno}: section [{e.section}] appears twice"
    if isinstance(e, configparser.DuplicateOptionError):
        return f"{path}:{e.lineno}: {e.option!r} appears twice in [{e.section}]"
    if isinstance(e, configparser.MissingSectionHeaderError):
        return f"{path}:{e.lineno}: a config starts with a [section] header, got {e.line.strip()!r}"
    if isinstance(e, configparser.ParsingError) and e.errors:
        n, line = e.errors[0]
        try:
            line = str(ast.literal_eval(line))  # configparser keeps the line's repr
        except (ValueError, SyntaxError):
            pass
        return f"{path}:{n}: cannot parse {str(line).strip()!r} (expected [section] or key = value)"
    return f"{path}: malformed config: {e}"


def load_config(path: str | Path) -> BenchmarkConfig:
    """Parse and check a benchmark config (unknown sections, keys, planners and malformed values are
    errors naming the line)."""
    r = _Reader(Path(path))
    exp_name, scene, suite, max_problems, hand = r.problem()
    values = dict(
        resolution=r.num("problem", "resolution", 0.03, strict=True),
        time_limit=r.num("benchmark", "time_limit", None, strict=True),
        mem_limit=r.num("benchmark", "mem_limit", 4096.0, strict=True),
        run_count=r.num("benchmark", "run_count", None, int, 1), seed=r.num("benchmark", "seed", 1, int),
        dynamic_steps=r.num("benchmark", "dynamic_steps", 200, int, 1),
        verify_every=r.num("benchmark", "verify_every", 10, int, 1))
    planners = r.planners()
    simplify = r.cp["benchmark"].get("simplify", "false").strip().lower()
    if simplify not in ("true", "false"):
        raise r.err("benchmark", "simplify", f"simplify must be true or false, got {simplify!r}")
    return BenchmarkConfig(path=r.path, name=exp_name, scene=scene, planners=planners, suite=suite,
                           max_problems=max_problems, simplify=simplify == "true", hand=hand, **values)


class _Reader:
    """A config file parsed and its sections and keys checked; errors name the file and line."""

    def __init__(self, path: Path):
        from ..resources import read_text

        self.path = path
        self.text = read_text(path, "benchmark config")
        self.cp = cp = configparser.ConfigParser(inline_comment_prefixes=(";", "#"), interpolation=None)
        cp.optionxform = str  # planner names are case-sensitive
        try:
            cp.read_string(self.text, source=str(path))
        except configparser.Error as e:
            raise ValueError(_parse_error(path, e)) from None
        for sec in cp.sections():
            if sec not in _SECTIONS:
                raise self.err(sec, None, f"unknown section [{sec}]; expected [problem], [benchmark], [planner]")
        for sec, keys in _SECTIONS.items():
            if sec not in cp:
                raise ValueError(f"{path}: missing section [{sec}]")
            if keys is not None:
                for k in cp[sec]:
                    if k not in keys:
                        raise self.err(sec, k, f"unknown key {k!r} in [{sec}]; known: {', '.join(sorted(keys))}")

    def err(self, section, key, msg) -> ValueError:
        return ValueError(f"{self.path}:{_line_of(self.text, section, key)}: {msg}")

    def num(self, sec, key, default, kind=float, minimum=0.0, strict=False):
        """``[sec] key`` as ``kind`` (``default`` when absent; None: required), finite and >= (or >) ``minimum``."""
        if key not in self.cp[sec]:
            if default is None:
                raise ValueError(f"{self.path}: [{sec}] needs {key!r}")
            return kind(default)
        raw = self.cp[sec][key]
        try:
            v = kind(raw)
        except ValueError:
            raise self.err(sec, key, f"{key} must be a{'n integer' if kind is int else ' number'}, got {raw!r}") from None
        if not math.isfinite(v):
            raise self.err(sec, key, f"{key} must be a finite number, got {raw!r}")
        if v < minimum or (strict and v <= minimum):
            raise self.err(sec, key, f"{key} must be {'>' if strict else '>='} {minimum}, got {raw!r}")
        return v

    def problem(self) -> tuple:
        """``(name, scene, suite, max_problems, hand)`` of ``[problem]``."""
        from ..planning.scenefile import scene_names

        pr, path, err = self.cp["problem"], self.path, self.err
        if ("scene" in pr) == ("suite" in pr):
            raise ValueError(f"{path}: [problem] needs either 'scene' or 'suite'")
        exp_name = pr.get("name", path.stem)
        if not slug(exp_name):
            raise err("problem", "name", f"name must contain letters or digits, got {exp_name!r}")
        scene, suite, max_problems = pr.get("scene"), pr.get("suite"), None
        if suite is not None:
            from ..suite import suite_path

            try:
                suite_path(suite, path.parent)
            except ValueError as e:
                raise err("problem", "suite", str(e)) from None
            if "problems" in pr:
                max_problems = self.num("problem", "problems", None, int, 1)
        elif "problems" in pr:
            raise err("problem", "problems", "'problems' is for a suite")
        elif scene.endswith(".toml"):
            if not (path.parent / scene).is_file():
                raise err("problem", "scene", f"scene file {path.parent / scene} does not exist")
        elif scene not in scene_names():
            raise err("problem", "scene", f"unknown scene {scene!r}; shipped scenes: {', '.join(scene_names())} "
                                          f"(or a .toml file relative to the config)")
        hand = pr.get("hand")
        if hand is not None:
            from ..resources import find_hand_file

            if suite is not None:  # a suite's exact baselines were timed on its own hand
                raise err("problem", "hand", "'hand' is for a scene; generate a suite for another hand "
                                             "(ompl-handnet suite generate FAMILY --hand HAND)")
            try:
                find_hand_file(hand)
            except ValueError as e:
                raise err("problem", "hand", str(e)) from None
        return exp_name, scene, suite, max_problems, hand

    def planners(self) -> list[PlannerEntry]:
        """The ``[planner]`` lines, each checked (name, ``key=value`` parameters, checker)."""
        from ..planning.api import CHECKERS
        from ..planning.planners import planner_names

        err, known, out = self.err, planner_names(), []
        for label, raw in self.cp["planner"].items():
            name = label.split(".", 1)[0]
            if name not in known:
                raise err("planner", label, f"unknown planner {name!r}; known: {', '.join(known)}")
            params, written, checker = {}, {}, "learned"
            for tok in raw.split():
                if "=" not in tok or not tok.split("=", 1)[0]:
                    raise err("planner", label, f"planner parameters are key=value pairs, got {tok!r}")
                k, v = tok.split("=", 1)
                if k in written or (k == "checker" and "checker" in written):
                    raise err("planner", label, f"parameter {k!r} is given twice")
                written[k] = v
                if k == "checker":
                    if v not in CHECKERS:
                        raise err("planner", label, f"checker must be one of {', '.join(CHECKERS)}, got {v!r}")
                    checker = v
                else:
                    params[k] = _value(v)
            bad = _unknown_params(name, params)
            if bad:
                raise err("planner", label, f"{name} has no parameters {bad}")
            why = _bad_params(name, params, written)
            if why:
                raise err("planner", label, why)
            out.append(PlannerEntry(label, name, params, checker))
        if not out:
            raise err("planner", None, "[planner] lists no planners")
        return out
