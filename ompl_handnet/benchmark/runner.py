"""Run a benchmark config through ``ompl.tools.Benchmark`` into OMPL's log and SQLite database.

Per config: one OMPL experiment per checker (the learned model; the exact ground truth for entries
with ``checker=exact``), every planner named in ``[planner]``, ``run_count`` runs each. After every run
the solution path is verified on the exact ground truth (at 0.01 rad) and extra columns are added to
the run: ``exact_collision_free``, ``min_exact_clearance`` (m), ``verified_success`` (an exact solution
that verifies), ``model_queries`` (states the checker evaluated) and the planner's own counters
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


def run_benchmark(config: str | Path | BenchmarkConfig, runs: int | None = None, time_limit: float | None = None,
                  out: str | Path | None = None, steps: int | None = None, quiet: bool = False) -> dict:
    """Run ``config``; return the paths written (``db``, ``logs``) and a per-planner summary.

    ``runs``, ``time_limit`` and ``steps`` (dynamic replanning steps) override the config (None: the
    config's; a run count or step count < 1, or a time limit that is not a finite number > 0, is a
    ``ValueError``). ``out`` defaults to ``benchmarks/results`` beside the config's folder.

    The summary has, per ``experiment/label``: ``success`` (verified), ``runs``, ``crashed`` (runs with
    status CRASH) and ``log``. ``crashed`` in the result lists the planners that crashed in every run,
    or crashed and never succeeded: the benchmark of those planners says nothing (the CLI fails).
    """
    from ompl import base as ob
    from ompl import tools as ot
    from ompl import util as ou
    from tqdm import tqdm

    from ..groundtruth import GroundTruth
    from ..hand import Hand
    from ..learn.model import DistanceModel
    from ..planning.api import _seed_ompl, make_setup
    from ..planning.planners import PYTHON_PLANNERS
    from ..planning.scenefile import load_scene
    from ..planning.verify import verify_path

    cfg = config if isinstance(config, BenchmarkConfig) else load_config(config)
    runs, limit = _check_overrides(cfg, runs, time_limit, steps)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"output folder {out} exists and is not a folder")
    # a scene file relative to the config, or a shipped scene's name
    problem_src = cfg.path.parent / cfg.scene if cfg.scene.endswith(".toml") else cfg.scene
    problem = load_scene(problem_src, validate=False)
    hand = Hand.load(problem.extra.get("hand", "allegro_left"))
    gt = GroundTruth(hand, progress=False)
    problem = load_scene(problem_src, validate=True, groundtruth=gt)
    model = DistanceModel.load(hand.name)
    out = Path(out) if out is not None else cfg.path.parent.parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    _seed_ompl(cfg.seed, ou)
    groups: dict[str, list[PlannerEntry]] = {}
    for e in cfg.planners:
        groups.setdefault(e.checker, []).append(e)
    total = runs * len(cfg.planners)
    bar = tqdm(total=total, desc=f"benchmark {cfg.name}", unit="run", disable=quiet)
    t_start = time.perf_counter()
    summary: dict = {}
    # on Ctrl-C (raised in Python, see ompl_handnet.interrupts) both exit: workers killed, folder removed
    with tempfile.TemporaryDirectory(dir=out, prefix=".partial-") as tmp, gt:
        tmp = Path(tmp)
        logs = []
        for checker, entries in groups.items():
            exp_name = cfg.name if checker == "learned" else f"{cfg.name}_exact_checker"  # no spaces: OMPL's log keeps the last word
            ss, space, chk = make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe, problem.joints,
                                        model, cfg.resolution, checker, gt)
            b = ot.Benchmark(ss, exp_name)
            b.addExperimentParameter("scene", "VARCHAR(64)", problem.name)
            b.addExperimentParameter("checker", "VARCHAR(16)", checker)
            b.addExperimentParameter("dimension", "INTEGER", str(space.dim))
            b.addExperimentParameter("d_safe", "REAL", repr(problem.d_safe))
            b.addExperimentParameter("resolution", "REAL", repr(cfg.resolution))
            extra: dict[str, list[dict]] = {e.label: [] for e in entries}
            counter = {e.label: 0 for e in entries}
            state = {}

            def pre(planner, chk=chk, counter=counter, state=state):
                interrupts.check()  # Ctrl-C during the last run: out of benchmark() (no C++ thread here)
                k = counter[planner.getName()]
                if hasattr(planner, "params_dict"):
                    planner.seed = cfg.seed + k  # run k of our planners: seed + k
                state["checks"] = chk.state_checks

            def post(planner, run, chk=chk, extra=extra, counter=counter, state=state, space=space):
                interrupts.check()
                name = planner.getName()
                counter[name] += 1
                pdef = planner.getProblemDefinition()
                row = {"model_queries": int(chk.state_checks - state.get("checks", 0)),
                       "verified_success": False}
                if pdef.hasSolution():
                    from ompl import geometric as og

                    path = og.PathGeometric(pdef.getSolutionPath())
                    check = verify_path(path, gt, problem.scene, resolution=0.01, space=space)
                    row["exact_collision_free"] = bool(check.collision_free)
                    row["min_exact_clearance"] = float(check.min_distance - problem.d_safe)
                    row["verified_success"] = bool(pdef.hasExactSolution() and check.valid)  # collision-free and inside the limits
                for k, v in (getattr(planner, "counters", None) or {}).items():
                    row[f"planner_{k}"] = v
                extra[name].append(row)
                bar.update(1)

            b.setPreRunEvent(pre)
            b.setPostRunEvent(post)
            for e in entries:
                b.addPlannerAllocator(lambda si, e=e: _make(e, si, cfg.seed))
            with interrupts.solving(benchmark_max_mem_mb=cfg.mem_limit):  # Ctrl-C ends the run at once
                b.benchmark(ot.Request(limit, cfg.mem_limit, runs, 0.5, False, False, False))
            data = b.getRecordedExperimentData()
            planners = list(data.planners)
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
                                                    "crashed": crashed, "log": out / f"{slug(exp_name)}.log"}
            data.planners = planners
            lp = tmp / f"{slug(exp_name)}.log"
            b.saveResultsToFile(str(lp))
            logs.append(lp)
            del b, ss  # the Benchmark holds a raw reference to ss: drop them together
        db = tmp / f"{slug(cfg.name)}.db"
        _statistics(logs, db)
        if problem.motion is not None:
            from .dynamic import replanning_benchmark

            online = [e for e in cfg.planners if e.checker == "learned" and e.planner in ("DSRRTstar", "DynamicPRMstar")]
            replanning_benchmark(db, cfg, problem, hand, model, gt, online, runs, limit, int(steps or cfg.dynamic_steps),
                                 quiet=quiet)
        bar.close()
        final = {}
        for f in [db, *logs]:
            dest = out / f.name
            shutil.move(str(f), dest)
            final[f.suffix] = final.get(f.suffix, []) + [dest]
    return {"db": final[".db"][0], "logs": final[".log"], "summary": summary, "crashed": _crashes(summary),
            "wall_s": time.perf_counter() - t_start}

