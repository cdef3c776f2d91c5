"""Generating a problem suite: candidates drawn by a family, kept only if they are real planning
problems with an exact baseline.

A candidate is kept when, on the exact geometry (:class:`~ompl_handnet.groundtruth.GroundTruth`):

1. start and goal are collision-free with the margin ``d_safe`` (a moving scene: at every step of
   its horizon);
2. the straight segment between them is not (a moving scene: at one of five instants of the
   horizon), checked every 0.01 rad;
3. OMPL's RRTConnect (default range) with the exact checker (:class:`ExactValidityChecker` and the
   batched motion validator at 0.03 rad) finds a path within ``baseline_limit`` seconds (a moving
   scene: its obstacles at step 0), and that path verifies on the exact geometry.

Its wall time is stored with the problem as the exact baseline (``[suite] exact_baseline_s``): what a
user without the learned model would wait. Problem ``k`` of a suite with seed ``s`` draws its
candidates from ``numpy.random.default_rng([s, k, attempt])``; every problem is one task and one
file (``problem_0000.toml``, written atomically), so an interrupted generation resumes where it
stopped. ``index.json`` lists the problems.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from ..planning.problem import Problem
from .families import FAMILIES

__all__ = ["generate_suite", "check_candidate", "exact_baseline", "load_index", "suite_path", "shipped_suites", "INDEX"]

log = logging.getLogger("ompl_handnet")

INDEX = "index.json"


def _groundtruth(hand: str):
    from ..executor import worker_cache
    from ..groundtruth import GroundTruth

    return worker_cache(("groundtruth", hand), lambda: GroundTruth(hand, workers=0, progress=False))


def check_candidate(p: Problem, gt) -> str | None:
    """Why ``p`` is not a planning problem (rules 1 and 2 of the module docstring), or None: the scene
    loader's own check (:func:`~ompl_handnet.planning.scenefile.problem_issue`)."""
    from ..planning.scenefile import problem_issue

    return problem_issue(p, gt)


def exact_baseline(p: Problem, gt, time_limit: float = 60.0) -> float | None:
    """Wall time (s) of OMPL's RRTConnect with the exact checker on ``p`` (rule 3), None if it failed."""
    from ompl import geometric as og

    from .. import interrupts
    from ..planning.api import make_setup
    from ..planning.verify import verify_path

    ss, space, _ = make_setup(gt.hand, p.start, p.goal, p.scene_at(0), p.d_safe, p.joints, checker="exact",
                              groundtruth=gt)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    t = time.perf_counter()
    interrupts.solve(ss, time_limit)
    elapsed = time.perf_counter() - t
    if not ss.haveExactSolutionPath():
        return None
    path = og.PathGeometric(ss.getSolutionPath())
    return elapsed if verify_path(path, gt, p.scene_at(0), space=space, margin=0.0).valid else None


def _make_problem(family: str, seed: int, k: int, hand: str, baseline_limit: float, max_attempts: int) -> dict:
    """Task: problem ``k`` of a suite (its file is written by the caller) -> a record."""
    from ompl import util as ou

    from ..planning.api import seed_ompl

    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    gt = _groundtruth(hand)
    fam = FAMILIES[family]
    reasons: dict[str, int] = {}
    for attempt in range(max_attempts):
        rng = np.random.default_rng([seed, k, attempt])
        p = fam.draw(rng, gt.hand)
        why = check_candidate(p, gt)
        if why is None:
            # OMPL's generators seeded per candidate: the same problems wherever they are made (timing aside)
            seed_ompl(int(np.random.default_rng([seed, k, attempt, 1]).integers(2**31 - 1)))
            t = exact_baseline(p, gt, baseline_limit)
            if t is not None:
                p.name = f"{family}_s{seed}_{k:04d}"
                p.description = f"{fam.description} (family {family}, seed {seed}, problem {k}, attempt {attempt})"
                p.extra["suite"] = {"family": family, "seed": seed, "index": k, "exact_baseline_s": float(t),
                                    "exact_baseline_planner": "RRTConnect"}
                return {"problem": p, "attempts": attempt + 1, "rejected": reasons}
            why = f"exact RRTConnect failed in {baseline_limit:g} s"
        key = why.split(" (")[0].split(" at step")[0]
        reasons[key] = reasons.get(key, 0) + 1
    raise RuntimeError(f"{family} problem {k} (seed {seed}): no candidate in {max_attempts} attempts ({reasons})")


def _problem_file(out: Path, k: int) -> Path:
    return out / f"problem_{k:04d}.toml"


def generate_suite(family: str, n: int, seed: int, out: str | Path, hand: str = "allegro_left", workers: int | None = None,
                   baseline_limit: float = 60.0, max_attempts: int = 2000, progress: bool = True,
                   executor=None) -> Path:
    """Generate (or finish generating) ``n`` problems of ``family`` into the folder ``out``; returns
    the index file. Problems already in ``out`` (same family and seed) are kept."""
    from ..executor import make_executor
    from ..planning.scenefile import load_scene, save_scene
    from ..validation import as_count, as_number, as_seed

    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    n, seed = as_count(n, "n", minimum=1), as_seed(seed)
    baseline_limit = as_number(baseline_limit, "baseline_limit", positive=True)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    todo = []
    for k in range(n):
        f = _problem_file(out, k)
        if f.exists():
            rec = load_scene(f, validate=False).extra.get("suite", {})
            if rec.get("family") != family or rec.get("seed") != seed or rec.get("index") != k:
                raise ValueError(f"{f} belongs to another suite ({rec}); choose another folder")
            continue
        todo.append((family, seed, k, hand, baseline_limit, max_attempts))
    executor = executor or make_executor("local", workers)
    for _, rec in executor.map_unordered(_make_problem, todo, desc=f"suite {family} seed {seed}", progress=progress):
        p = rec["problem"]
        save_scene(p, _problem_file(out, p.extra["suite"]["index"]), hand=hand)
    return write_index(out, family, seed, n)


def write_index(out: Path, family: str, seed: int, n: int) -> Path:
    """``index.json`` of the suite folder ``out``, from its problem files."""
    from ..planning.scenefile import load_scene

    problems = []
    for k in range(n):
        p = load_scene(_problem_file(out, k), validate=False)
        rec = p.extra["suite"]
        problems.append({"file": _problem_file(out, k).name, "name": p.name, "dim": len(p.joints or p.start),
                         "moving": p.motion is not None, "obstacle_points": len(p.scene),
                         "exact_baseline_s": rec["exact_baseline_s"]})
    index = {"family": family, "seed": seed, "n": n, "hand": p.extra["hand"],
             "baseline": "OMPL RRTConnect (default range), exact checker, motion validator at 0.03 rad",
             "median_exact_baseline_s": float(np.median([q["exact_baseline_s"] for q in problems])),
             "problems": problems}
    f = out / INDEX
    tmp = out / f".{INDEX}.tmp"
    tmp.write_text(json.dumps(index, indent=1) + "\n")
    tmp.replace(f)
    return f


def shipped_suites() -> list[str]:
    """The suites shipped with the package, as ``family/split`` (``fist16/train``, ``fist16/test``, ...)."""
    root = Path(__file__).resolve().parent.parent / "suites"
    return sorted(f"{p.parent.parent.name}/{p.parent.name}" for p in root.glob(f"*/*/{INDEX}"))


def suite_path(name_or_folder: str | Path, base: str | Path | None = None) -> Path:
    """A suite folder: ``name_or_folder`` relative to ``base`` (or as given) if it holds an index,
    else a shipped suite ``family/split``. ``ValueError`` naming the shipped ones otherwise."""
    p = Path(name_or_folder)
    for cand in ([Path(base) / p] if base is not None and not p.is_absolute() else []) + [p]:
        if (cand / INDEX).is_file():
            return cand
    shipped = Path(__file__).resolve().parent.parent / "suites" / p
    if (shipped / INDEX).is_file():
        return shipped
    raise ValueError(f"no suite {str(name_or_folder)!r} (a folder with {INDEX}, or a shipped suite: "
                     f"{', '.join(shipped_suites()) or 'none'})")


def load_index(folder: str | Path) -> dict:
    """A suite folder's index (with absolute ``path`` per problem); ``ValueError`` naming the folder."""
    from ..resources import read_text

    folder = Path(folder)
    f = folder / INDEX
    try:
        index = json.loads(read_text(f, "suite index"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{f}: not valid JSON ({e})") from None
    for p in index.get("problems", []):
        p["path"] = folder / p["file"]
    return index
