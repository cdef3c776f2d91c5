"""OMPL benchmark logs in parts: one experiment's runs, benchmarked in several tasks, merged into
the one log that a single ``ompl.tools.Benchmark`` of all its planners and runs would write.

A sweep runs each (problem, checker, planner, block of runs) as a task, on any machine; every task
writes an ordinary OMPL log of its planner and runs. :func:`merge_logs` joins the parts of one
experiment: the header of the first part (the total data-collection time summed, the run count per
planner and the setup text listing every planner), then each planner once, in the order of the
parts, with the runs of all its parts in order. Run properties are the union over the parts (a
column only some runs have, e.g. ``exact_collision_free``, is empty elsewhere, as OMPL writes it).
``ompl_benchmark_statistics`` reads the merged log like any other.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["merge_logs", "parse_log"]

_PLANNERS = re.compile(r"^(\d+) planners$")
_COUNT = re.compile(r"^(\d+) ")
_SPECS = "Properties of benchmarked planners:"


@dataclass
class _Planner:
    name: str
    common: list[str]
    properties: list[str]  # "name TYPE"
    runs: list[dict]
    progress_properties: list[str] = field(default_factory=list)
    progress_runs: list[str] = field(default_factory=list)


@dataclass
class _Log:
    header: list[str]  # up to the "N planners" line, without it
    planners: list[_Planner]


def _read_count(lines: list[str], i: int, what: str) -> int:
    m = _COUNT.match(lines[i]) if i < len(lines) else None
    if m is None:
        raise ValueError(f"not an OMPL benchmark log: expected '{what}' at line {i + 1}")
    return int(m.group(1))


def parse_log(text: str) -> _Log:
    """The header and the planners of one OMPL benchmark log."""
    lines = text.split("\n")
    try:
        k = next(i for i, ln in enumerate(lines) if _PLANNERS.match(ln))
    except StopIteration:
        raise ValueError("not an OMPL benchmark log: no 'N planners' line") from None
    header, i, planners = lines[:k], k + 1, []
    for _ in range(int(_PLANNERS.match(lines[k]).group(1))):
        name = lines[i]
        n = _read_count(lines, i + 1, "common properties")
        common = lines[i + 2:i + 2 + n]
        i += 2 + n
        n = _read_count(lines, i, "properties for each run")
        props = lines[i + 1:i + 1 + n]
        i += 1 + n
        r = _read_count(lines, i, "runs")
        runs = []
        for ln in lines[i + 1:i + 1 + r]:
            values = ln.split("; ")[:-1]
            if len(values) != len(props):
                raise ValueError(f"OMPL log: a run of {name} has {len(values)} values for {len(props)} properties")
            runs.append(dict(zip(props, values)))
        i += 1 + r
        p = _Planner(name, common, props, runs)
        if lines[i].endswith("progress properties for each run"):
            n = _read_count(lines, i, "progress properties")
            p.progress_properties = lines[i + 1:i + 1 + n]
            i += 1 + n
            r = _read_count(lines, i, "runs")
            p.progress_runs = lines[i + 1:i + 1 + r]
            i += 1 + r
        if lines[i] != ".":
            raise ValueError(f"OMPL log: planner {name} does not end with '.' (line {i + 1})")
        i += 1
        planners.append(p)
    return _Log(header, planners)


def _setup_block(header: list[str]) -> tuple[int, int]:
    """Line range (start, end) of the setup text inside ``<<<|`` ... ``|>>>``."""
    start = header.index("<<<|") + 1
    return start, header.index("|>>>", start)


def merge_logs(texts: list[str], seed: int | None = None) -> str:
    """One log from the logs of one experiment's parts (see the module docstring); ``seed``, if
    given, is written as the experiment's random seed (the parts were reseeded, each with its own)."""
    if not texts:
        raise ValueError("no logs to merge")
    logs = [parse_log(t) for t in texts]
    merged: dict[str, _Planner] = {}
    specs: list[str] = []
    for lg in logs:
        s, e = _setup_block(lg.header)
        setup = lg.header[s:e]
        cut = setup.index(_SPECS) + 1 if _SPECS in setup else len(setup)
        if any(p.name not in merged for p in lg.planners):  # the planners' "Planner X specs:" sections
            specs.extend(setup[cut:])
        for p in lg.planners:
            if p.name not in merged:
                merged[p.name] = _Planner(p.name, p.common, [], [], p.progress_properties, [])
            m = merged[p.name]
            m.runs.extend(p.runs)
            m.properties = sorted(set(m.properties) | set(p.properties))
            if p.progress_properties != m.progress_properties and p.progress_runs:
                raise ValueError(f"OMPL logs: planner {p.name} has other progress properties in another part")
            m.progress_runs.extend(p.progress_runs)
    head = list(logs[0].header)
    s, e = _setup_block(head)
    setup = head[s:e]
    cut = setup.index(_SPECS) + 1 if _SPECS in setup else len(setup)
    head[s:e] = setup[:cut] + specs
    total = sum(_total_time(lg.header) for lg in logs)
    runs = {len(p.runs) for p in merged.values()}
    for j, ln in enumerate(head):
        if ln.endswith(" seconds spent to collect the data"):
            head[j] = f"{total:g} seconds spent to collect the data"
        elif ln.endswith(" is the random seed") and seed is not None:
            head[j] = f"{int(seed)} is the random seed"
        elif ln.endswith(" runs per planner") and len(runs) == 1:
            head[j] = f"{runs.pop()} runs per planner"
    out = head + [f"{len(merged)} planners"]
    for p in merged.values():
        out += [p.name, f"{len(p.common)} common properties", *p.common,
                f"{len(p.properties)} properties for each run", *p.properties, f"{len(p.runs)} runs"]
        out += ["".join(f"{r.get(k, '')}; " for k in p.properties) for r in p.runs]
        if p.progress_properties:
            out += [f"{len(p.progress_properties)} progress properties for each run", *p.progress_properties,
                    f"{len(p.progress_runs)} runs", *p.progress_runs]
        out.append(".")
    return "\n".join(out) + "\n"


def _total_time(header: list[str]) -> float:
    for ln in header:
        if ln.endswith(" seconds spent to collect the data"):
            return float(ln.split()[0])
    return 0.0
