"""Planner settings: one frozen dataclass per planner, the single source of its parameters.

A settings class declares each parameter once, as OMPL's planners declare theirs in ``params()``:
its default, its range and a one-line description. From it come the planner's keyword arguments
(``DSRRTstar(si, alpha2=0.4)``), their checks, the benchmark configs' parameter checks and the
``plannerConfigs`` the benchmark databases record (OMPL's Python bindings cannot declare
``params()`` from Python: :meth:`PlannerSettings.describe` is its faithful mirror).

A planner holds its settings in :attr:`~ompl_handnet.planning.planners.base.HandPlanner.settings`;
a parameter also reads and writes as the planner's attribute (``planner.seed = 3`` is
``planner.settings = planner.settings.replace(seed=3)``, checked).
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

__all__ = ["PlannerSettings", "OnlineSettings", "param", "TIGHTEN_HELP"]

TIGHTEN_HELP = ("a static solve's exact path is tightened on the learned distance before it is published "
                "(planning.tighten: an elastic band on the d_safe + 2 mm level set, checked as the planner's edges; "
                "kept only if valid and shorter; its time is the solve's)")


def param(default, doc: str, *, low: float | None = None, high: float | None = None, open_low: bool = False):
    """A parameter: ``default``, a one-line ``doc`` (units in it), and its range ``[low, high]``
    (``open_low``: ``low`` excluded). The default's type is the parameter's type (an int is accepted
    where a float is expected); ``None`` means "an RNG seed, or None"."""
    return field(default=default, metadata={"doc": doc, "low": low, "high": high, "open_low": open_low})


@dataclass(frozen=True, kw_only=True)
class PlannerSettings:
    """Base of every planner's settings (frozen; keyword-only)."""

    seed: int | None = param(None, "RNG seed (None: random)", low=0)
    tighten: bool = param(False, TIGHTEN_HELP)

    # ------------------------------------------------------------------ construction
    @classmethod
    @functools.cache  # per class: planners look names up on every attribute they set
    def names(cls) -> tuple[str, ...]:
        """The parameters' names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """``{name: default}``."""
        return {f.name: f.default for f in dataclasses.fields(cls)}

    @classmethod
    def from_params(cls, params: Mapping[str, Any], planner: str | None = None):
        """Settings from keyword parameters (the others at their defaults), each checked and converted
        to its default's type. ``planner`` names the planner in errors (default: the class's name
        without ``Settings``).

        Raises ``ValueError`` naming the planner and parameter: unknown names, a value of another
        type, NaN or inf, a value outside the parameter's range.
        """
        who = planner or cls.__name__.removesuffix("Settings")
        unknown = set(params) - set(cls.names())
        if unknown:
            raise ValueError(f"{who} has no parameters {sorted(unknown)}; it has {sorted(cls.names())}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        return cls(**{k: _checked(fields[k], v, f"{who} parameter {k!r}") for k, v in params.items()})

    def replace(self, **changes):
        """A copy with ``changes`` (checked like :meth:`from_params`)."""
        return type(self).from_params({**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, Any]:
        """``{name: value}`` (a shallow copy)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str]]:
        """``(name, default, range, doc)`` per parameter: OMPL's ``params()``, as text."""
        out = []
        for f in dataclasses.fields(cls):
            m = f.metadata
            lo, hi = m.get("low"), m.get("high")
            rng = ("(" if m.get("open_low") else "[") + ("-inf" if lo is None else f"{lo:g}") + ", " + \
                  ("inf" if hi is None else f"{hi:g}") + "]"
            if isinstance(f.default, bool):
                rng = "true | false"
            elif not (isinstance(f.default, (int, float)) or f.default is None):
                rng = ""
            out.append((f.name, f.default, rng, m["doc"]))
        return out


@dataclass(frozen=True, kw_only=True)
class OnlineSettings(PlannerSettings):
    """Parameters of the online loop (``update`` / ``step``) both paper planners share."""

    lipschitz: float = param(1.5, "edge-clearance bound per metre of obstacle motion (the learned model's slack)",
                             low=0.0)
    eager_rows: int = param(50_000, "network rows (states x (1 + 5 points)) up to which edges that may have become "
                            "invalid are re-checked at once after a scene change, else lazily", low=0)
    safety_filter: bool = param(True, "every online command goes through the barrier filter (SafetyFilter)")
    barrier_rate: float = param(50.0, "the filter's rate (1/s): a distance x above d_safe closes at most at rate * x",
                                low=0.0, open_low=True)
    online_speed: float = param(6.0, "rad/s, how fast step() moves the robot along its path (DSRRTstar: along the tree "
                                "and, as the DS speed cap, along the DS: the same curve, the cap scales the flow, not "
                                "its path; chosen on the dynamic16 train split, docs/planners.md)", low=0.0,
                                open_low=True)


def _checked(f: dataclasses.Field, v, what: str):
    """``v`` converted to the type of ``f``'s default and checked against its range."""
    from ...validation import as_count, as_number, as_seed

    d, m = f.default, f.metadata
    if d is None:  # a seed
        return as_seed(v, what)
    if isinstance(d, bool):
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{what} must be true or false, got {v!r}")
        return bool(v)
    if isinstance(d, int):
        out = as_count(v, what, minimum=int(m["low"]) if m.get("low") is not None else 0)
    elif isinstance(d, float):
        out = as_number(v, what)
    elif isinstance(d, str):
        if not isinstance(v, str):
            raise ValueError(f"{what} must be a string, got {v!r}")
        return v
    else:
        raise ValueError(f"{what}: cannot check a value against a default of type {type(d).__name__}")
    lo, hi = m.get("low"), m.get("high")
    if lo is not None and (out <= lo if m.get("open_low") else out < lo):
        raise ValueError(f"{what} must be {'>' if m.get('open_low') else '>='} {lo:g}, got {out}")
    if hi is not None and out > hi:
        raise ValueError(f"{what} must be <= {hi:g}, got {out}")
    return out
