"""Planners by name, like OMPL's own: ``planner_names()``, ``make_planner(name, si, **params)``.

Our Python planners (DSRRTstar, ...) and OMPL's RRTstar, PRMstar and RRTConnect (unchanged; they
use whatever checker the space information has). Importing :mod:`ompl_handnet.planning` also puts
our planners into ``ompl.geometric`` (``og.DSRRTstar(si)``), so OMPL code and benchmark configs
name them exactly like OMPL's.
"""
from __future__ import annotations

from typing import Callable

from ompl import geometric as og

from .base import HandPlanner, OnlinePlanner, StepResult
from .dsrrtstar import DSRRTstar, DSRRTstarSettings
from .dynprm import DynamicPRMstar, DynamicPRMstarSettings
from .ilqr import ILQR, ILQRSettings
from .rrtstar import PRRTstar, PRRTstarSettings, VariableStepRRTstar, VariableStepRRTstarSettings
from .settings import PlannerSettings

__all__ = ["HandPlanner", "OnlinePlanner", "PlannerSettings", "DSRRTstar", "DSRRTstarSettings", "DynamicPRMstar",
           "DynamicPRMstarSettings", "ILQR", "ILQRSettings", "PRRTstar", "PRRTstarSettings", "VariableStepRRTstar",
           "VariableStepRRTstarSettings", "StepResult", "PLANNERS", "planner_names", "make_planner", "allocator",
           "is_online"]

#: our planners (Python classes)
PYTHON_PLANNERS: dict[str, type] = {"DSRRTstar": DSRRTstar, "DynamicPRMstar": DynamicPRMstar, "PRRTstar": PRRTstar,
                                    "VariableStepRRTstar": VariableStepRRTstar, "ILQR": ILQR}
#: OMPL's, by name
OMPL_PLANNERS = ("RRTstar", "PRMstar", "RRTConnect")
PLANNERS = (*PYTHON_PLANNERS, *OMPL_PLANNERS)

for _name, _cls in PYTHON_PLANNERS.items():
    setattr(og, _name, _cls)


def is_online(name: str) -> bool:
    """Planner ``name`` implements the online protocol (:class:`OnlinePlanner`: ``update``, ``step``)."""
    cls = PYTHON_PLANNERS.get(name)
    return cls is not None and issubclass(cls, OnlinePlanner)


def planner_names() -> list[str]:
    """Names accepted by :func:`make_planner`."""
    return list(PLANNERS)


def make_planner(name: str, si, **params):
    """Build planner ``name`` on space information ``si``; ``params`` are its keyword arguments (ours)
    or OMPL setter names without ``set`` (``range=0.5`` calls ``setRange(0.5)``)."""
    if name in PYTHON_PLANNERS:
        return PYTHON_PLANNERS[name](si, **params)
    if name in OMPL_PLANNERS:
        p = getattr(og, name)(si)
        for k, v in params.items():
            setter = "set" + k[0].upper() + k[1:]
            if not hasattr(p, setter):
                raise ValueError(f"OMPL's {name} has no parameter {k!r} (no {setter})")
            getattr(p, setter)(v)
        return p
    raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}")


def allocator(name: str, **params) -> Callable:
    """A planner allocator (``si -> planner``) for ``SimpleSetup.setPlannerAllocator`` and
    ``Benchmark.addPlannerAllocator``."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}")
    return lambda si: make_planner(name, si, **params)
