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

The runs are tasks (one problem and checker: its planners, a block of runs) on an executor
(:mod:`~ompl_handnet.executor`: this process by default, or a Ray cluster); each task writes an
ordinary OMPL log of its runs, and the parts of an experiment are merged into one log
(:mod:`~ompl_handnet.benchmark.logs`). Finished tasks are kept in ``out/.partial-<name>/`` (one file
each, atomically) until the database is written: an interrupted or failed benchmark resumes where
it stopped, and ``out`` never holds a half-written database or log. Ctrl-C ends the current run
within about 0.2 s (the run's termination condition is made true, :mod:`ompl_handnet.interrupts`);
``KeyboardInterrupt`` is then raised out of ``run_benchmark`` after the ground truth's worker
processes are shut down; earlier results in ``out`` are untouched.
"""
from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import interrupts
from .config import SPLITS, BenchmarkConfig, PlannerEntry, load_config, slug
from .logs import merge_logs

__all__ = ["run_benchmark", "SPLITS"]

log = logging.getLogger("ompl_handnet")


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
                  problems: int | None = None, executor=None, run_block: int | None = None,
                  split: str = "experiment") -> dict:
    """Run ``config``; return the paths written (``db``, ``logs``) and a per-planner summary.

    ``runs``, ``time_limit``, ``steps`` (dynamic replanning steps) and ``problems`` (a suite's first N)
    override the config (None: the config's; a run, step or problem count < 1, or a time limit that
    is not a finite number > 0, is a ``ValueError``). ``out`` defaults to ``benchmarks/results``
    beside the config's folder.

    A config with a scene gives one experiment per checker (named after the config); a config with
    a suite gives one per problem and checker (named after the problem), all in one database, with
    the problem's family and exact baseline as experiment parameters.

    The runs are tasks of ``run_block`` runs (default 1) of the planners of one problem and checker
    (``split="planner"``: of one planner each; the same database, more tasks, each paying OMPL's
    Benchmark set-up), run on ``executor`` (default: this process, one run at a time, so that no two runs compete for
    the CPU; a Ray executor spreads them over a cluster, docs/scale.md). Run k of a planner is
    seeded with ``seed + k`` (OMPL's sampler and our planners alike) wherever it runs, so the
    database does not depend on the executor, timings aside. It does depend on ``run_block``: OMPL's
    planners keep random generators inside their nearest-neighbour structures from one run of a
    Benchmark to the next, so runs after the first of a block see other random numbers (larger
    blocks save OMPL's per-Benchmark setup: ~1,000 validity checks). Finished tasks are kept in
    ``out/.partial-<name>/``: a rerun of the same benchmark (config and overrides) after an
    interrupt or a failure skips them; another benchmark into the same folder starts afresh.

    The summary has, per ``experiment/label``: ``success`` (verified), ``runs``, ``crashed`` (runs with
    status CRASH) and ``log``. ``crashed`` in the result lists the planners that crashed in every run,
    or crashed and never succeeded: the benchmark of those planners says nothing (the CLI fails).
    """
    from ..executor import LocalExecutor
    from ..validation import as_count

    cfg = config if isinstance(config, BenchmarkConfig) else load_config(config)
    runs, limit = _check_overrides(cfg, runs, time_limit, steps)
    if problems is not None:
        from dataclasses import replace

        if cfg.suite is None:
            raise ValueError(f"{cfg.path} names a scene, not a suite: 'problems' is for a suite")
        cfg = replace(cfg, max_problems=as_count(problems, "problems", minimum=1))
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"output folder {out} exists and is not a folder")
    executor = executor if executor is not None else LocalExecutor(workers=1)
    run_block = 1 if run_block is None else as_count(run_block, "run_block", minimum=1)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(map(repr, SPLITS))}, got {split!r}")
    sources = _problem_sources(cfg)
    hand_ref, hand, gt, problems = _load_problems(cfg, sources)
    out = Path(out) if out is not None else cfg.path.parent.parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    tasks = _plan_tasks(cfg, len(problems), runs, run_block, split)
    partial = _Partial(out / f".partial-{slug(cfg.name)}", _manifest(cfg, runs, limit, sources))
    todo = [t for t in tasks if not partial.has(_task_key(*t))]
    t_start = time.perf_counter()
    shared = {"cfg": cfg, "problems": problems, "hand_ref": str(hand_ref), "limit": limit}  # sent once per worker
    units = [t.n_runs * len(t.entries) for t in todo]  # runs
    # on Ctrl-C (raised in Python, see ompl_handnet.interrupts) both exit: tasks cancelled, finished ones kept
    with gt:
        for k, res in executor.map_unordered(_benchmark_task, todo, desc=f"benchmark {cfg.name}", progress=not quiet,
                                             shared=shared, units=units, unit="run",
                                             initial=runs * len(cfg.planners) * len(problems) - sum(units)):
            partial.put(_task_key(*todo[k]), res)
        db, logs, summary = _assemble(cfg, problems, tasks, partial, out, hand=hand, gt=gt, runs=runs, limit=limit,
                                      steps=int(steps or cfg.dynamic_steps), quiet=quiet)
    partial.remove()
    return {"db": db, "logs": logs, "summary": summary, "crashed": _crashes(summary),
            "wall_s": time.perf_counter() - t_start}


class _Task(NamedTuple):
    """One benchmark task: ``n_runs`` runs from ``first_run`` of the planner entries ``entries`` (indices
    into the config's planners, all of one checker) on problem ``problem``."""

    problem: int
    checker: str
    entries: tuple[int, ...]
    first_run: int
    n_runs: int


def _load_problems(cfg: BenchmarkConfig, sources: list):
    """``(hand reference, Hand, GroundTruth, problems)``: the config's problems, checked on the exact geometry."""
    from ..groundtruth import GroundTruth
    from ..hand import Hand
    from ..planning.scenefile import load_scene

    hand_ref = cfg.hand or load_scene(sources[0], validate=False).extra.get("hand", "allegro_left")  # a name or a hand.toml
    hand = Hand.load(hand_ref)
    gt = GroundTruth(hand, progress=False)
    if cfg.hand is None:
        problems = [load_scene(s, validate=True, groundtruth=gt) for s in sources]
    else:  # the scene mirrored onto the config's hand, then checked on that hand's exact geometry
        from ..mirror import problem_for
        from ..planning.scenefile import problem_issue

        problems = [problem_for(load_scene(s, validate=False), hand) for s in sources]
        for s, p in zip(sources, problems):
            issue = problem_issue(p, gt)
            if issue is not None:
                raise ValueError(f"{s} mirrored onto {hand.name}: {issue}")
    if any(p.extra.get("hand", hand.name) != hand.name for p in problems):
        raise ValueError(f"the problems of {cfg.path} are for several hands: one benchmark is for one hand")
    return hand_ref, hand, gt, problems


def _checkers(cfg: BenchmarkConfig) -> dict[str, list[int]]:
    """checker -> its planner entries (one experiment per problem and checker), in config order."""
    out: dict[str, list[int]] = {}
    for j, e in enumerate(cfg.planners):
        out.setdefault(e.checker, []).append(j)
    return out


def _plan_tasks(cfg: BenchmarkConfig, n_problems: int, runs: int, run_block: int, split: str) -> list[_Task]:
    """The tasks, in the order their parts are merged: problem, checker, entries, runs."""
    # OMPL's Benchmark spends ~1,000 validity checks on its setup text once per task (~1.8 s here):
    # by default a task holds all planners of one problem and checker
    groups = [(checker, tuple(js)) if split == "experiment" else (checker, (j,))
              for checker, js in _checkers(cfg).items() for j in (js[:1] if split == "experiment" else js)]
    return [_Task(i, checker, js, r0, min(run_block, runs - r0))
            for i in range(n_problems) for checker, js in groups for r0 in range(0, runs, run_block)]


def _assemble(cfg: BenchmarkConfig, problems: list, tasks: list[_Task], partial: _Partial, out: Path, *, hand, gt,
              runs: int, limit: float, steps: int, quiet: bool) -> tuple[Path, list[Path], dict]:
    """The finished tasks -> one OMPL log per experiment, the database (with the replanning table of
    moving scenes), moved into ``out``; returns ``(db, logs, summary)``."""
    summary: dict = {}
    with tempfile.TemporaryDirectory(dir=out, prefix=".merge-") as tmp:
        tmp = Path(tmp)
        logs = []
        for i, problem in enumerate(problems):
            for checker, entries in _checkers(cfg).items():
                exp_name = _experiment_name(cfg, problem, checker)
                parts = [partial.get(_task_key(*t)) for t in tasks if t.problem == i and t.checker == checker]
                lp = tmp / f"{slug(exp_name)}.log"
                lp.write_text(merge_logs([r["log"] for r in parts], seed=cfg.seed + 1))  # run 0's seed (seed_ompl)
                logs.append(lp)
                for j in entries:
                    label = cfg.planners[j].label
                    ok = [x for r in parts for x in r["verified"].get(label, [])]
                    summary[f"{exp_name}/{label}"] = {"success": float(np.mean(ok)) if ok else 0.0, "runs": len(ok),
                                                      "crashed": sum(r["crashed"].get(label, 0) for r in parts),
                                                      "log": lp}
        db = tmp / f"{slug(cfg.name)}.db"
        _statistics(logs, db)
        dynamic = [p for p in problems if p.motion is not None]
        if dynamic:
            from ..learn.model import DistanceModel
            from ..planning.planners import is_online
            from .dynamic import replanning_benchmark

            model = DistanceModel.load(hand.name)
            online = [e for e in cfg.planners if e.checker == "learned" and is_online(e.planner)]
            for problem in dynamic:
                replanning_benchmark(db, cfg, problem, hand=hand, model=model, gt=gt, entries=online, runs=runs,
                                     limit=limit, steps=steps, quiet=quiet,
                                     experiment=_experiment_name(cfg, problem, "learned"))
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
    return dest_db, dest_logs, summary


def _task_key(problem: int, checker: str, entries: tuple[int, ...], first_run: int, n_runs: int) -> str:
    return f"p{problem:04d}-{slug(checker)}-e{'_'.join(map(str, entries))}-r{first_run:05d}-n{n_runs}"


def _manifest(cfg: BenchmarkConfig, runs: int, limit: float, sources: list) -> dict:
    """What a benchmark's finished tasks are valid for: the same config text, overrides and problems."""
    import hashlib

    from .. import __version__

    files = [hashlib.sha256(Path(s).read_bytes()).hexdigest() if Path(str(s)).is_file() else str(s) for s in sources]
    return {"config": hashlib.sha256(cfg.path.read_bytes()).hexdigest() if cfg.path.is_file() else str(cfg),
            "runs": runs, "time_limit": limit, "problems": files, "version": __version__}


class _Partial:
    """A benchmark's finished tasks on disk (one JSON file each, written atomically), for resuming."""

    def __init__(self, folder: Path, manifest: dict):
        import json

        self.folder = folder
        mf = folder / "manifest.json"
        if folder.exists():
            try:
                same = json.loads(mf.read_text()) == json.loads(json.dumps(manifest))
            except (OSError, ValueError):
                same = False
            if not same:
                log.warning("%s holds the tasks of another benchmark (config, overrides or problems changed): "
                            "starting afresh", folder)
                shutil.rmtree(folder)
            else:
                n = len(list(folder.glob("*.json"))) - 1
                if n:
                    log.info("resuming %s: %d finished tasks kept", folder.name, n)
        folder.mkdir(parents=True, exist_ok=True)
        if not mf.exists():
            self._write(mf, manifest)

    @staticmethod
    def _write(path: Path, obj) -> None:
        import json
        import os

        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "w") as f:
            json.dump(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)

    def has(self, key: str) -> bool:
        return (self.folder / f"{key}.json").exists()

    def put(self, key: str, result: dict) -> None:
        self._write(self.folder / f"{key}.json", result)

    def get(self, key: str) -> dict:
        import json

        return json.loads((self.folder / f"{key}.json").read_text())

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _benchmark_task(problem_index: int, checker: str, entries: tuple[int, ...], first_run: int, n_runs: int, *,
                    cfg: BenchmarkConfig, problems: list, hand_ref: str, limit: float) -> dict:
    """One task of a benchmark (any process or machine): runs ``first_run`` .. ``first_run + n_runs - 1``
    of the planner entries ``entries`` (of ``checker``) on one problem; returns the OMPL log of those runs and, per
    planner label, whether each run is a verified success and how many runs crashed."""
    from ..executor import worker_cache
    from ..groundtruth import GroundTruth
    from ..hand import Hand
    from ..learn.model import DistanceModel

    # built once per worker process, reused by its later tasks (no worker pools inside a task)
    hand = worker_cache(("hand", hand_ref), lambda: Hand.load(hand_ref))
    gt = worker_cache(("groundtruth", hand_ref), lambda: GroundTruth(hand, workers=0, progress=False))
    model = worker_cache(("model", hand_ref), lambda: DistanceModel.load(hand.name))
    problem = problems[problem_index]
    exp_name = _experiment_name(cfg, problem, checker)
    with tempfile.TemporaryDirectory(prefix="ompl_handnet-task-") as tmp:
        lp = Path(tmp) / "part.log"
        rows, crashed = _run_experiment(problem, exp_name, checker, [cfg.planners[j] for j in entries], lp, cfg=cfg, hand=hand, model=model,
                                        gt=gt, runs=n_runs, limit=limit, first_run=first_run)
        text = lp.read_text()
    return {"log": text, "verified": {k: [bool(r["verified_success"]) for r in v] for k, v in rows.items()},
            "crashed": crashed}


def _run_experiment(problem, exp_name: str, checker: str, entries: list[PlannerEntry], log_path: Path, *,
                    cfg: BenchmarkConfig, hand, model, gt, runs: int, limit: float, first_run: int = 0
                    ) -> tuple[dict[str, list[dict]], dict[str, int]]:
    """Runs ``first_run`` ... ``first_run + runs - 1`` of the planner entries on a problem and checker
    through one ``ompl.tools.Benchmark`` -> ``log_path``; returns, per label, the runs' extra columns
    and the number of crashed runs."""
    from ompl import tools as ot

    from ..planning.api import make_setup, seed_ompl
    from ..planning.planners import HandPlanner

    # a moving scene is planned where its obstacles are at step 0 (as its exact baseline was)
    ss, space, chk = make_setup(hand, problem.start, problem.goal, problem.scene_at(0), problem.d_safe,
                                problem.joints, model, cfg.resolution, checker=checker, groundtruth=gt)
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
    rows: dict[str, list[dict]] = {e.label: [] for e in entries}
    state = {}

    def pre(planner):
        interrupts.check()  # Ctrl-C during the last run: out of benchmark() (no C++ thread here)
        k = first_run + len(rows[planner.getName()])
        seed_ompl(cfg.seed + k)  # run k: seed + k, for OMPL's planners and ours, wherever it runs
        if isinstance(planner, HandPlanner):
            planner.seed = cfg.seed + k  # checked into its settings
        state["checks"] = chk.state_checks

    def post(planner, run):
        interrupts.check()
        rows[planner.getName()].append(_verified_row(planner, problem, gt, space, chk.state_checks - state.get("checks", 0),
                                                     limit))

    b.setPreRunEvent(pre)
    b.setPostRunEvent(post)
    for e in entries:
        b.addPlannerAllocator(lambda si, e=e: e.make(si, cfg.seed))
    seed_ompl(cfg.seed)  # the setup text's samples (validity probability, motion length) too
    with interrupts.solving(benchmark_max_mem_mb=cfg.mem_limit):  # Ctrl-C ends the run at once
        b.benchmark(ot.Request(limit, cfg.mem_limit, runs, 0.5, False, False, cfg.simplify))
    crashed = _record(b.getRecordedExperimentData(), entries, rows, checker)
    b.saveResultsToFile(str(log_path))
    del b, ss  # the Benchmark holds a raw reference to ss: drop them together
    return rows, crashed


def _record(data, entries: list[PlannerEntry], rows: dict[str, list[dict]], checker: str) -> dict[str, int]:
    """Write the extra run columns ``rows`` and each entry's settings (``plannerConfigs``) into the
    benchmark's recorded experiment ``data``; returns the crashed runs per label. (Post-run events
    see a copy of each run: the columns can only be written here, after ``benchmark()``.)"""
    from ompl import base as ob

    from ..planning.planners import PYTHON_PLANNERS

    planners = list(data.planners)
    crashed = {}
    crash = str(ob.PlannerStatus.CRASH.value)
    for p, e in zip(planners, entries):
        recorded = list(p.runs)
        # read before `p.runs = recorded`: the assignment moves the C++ maps out of these objects
        crashed[e.label] = sum(1 for rp in recorded if str(rp.to_dict().get("status ENUM", "")).strip() == crash)
        for rp, row in zip(recorded, rows[e.label]):
            for k, v in row.items():
                col = _column(k, v)
                if col is not None:
                    rp[col[0]] = col[1]
        p.runs = recorded
        common = p.common
        common["checker"] = checker
        declared = PYTHON_PLANNERS[e.planner].Settings.defaults() if e.planner in PYTHON_PLANNERS else {}
        for k, v in {**declared, **e.params}.items():
            common[k] = str(v)
        p.common = common
    data.planners = planners
    return crashed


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
        check = verify_path(path, gt, problem.scene_at(0), space=space)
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
