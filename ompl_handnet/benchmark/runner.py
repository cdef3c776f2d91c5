"""Run a benchmark config through ``ompl.tools.Benchmark`` into OMPL's log and SQLite database.

Per config: one OMPL experiment per checker (the learned model; the exact ground truth for entries
with ``checker=exact``), every planner named in ``[planner]``, ``run_count`` runs each. After every run
the solution path is verified on the exact ground truth (the continuous path certified, see
:func:`~ompl_handnet.planning.verify.verify_path`) and extra columns are added to
the run: ``exact_collision_free``, ``min_exact_clearance`` (m), ``verified_success`` (an exact solution
that verifies, returned within the time limit: ``overran_limit`` marks our planners' solves that
returned more than 5 % late), ``model_queries`` (states the checker evaluated) and the planner's own counters
(``planner_nodes``, ``planner_iterations``, ...). Our planners' settings go into ``plannerConfigs``.
OMPL's ``ompl_benchmark_statistics`` turns the logs into the database. Dynamic scenes add the
replanning harness (:mod:`~ompl_handnet.benchmark.dynamic`), stored in the same database.

Everything is written into a temporary folder and moved into ``out`` at the end: an interrupted or
failed benchmark leaves nothing half-written. Ctrl-C ends the current run within about 0.2 s (the
run's termination condition is made true, :mod:`ompl_handnet.interrupts`); ``KeyboardInterrupt`` is
then raised out of ``run_benchmark``, after the temporary folder is removed and the ground truth's
worker processes are shut down; earlier results in ``out`` are untouched.
"""
from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import interrupts
from .config import BenchmarkConfig, PlannerEntry, load_config, slug

__all__ = ["run_benchmark"]

log = logging.getLogger("ompl_handnet")


def _make(entry: PlannerEntry, si, seed: int):
    from ..planning.planners import PYTHON_PLANNERS, make_planner

    params = dict(entry.params)
    if entry.planner in PYTHON_PLANNERS:
        params.setdefault("seed", seed)
    p = make_planner(entry.planner, si, **params)
    p.setName(entry.label)
    return p


def _column(key: str, value) -> tuple[str, str] | None:
    if isinstance(value, (bool, np.bool_)):
        return f"{key} BOOLEAN", str(int(value))
    if isinstance(value, (int, np.integer)):
        return f"{key} INTEGER", str(int(value))
    if isinstance(value, (float, np.floating)) and np.isfinite(value):
        return f"{key} REAL", repr(float(value))
    return None


def _statistics(logs: list[Path], db: Path) -> None:
    """OMPL's own ompl_benchmark_statistics: logs -> SQLite."""
    code = ("import sys\nfrom ompl.ompl_benchmark_statistics import main\n"
            "sys.argv[0] = 'ompl_benchmark_statistics'\nsys.exit(main())")
    r = subprocess.run([sys.executable, "-c", code, *map(str, logs), "-d", str(db)], capture_output=True, text=True)
    if r.returncode != 0 or not db.exists():
        raise RuntimeError(f"ompl_benchmark_statistics failed: {r.stdout}{r.stderr}")


def _check_overrides(cfg: BenchmarkConfig, runs, time_limit, steps) -> tuple[int, float]:
    """``(runs, time limit)``: the overrides (None: the config's), checked."""
    runs = cfg.run_count if runs is None else runs
    if isinstance(runs, (bool, np.bool_)) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    limit = cfg.time_limit if time_limit is None else time_limit
    if isinstance(limit, (bool, np.bool_)) or not isinstance(limit, (int, float, np.integer, np.floating)) \
            or not np.isfinite(limit) or limit <= 0:
        raise ValueError(f"the time limit must be a finite number of seconds > 0, got {limit!r}")
    if steps is not None and (isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer)) or steps < 1):
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    return int(runs), float(limit)


def _crashes(summary: dict) -> list[str]:
    """The planners (``experiment/label``) whose runs all crashed, or that crashed and never succeeded."""
    return [k for k, v in summary.items()
            if v.get("crashed", 0) and (v["crashed"] == v["runs"] or v["success"] == 0)]


def _problem_sources(cfg: BenchmarkConfig) -> list:
    """The scene files (or shipped scene names) a config runs: its scene, or its suite's problems."""
    if cfg.suite is None:
        return [cfg.path.parent / cfg.scene if cfg.scene.endswith(".toml") else cfg.scene]
    from ..suite import load_index, suite_path

    index = load_index(suite_path(cfg.suite, cfg.path.parent))
    files = [p["path"] for p in index["problems"]]
    return files[: cfg.max_problems] if cfg.max_problems else files


def _experiment_name(cfg: BenchmarkConfig, problem, checker: str) -> str:
    """One experiment per problem and checker; no spaces (OMPL's log keeps the last word)."""
    base = cfg.name if cfg.suite is None else problem.name
    return base if checker == "learned" else f"{base}_{checker.replace(':', '_')}_checker"


def run_benchmark(config: str | Path | BenchmarkConfig, runs: int | None = None, time_limit: float | None = None,
                  out: str | Path | None = None, steps: int | None = None, quiet: bool = False,
                  problems: int | None = None) -> dict:
    """Run ``config``; return the paths written (``db``, ``logs``) and a per-planner summary.

    ``runs``, ``time_limit``, ``steps`` (dynamic replanning steps) and ``problems`` (a suite's first N)
    override the config (None: the config's; a run, step or problem count < 1, or a time limit that
    is not a finite number > 0, is a ``ValueError``). ``out`` defaults to ``benchmarks/results``
    beside the config's folder.

    A config with a scene gives one experiment per checker (named after the config); a config with
    a suite gives one per problem and checker (named after the problem), all in one database, with
    the problem's family and exact baseline as experiment parameters.

    The summary has, per ``experiment/label``: ``success`` (verified), ``runs``, ``crashed`` (runs with
    status CRASH) and ``log``. ``crashed`` in the result lists the planners that crashed in every run,
    or crashed and never succeeded: the benchmark of those planners says nothing (the CLI fails).
    """
    from ..groundtruth import GroundTruth
    from ..hand import Hand
    from ..learn.model import DistanceModel
    from ..planning.api import _seed_ompl
    from ..planning.scenefile import load_scene
    from ompl import util as ou
    from tqdm import tqdm

    cfg = config if isinstance(config, BenchmarkConfig) else load_config(config)
    runs, limit = _check_overrides(cfg, runs, time_limit, steps)
    if problems is not None:
        from dataclasses import replace

        from ..validation import as_count

        if cfg.suite is None:
            raise ValueError(f"{cfg.path} names a scene, not a suite: 'problems' is for a suite")
        cfg = replace(cfg, max_problems=as_count(problems, "problems", minimum=1))
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"output folder {out} exists and is not a folder")
    sources = _problem_sources(cfg)
    hand = Hand.load(load_scene(sources[0], validate=False).extra.get("hand", "allegro_left"))
    gt = GroundTruth(hand, progress=False)
    problems = [load_scene(s, validate=True, groundtruth=gt) for s in sources]
    if any(p.extra.get("hand", hand.name) != hand.name for p in problems):
        raise ValueError(f"the problems of {cfg.path} are for several hands: one benchmark is for one hand")
    model = DistanceModel.load(hand.name)
    out = Path(out) if out is not None else cfg.path.parent.parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    _seed_ompl(cfg.seed, ou)
    groups: dict[str, list[PlannerEntry]] = {}
    for e in cfg.planners:
        groups.setdefault(e.checker, []).append(e)
    bar = tqdm(total=runs * len(cfg.planners) * len(problems), desc=f"benchmark {cfg.name}", unit="run", disable=quiet)
    t_start = time.perf_counter()
    summary: dict = {}
    ctx = dict(cfg=cfg, hand=hand, model=model, gt=gt, runs=runs, limit=limit, bar=bar)
    # on Ctrl-C (raised in Python, see ompl_handnet.interrupts) both exit: workers killed, folder removed
    with tempfile.TemporaryDirectory(dir=out, prefix=".partial-") as tmp, gt:
        tmp = Path(tmp)
        logs = []
        for problem in problems:
            for checker, entries in groups.items():
                exp_name = _experiment_name(cfg, problem, checker)
                lp = tmp / f"{slug(exp_name)}.log"
                summary.update(_run_experiment(problem, exp_name, checker, entries, lp, out, **ctx))
                logs.append(lp)
        db = tmp / f"{slug(cfg.name)}.db"
        _statistics(logs, db)
        for problem in problems:
            if problem.motion is not None:
                from .dynamic import replanning_benchmark

                online = [e for e in cfg.planners if e.checker == "learned" and e.planner in ("DSRRTstar", "DynamicPRMstar")]
                replanning_benchmark(db, cfg, problem, hand, model, gt, online, runs, limit,
                                     int(steps or cfg.dynamic_steps), quiet=quiet,
                                     experiment=_experiment_name(cfg, problem, "learned"))
        bar.close()
        dest_db = out / db.name
        shutil.move(str(db), dest_db)
        log_dir = out if cfg.suite is None else out / f"{slug(cfg.name)}_logs"  # a suite: one log per experiment
        if log_dir != out:
            shutil.rmtree(log_dir, ignore_errors=True)
            log_dir.mkdir()
        dest_logs = [log_dir / f.name for f in logs]
        for f, dest in zip(logs, dest_logs):
            shutil.move(str(f), dest)
    for v in summary.values():
        v["log"] = log_dir / v["log"].name
    return {"db": dest_db, "logs": dest_logs, "summary": summary, "crashed": _crashes(summary),
            "wall_s": time.perf_counter() - t_start}


def _run_experiment(problem, exp_name: str, checker: str, entries: list[PlannerEntry], log_path: Path, out: Path, *,
                    cfg: BenchmarkConfig, hand, model, gt, runs: int, limit: float, bar) -> dict:
    """One ``ompl.tools.Benchmark`` experiment (a problem, a checker, its planners) -> ``log_path``;
    returns its summary entries."""
    from ompl import base as ob
    from ompl import tools as ot

    from ..planning.api import make_setup
    from ..planning.planners import PYTHON_PLANNERS

    ss, space, chk = make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe, problem.joints,
                                model, cfg.resolution, checker, gt)
    b = ot.Benchmark(ss, exp_name)
    b.addExperimentParameter("scene", "VARCHAR(64)", problem.name)
    b.addExperimentParameter("checker", "VARCHAR(16)", checker)
    b.addExperimentParameter("dimension", "INTEGER", str(space.dim))
    b.addExperimentParameter("d_safe", "REAL", repr(problem.d_safe))
    b.addExperimentParameter("resolution", "REAL", repr(cfg.resolution))
    rec = problem.extra.get("suite")
    if rec is not None:
        b.addExperimentParameter("family", "VARCHAR(32)", rec["family"])
        b.addExperimentParameter("exact_baseline_s", "REAL", repr(float(rec["exact_baseline_s"])))
    extra: dict[str, list[dict]] = {e.label: [] for e in entries}
    counter = {e.label: 0 for e in entries}
    state = {}

    def pre(planner):
        interrupts.check()  # Ctrl-C during the last run: out of benchmark() (no C++ thread here)
        k = counter[planner.getName()]
        if hasattr(planner, "params_dict"):
            planner.seed = cfg.seed + k  # run k of our planners: seed + k
        state["checks"] = chk.state_checks

    def post(planner, run):
        interrupts.check()
        name = planner.getName()
        counter[name] += 1
        extra[name].append(_verified_row(planner, problem, gt, space, chk.state_checks - state.get("checks", 0), limit))
        bar.update(1)

    b.setPreRunEvent(pre)
    b.setPostRunEvent(post)
    for e in entries:
        b.addPlannerAllocator(lambda si, e=e: _make(e, si, cfg.seed))
    with interrupts.solving(benchmark_max_mem_mb=cfg.mem_limit):  # Ctrl-C ends the run at once
        b.benchmark(ot.Request(limit, cfg.mem_limit, runs, 0.5, False, False, cfg.simplify))
    data = b.getRecordedExperimentData()
    planners = list(data.planners)
    summary = {}
    for p, e in zip(planners, entries):
        rows = extra[e.label]
        recorded = list(p.runs)
        # read before `p.runs = recorded`: the assignment moves the C++ maps out of these objects
        crash = str(ob.PlannerStatus.CRASH.value)
        crashed = sum(1 for rp in recorded if str(rp.to_dict().get("status ENUM", "")).strip() == crash)
        for rp, row in zip(recorded, rows):
            for k, v in row.items():
                col = _column(k, v)
                if col is not None:
                    rp[col[0]] = col[1]
        p.runs = recorded
        common = p.common
        common["checker"] = checker
        if e.planner in PYTHON_PLANNERS:
            for k, v in PYTHON_PLANNERS[e.planner].defaults.items():
                common[k] = str(e.params.get(k, v))
        else:
            for k, v in e.params.items():
                common[k] = str(v)
        p.common = common
        ok = [r["verified_success"] for r in rows]
        summary[f"{exp_name}/{e.label}"] = {"success": float(np.mean(ok)) if ok else 0.0, "runs": len(rows),
                                            "crashed": crashed, "log": out / log_path.name}
    data.planners = planners
    b.saveResultsToFile(str(log_path))
    del b, ss  # the Benchmark holds a raw reference to ss: drop them together
    return summary


def _verified_row(planner, problem, gt, space, queries: int, limit: float = np.inf) -> dict:
    """Extra run columns: the solution verified on the exact geometry, the model queries, the
    planner's counters. A solve of our planners that returned more than 5 % (at least 0.1 s) after
    ``limit`` (s) is ``overran_limit`` and not a verified success: its answer came too late."""
    from ompl import geometric as og

    from ..planning.verify import verify_path

    pdef = planner.getProblemDefinition()
    row = {"model_queries": int(queries), "verified_success": False}
    if pdef.hasSolution():
        path = og.PathGeometric(pdef.getSolutionPath())
        check = verify_path(path, gt, problem.scene, space=space)
        row["exact_collision_free"] = bool(check.collision_free)
        row["min_exact_clearance"] = float(check.min_distance - problem.d_safe)
        row["verified_success"] = bool(pdef.hasExactSolution() and check.valid)  # collision-free and inside the limits
    took = (getattr(planner, "counters", None) or {}).get("time_s")
    if took is not None:
        row["overran_limit"] = bool(took > limit + max(0.1, 0.05 * limit))
        row["verified_success"] = row["verified_success"] and not row["overran_limit"]
    for k, v in (getattr(planner, "counters", None) or {}).items():
        row[f"planner_{k}"] = v
    return row
