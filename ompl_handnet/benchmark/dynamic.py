"""Replanning latency on dynamic scenes: scene update -> new valid path, per planner and step.

For each online planner (DSRRTstar, DynamicPRMstar) and run: solve the scene at step 0 (the run's
seed, the benchmark's time limit), then for every step k move the obstacles to ``scene_at(k)`` and
time the planner's online call: ``DSRRTstar.step(q, scene)`` (tree update, plan re-validation or
replanning, next waypoint) or ``DynamicPRMstar.update(scene)`` + ``query(q, goal)``. The robot then
moves: to DSRRTstar's waypoint, or 1 rad/s along DynamicPRMstar's path. Every ``verify_every`` steps
the current path is verified on the exact ground truth at that step's scene. Rows go into the
database's ``replanning`` table (one per planner, run and step).
"""
from __future__ import annotations

import sqlite3
import time

import numpy as np

__all__ = ["replanning_benchmark", "REPLANNING_SCHEMA"]

REPLANNING_SCHEMA = """CREATE TABLE IF NOT EXISTS replanning (
    experimentid INTEGER, planner TEXT, run INTEGER, step INTEGER,
    latency REAL,                 -- s: scene update -> new path (the planner's online call)
    feasible INTEGER,             -- the planner returned a path
    path_length REAL,             -- rad
    exact_checked INTEGER,        -- the path was verified on the exact ground truth at this step
    exact_collision_free INTEGER, -- its result (NULL when not checked)
    goal_distance REAL            -- rad, robot to goal after the step
)"""


def _solve_initial(planner, ss, limit: float) -> bool:
    from .. import interrupts

    ss.setPlanner(planner)
    interrupts.solve(ss, limit)  # Ctrl-C ends the solve at once, then raises here
    return bool(ss.haveExactSolutionPath())


def replanning_benchmark(db, cfg, problem, hand, model, gt, entries, runs: int, limit: float, steps: int,
                         quiet: bool = False, robot_speed: float = 1.0) -> list[tuple]:
    """Run the harness and append its rows to ``db``'s ``replanning`` table; returns the rows."""
    from tqdm import tqdm

    from ..planning.scene import Scene
    from ..planning.verify import verify_path
    from ..planning.api import make_setup
    from .runner import _make

    con = sqlite3.connect(db)
    row = con.execute("SELECT id FROM experiments WHERE name = ?", (cfg.name,)).fetchone()
    exp_id = row[0] if row else None
    con.execute(REPLANNING_SCHEMA)
    rows: list[tuple] = []
    bar = tqdm(total=len(entries) * runs * steps, desc=f"replanning {cfg.name}", unit="step", disable=quiet)
    dt = problem.motion.dt
    for e in entries:
        for r in range(runs):
            ss, space, chk = make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe, problem.joints,
                                        model, cfg.resolution)
            planner = _make(e, ss.getSpaceInformation(), cfg.seed + r)
            if not _solve_initial(planner, ss, limit):
                bar.update(steps)
                rows += [(exp_id, e.label, r, k, None, 0, None, 0, None, None) for k in range(1, steps + 1)]
                continue
            q = space.from_full(problem.start)
            goal = space.from_full(problem.goal)
            scene = Scene(problem.scene.points, problem.scene.radii, t=0.0)  # one cloud, moved: velocity estimate
            for k in range(1, steps + 1):
                scene.set_points(problem.scene_at(k).points, t=k * dt)
                t0 = time.perf_counter()
                if e.planner == "DSRRTstar":
                    res = planner.step(q, scene, dt=dt)
                    latency, path = time.perf_counter() - t0, res.path
                    q_next = res.waypoint
                else:
                    planner.update(scene)
                    path = planner.query(q, goal)
                    latency = time.perf_counter() - t0
                    q_next = q
                    if path is not None and len(path) > 1:  # move along the path at robot_speed
                        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
                        s = min(robot_speed * dt, seg.sum())
                        i = int(np.searchsorted(np.cumsum(seg), s))
                        i = min(i, len(seg) - 1)
                        before = np.r_[0.0, np.cumsum(seg)][i]
                        q_next = path[i] + (path[i + 1] - path[i]) * (s - before) / max(seg[i], 1e-12)
                checked = path is not None and k % cfg.verify_every == 0
                free = None
                if checked:
                    free = int(verify_path(space.to_full(path), gt, scene, resolution=0.01).valid)
                length = None if path is None else float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
                q = q_next
                rows.append((exp_id, e.label, r, k, latency, int(path is not None), length, int(checked), free,
                             float(np.linalg.norm(q - goal))))
                bar.update(1)
            del planner, ss
    bar.close()
    con.executemany("INSERT INTO replanning VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
    con.commit()
    con.close()
    return rows
