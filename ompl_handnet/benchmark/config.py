"""Benchmark configs in the OMPL benchmark config style (INI), extended with the keys our scenes need.

::

    [problem]
    name = 16d_static            ; experiment name in the database
    scene = 16d_static           ; a shipped scene name, or a scene file (relative to this config)
    resolution = 0.03            ; rad between the states checked on an edge (optional)

    [benchmark]
    time_limit = 5.0             ; s per run
    mem_limit = 4096             ; MB
    run_count = 20
    seed = 1                     ; run k of our planners uses seed + k; OMPL's sampler gets seed + 1 once
    dynamic_steps = 200          ; dynamic scenes only: replanning steps per run (default 200)
    verify_every = 10            ; dynamic: exact check of the current path every N steps (default 10)

    [planner]
    DSRRTstar =                  ; a planner name; its parameters as key=value pairs
    DynamicPRMstar = n_samples=200
    RRTConnect = range=0.5
    RRTConnect.exact = range=0.5 checker=exact   ; NAME.LABEL: another entry; checker=exact uses the
                                                 ; exact ground truth (its own experiment)

Errors name the file and line and nothing is run.
"""
from __future__ import annotations

import ast
import configparser
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BenchmarkConfig", "PlannerEntry", "load_config", "slug"]

_SECTIONS = {"problem": {"name", "scene", "resolution"},
             "benchmark": {"time_limit", "mem_limit", "run_count", "seed", "dynamic_steps", "verify_every"},
             "planner": None}
_CHECKERS = ("learned", "exact")


@dataclass
class PlannerEntry:
    """One ``[planner]`` line: ``label`` (unique, as in the database), ``planner`` (registry name),
    ``params`` (keyword arguments or OMPL setter names), ``checker`` (learned | exact)."""

    label: str
    planner: str
    params: dict = field(default_factory=dict)
    checker: str = "learned"


@dataclass
class BenchmarkConfig:
    path: Path
    name: str
    scene: str
    resolution: float
    time_limit: float
    mem_limit: float
    run_count: int
    seed: int
    dynamic_steps: int
    verify_every: int
    planners: list[PlannerEntry]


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
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _unknown_params(name: str, params: dict) -> list[str]:
    from ompl import geometric as og

    from ..planning.planners import PYTHON_PLANNERS

    if name in PYTHON_PLANNERS:
        return sorted(set(params) - set(PYTHON_PLANNERS[name].defaults))
    cls = getattr(og, name)
    return sorted(k for k in params if not hasattr(cls, "set" + k[:1].upper() + k[1:]))


def load_config(path: str | Path) -> BenchmarkConfig:
    """Parse and check a benchmark config (unknown sections, keys, planners and malformed values are
    errors naming the line)."""
    from ..planning.planners import planner_names

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read benchmark config {path}: {e}") from None
    cp = configparser.ConfigParser(inline_comment_prefixes=(";", "#"), interpolation=None)
    cp.optionxform = str  # planner names are case-sensitive
    try:
        cp.read_string(text, source=str(path))
    except configparser.Error as e:
        raise ValueError(f"{path}: malformed config: {e}") from None

    def err(section, key, msg):
        return ValueError(f"{path}:{_line_of(text, section, key)}: {msg}")

    for sec in cp.sections():
        if sec not in _SECTIONS:
            raise err(sec, None, f"unknown section [{sec}]; expected [problem], [benchmark], [planner]")
    for sec, keys in _SECTIONS.items():
        if sec not in cp:
            raise ValueError(f"{path}: missing section [{sec}]")
        if keys is not None:
            for k in cp[sec]:
                if k not in keys:
                    raise err(sec, k, f"unknown key {k!r} in [{sec}]; known: {', '.join(sorted(keys))}")

    def num(sec, key, default, kind=float, minimum=0.0):
        if key not in cp[sec]:
            if default is None:
                raise ValueError(f"{path}: [{sec}] needs {key!r}")
            return kind(default)
        raw = cp[sec][key]
        try:
            v = kind(raw)
        except ValueError:
            raise err(sec, key, f"{key} must be a{'n integer' if kind is int else ' number'}, got {raw!r}") from None
        if v < minimum or v != v:
            raise err(sec, key, f"{key} must be >= {minimum}, got {raw!r}")
        return v

    pr = cp["problem"]
    if "scene" not in pr:
        raise ValueError(f"{path}: [problem] needs 'scene'")
    planners: list[PlannerEntry] = []
    known = planner_names()
    for label, raw in cp["planner"].items():
        name = label.split(".", 1)[0]
        if name not in known:
            raise err("planner", label, f"unknown planner {name!r}; known: {', '.join(known)}")
        params, checker = {}, "learned"
        for tok in raw.split():
            if "=" not in tok:
                raise err("planner", label, f"planner parameters are key=value pairs, got {tok!r}")
            k, v = tok.split("=", 1)
            if k == "checker":
                if v not in _CHECKERS:
                    raise err("planner", label, f"checker must be one of {', '.join(_CHECKERS)}, got {v!r}")
                checker = v
            else:
                params[k] = _value(v)
        bad = _unknown_params(name, params)
        if bad:
            raise err("planner", label, f"{name} has no parameters {bad}")
        planners.append(PlannerEntry(label, name, params, checker))
    if not planners:
        raise err("planner", None, "[planner] lists no planners")
    return BenchmarkConfig(
        path=path, name=pr.get("name", path.stem), scene=pr["scene"],
        resolution=num("problem", "resolution", 0.03), time_limit=num("benchmark", "time_limit", None),
        mem_limit=num("benchmark", "mem_limit", 4096.0), run_count=num("benchmark", "run_count", None, int, 1),
        seed=num("benchmark", "seed", 1, int), dynamic_steps=num("benchmark", "dynamic_steps", 200, int, 1),
        verify_every=num("benchmark", "verify_every", 10, int, 1), planners=planners)
