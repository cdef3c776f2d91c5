"""Replanning latency on dynamic scenes: scene update -> new valid path, per planner and step.

For each online planner (DSRRTstar, DynamicPRMstar) and run: solve the scene at step 0 (the run's
seed, the benchmark's time limit; a solve that finds no path still leaves the tree or roadmap the
online loop works on), then for every step k move the obstacles to ``scene_at(k)`` and
time the planner's online call ``step(q, scene)`` (both planners: scene update, plan re-validation
or replanning, the next command; without a path an evasive command). The robot then moves to the
commanded state. Every step records whether the command was valid (the checker) and the exact d_min
of the state the robot reached, in the scene of the next step (the executed motion's safety); every
``verify_every`` steps the current path is verified on the exact ground truth at that step's scene.
Rows go into the database's ``replanning`` table (one per planner, run and step).
"""
from __future__ import annotations

import sqlite3

import numpy as np

__all__ = ["replanning_benchmark", "REPLANNING_SCHEMA"]

REPLANNING_SCHEMA = """CREATE TABLE IF NOT EXISTS replanning (
    experimentid INTEGER, planner TEXT, run INTEGER, step INTEGER,
    latency REAL,                 -- s: scene update -> new path (the planner's online call)
    feasible INTEGER,             -- the planner returned a path
    path_length REAL,             -- rad
    exact_checked INTEGER,        -- the path was verified on the exact ground truth at this step
    exact_collision_free INTEGER, -- its result (NULL when not checked)
    goal_distance REAL,           -- rad, robot to goal after the step
    command_valid INTEGER,        -- the commanded state (a path's waypoint or an evasive one) is valid (checker)
    executed_exact_distance REAL  -- m: exact d_min of the state the robot reached, in the next step's scene
)"""


def _solve_initial(planner, ss, limit: float) -> bool:
    from .. import interrupts

    ss.setPlanner(planner)
    interrupts.solve(ss, limit)  # Ctrl-C ends the solve at once, then raises here
    return bool(ss.haveExactSolutionPath())


def replanning_benchmark(db, cfg, problem, *, hand, model, gt, entries, runs: int, limit: float, steps: int,
                         quiet: bool = False, experiment: str | None = None) -> list[tuple]:
    """Run the harness and append its rows to ``db``'s ``replanning`` table (under ``experiment``, by
    default the config's name); returns the rows.

    ``cfg`` the benchmark config (seed, resolution, ``verify_every``), ``problem`` a dynamic problem,
    ``hand`` / ``model`` / ``gt`` its hand, learned model and ground truth, ``entries`` the online
    planners' config entries; ``runs`` per entry, ``limit`` s for the initial solve, ``steps``
    control steps of ``problem.motion.dt`` after it."""
    from tqdm import tqdm

    from ..planning.scene import Scene
    from ..planning.verify import path_length, verify_path
    from ..planning.api import make_setup

    con = sqlite3.connect(db)
    experiment = experiment or cfg.name
    row = con.execute("SELECT id FROM experiments WHERE name = ?", (experiment,)).fetchone()
    exp_id = row[0] if row else None
    con.execute(REPLANNING_SCHEMA)
    rows: list[tuple] = []
    bar = tqdm(total=len(entries) * runs * steps, desc=f"replanning {experiment}", unit="step", disable=quiet)
    dt = problem.motion.dt
    for e in entries:
        for r in range(runs):
            scene0 = problem.scene_at(0)  # the initial solve sees the obstacles where they are at step 0
            ss, space, chk = make_setup(hand, problem.start, problem.goal, scene0, problem.d_safe, problem.joints,
                                        model, cfg.resolution)
            planner = e.make(ss.getSpaceInformation(), cfg.seed + r)
            solved = _solve_initial(planner, ss, limit)
            if not solved and getattr(planner, "executor", True) is None:  # no tree or roadmap to go on with
                bar.update(steps)
                rows += [(exp_id, e.label, r, k, None, 0, None, 0, None, None, 0, None) for k in range(1, steps + 1)]
                continue
            # without an initial path the loop goes on as a user's would: each step replans from what
            # the solve built and, while there is no path, commands an evasive (safe) state
            q = space.from_full(problem.start)
            goal = space.from_full(problem.goal)
            scene = Scene(scene0.points, scene0.radii, t=0.0)  # one cloud, moved: velocity estimate
            for k in range(1, steps + 1):
                scene.set_points(problem.scene_at(k).points, t=k * dt)
                res = planner.step(q, scene, dt=dt)  # the online protocol: scene update, path, next command
                path = res.path
                checked = path is not None and k % cfg.verify_every == 0
                free = None
                if checked:
                    free = int(verify_path(space.to_full(path), gt, scene).valid)
                length = None if path is None else path_length(path)
                valid_cmd = int(bool(chk.valid(res.waypoint[None])[0]))
                q = res.waypoint
                nxt = problem.scene_at(k + 1)  # where the obstacles are when the robot gets there
                executed = float(gt.min_distance(space.to_full(q), None if nxt.empty else nxt.points,
                                                 None if nxt.empty else nxt.radii))
                rows.append((exp_id, e.label, r, k, res.latency, int(res.feasible), length, int(checked), free,
                             float(np.linalg.norm(q - goal)), valid_cmd, executed))
                bar.update(1)
            del planner, ss
    bar.close()
    con.executemany("INSERT INTO replanning VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
    con.commit()
    con.close()
    return rows
