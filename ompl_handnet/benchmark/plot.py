"""Figures and tables from a benchmark database (OMPL's SQLite schema plus our columns).

A run counts as a success only when the planner reported an exact solution *and* the path verified
collision-free on the exact ground truth (``verified_success``). Time and length are medians over the
successful runs, like the paper's tables, which are printed beside ours where the scene has them.
"""
from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from ..paper import LATENCY_S, PLANNING
from .config import slug

__all__ = ["PAPER", "check_database", "load_runs", "plot_database"]

#: the paper's Tables VI and VII (:data:`ompl_handnet.paper.PLANNING`)
PAPER = PLANNING


_SQLITE_HEADER = b"SQLite format 3\0"
_TABLES = ("experiments", "plannerConfigs", "runs")


def check_database(db) -> Path:
    """``db`` as a Path, after checking that it is a benchmark database (an SQLite file with OMPL's
    ``experiments``, ``plannerConfigs`` and ``runs`` tables); else a ``ValueError`` naming it."""
    db = Path(db)
    if not db.exists():
        raise ValueError(f"no database {db}: no such file")
    if not db.is_file():
        raise ValueError(f"{db} is not a benchmark database (it is a folder)")
    try:
        with open(db, "rb") as fh:
            head = fh.read(len(_SQLITE_HEADER))
    except OSError as e:
        raise ValueError(f"cannot read database {db}: {e.strerror or e}") from None
    if head != _SQLITE_HEADER:
        what = "an empty file" if not head else "an OMPL log (convert it with ompl-handnet benchmark)" \
            if db.suffix == ".log" else "not an SQLite file"
        raise ValueError(f"{db} is not a benchmark database: {what}")
    try:
        con = connect_readonly(db)
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            con.close()
    except sqlite3.Error as e:
        raise ValueError(f"{db} is not a readable benchmark database: {e}") from None
    missing = [t for t in _TABLES if t not in tables]
    if missing:
        raise ValueError(f"{db} is not a benchmark database: no {', '.join(missing)} table(s) "
                         f"(OMPL's ompl_benchmark_statistics schema)")
    return db


def connect_readonly(db: Path):
    """Read-only: reading never creates or changes a file."""
    return sqlite3.connect(f"{Path(db).resolve().as_uri()}?mode=ro", uri=True)


def table_columns(con, table: str) -> set[str]:
    return {r[1] for r in con.execute(f"PRAGMA table_info({table})")}


def load_runs(db) -> dict:
    """``{experiment: {planner: dict of numpy arrays}}`` with time, length, success, verified and status."""
    con = connect_readonly(check_database(db))
    cols = table_columns(con, "runs")
    vs = "verified_success" if "verified_success" in cols else "0"
    ec = "exact_collision_free" if "exact_collision_free" in cols else "NULL"
    rows = con.execute(f"""SELECT e.name, p.name, r.time, r.solution_length, r.status, {vs}, {ec}
                           FROM runs r JOIN experiments e ON r.experimentid = e.id
                           JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY e.id, p.id, r.id""").fetchall()
    con.close()
    out: dict = {}
    for exp, planner, t, length, status, ok, free in rows:
        planner = planner.removeprefix("geometric_")
        d = out.setdefault(exp, {}).setdefault(planner, {"time": [], "length": [], "success": [], "free": []})
        d["time"].append(t)
        d["length"].append(np.nan if length is None else length)
        d["success"].append(bool(ok))
        d["free"].append(free)
    for exp in out.values():
        for d in exp.values():
            for k in ("time", "length"):
                d[k] = np.asarray(d[k], dtype=float)
            d["success"] = np.asarray(d["success"], dtype=bool)
    return out


def load_replanning(db) -> dict:
    """``{planner: dict of arrays}`` from the replanning table (empty if the database has none)."""
    con = connect_readonly(check_database(db))
    if not con.execute("SELECT name FROM sqlite_master WHERE name = 'replanning'").fetchone():
        con.close()
        return {}
    cols = table_columns(con, "replanning")
    extra = [c for c in ("goal_distance", "command_valid", "executed_exact_distance") if c in cols]
    rows = con.execute(f"SELECT planner, experimentid, run, step, latency, feasible, exact_checked, exact_collision_free"
                       f"{''.join(', ' + c for c in extra)} FROM replanning ORDER BY planner, experimentid, run, step").fetchall()
    con.close()
    keys = ("experiment", "run", "step", "latency", "feasible", "checked", "free", *extra)
    out: dict = {}
    for planner, *vals in rows:
        d = out.setdefault(planner, {k: [] for k in keys})
        for k, v in zip(keys, vals):
            d[k].append(np.nan if v is None else v)
    return {p: {k: np.asarray(v, dtype=float) for k, v in d.items()} for p, d in out.items()}


GOAL_REACHED_RAD = 0.05  # a replanning run reached the goal when the robot came this close (rad)


def _goal_reached(d: dict) -> str:
    """``reached/runs`` of a planner's replanning rows (runs: experiment and run)."""
    if "goal_distance" not in d:
        return "–"
    runs = {}
    for e, r, g in zip(d["experiment"], d["run"], d["goal_distance"]):
        runs[(e, r)] = runs.get((e, r), False) or (np.isfinite(g) and g <= GOAL_REACHED_RAD)
    return f"{sum(runs.values())}/{len(runs)}"


def _fmt(v, f="{:.2f}"):
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f.format(v)


def table_markdown(db, scene: str | None = None) -> str:
    """The paper-style table (success, time, length per planner) with the paper's figures beside ours."""
    runs = load_runs(db)
    lines = []
    for exp, planners in runs.items():
        paper = PAPER.get(scene or exp.split(" ")[0], {})
        lines += [f"### {exp}", "", "| planner | runs | success (verified) | median time (s) | median length (rad) | "
                  "paper success | paper time (s) | paper length (rad) |", "|---|---|---|---|---|---|---|---|"]
        for name, d in planners.items():
            ok = d["success"]
            t = float(np.median(d["time"][ok])) if ok.any() else None
            L = float(np.median(d["length"][ok])) if ok.any() else None
            ps = paper.get(name.split(".")[0]) if "." not in name else None
            lines.append(f"| {name} | {len(ok)} | {ok.mean():.2f} | {_fmt(t)} | {_fmt(L)} | "
                         f"{_fmt(ps[0] if ps else None)} | {_fmt(ps[1] if ps else None)} | {_fmt(ps[2] if ps else None)} |")
        lines.append("")
    lines.append(replanning_markdown(db))
    return "\n".join(lines)


def replanning_markdown(db) -> str:
    """The replanning table (latency, commands, safety of the executed motion, goal reached) of a
    database with a ``replanning`` table; empty otherwise."""
    lines: list[str] = []
    rep = load_replanning(db)
    if rep:
        lines += ["### replanning (scene update -> new valid path)", "",
                  "Latency: the online call's time on the steps where it returned a valid path (the target's "
                  "measure); call time: every step, including those where no path was found and the planner "
                  "used its replanning budget.", "",
                  "Valid commands: steps whose command (a path's waypoint, or the evasive one without a path) is "
                  "valid for the checker. Executed in collision: steps after which the robot's state is in collision "
                  "on the exact geometry (in the next step's scene). Goal reached: runs that came within "
                  f"{GOAL_REACHED_RAD} rad of the goal.", "",
                  "| planner | steps | with a path | median latency (ms) | 90th pct (ms) | median call time, all steps (ms) "
                  "| max call (ms) | exact checks collision-free | valid commands | executed in collision | goal reached | paper |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        ms = lambda a, f: _fmt(1e3 * f(a) if len(a) else None, "{:.1f}")
        for name, d in rep.items():
            timed = np.isfinite(d["latency"])
            lat = d["latency"][timed & (d["feasible"] == 1)]
            calls = d["latency"][timed]
            chk = d["checked"] == 1
            free = f"{int(np.nansum(d['free'][chk]))}/{int(chk.sum())}"
            valid = f"{np.nanmean(d['command_valid']):.3f}" if "command_valid" in d else "–"
            hit = f"{int(np.sum(d['executed_exact_distance'] <= 0))}" if "executed_exact_distance" in d else "–"
            lines.append(f"| {name} | {len(d['step'])} | {np.nanmean(d['feasible']):.2f} | {ms(lat, np.median)} | "
                         f"{ms(lat, lambda a: np.percentile(a, 90))} | {ms(calls, np.median)} | {ms(calls, np.max)} | "
                         f"{free} | {valid} | {hit} | {_goal_reached(d)} | ≤ {1e3 * LATENCY_S:.0f} ms |")
        lines.append("")
    return "\n".join(lines)


def save_figure(fig, stem: Path) -> list[Path]:
    """``stem.png`` and ``stem.pdf``; closes the figure."""
    import matplotlib.pyplot as plt

    files = [stem.with_suffix(ext) for ext in (".png", ".pdf")]
    for f in files:
        fig.savefig(f, dpi=110)
    plt.close(fig)
    return files


def plot_database(db, out) -> list[Path]:
    """Write ``<db>_<experiment>.png/.pdf`` (success, time, length per planner), ``<db>_replanning.png/.pdf``
    when the database has a replanning table, and ``<db>.md`` (the table). Returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db, out = check_database(db), Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output folder {out} exists and is not a folder")
    try:
        runs, rep = load_runs(db), load_replanning(db)  # a database with the tables but not their columns fails here
    except sqlite3.Error as e:
        raise ValueError(f"{db}: cannot read the benchmark tables: {e}") from None
    out.mkdir(parents=True, exist_ok=True)
    from .suites import is_suite_database, plot_suite

    if is_suite_database(db):  # one experiment per problem: figures over the suite, not per problem
        return plot_suite(db, out)
    files = []
    for exp, planners in runs.items():
        names = list(planners)
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
        succ = [planners[n]["success"].mean() for n in names]
        ax[0].bar(range(1, len(names) + 1), succ, color="tab:green")
        ax[0].set_ylim(0, 1.05)
        ax[0].set_ylabel("success (verified on exact geometry)")
        for k, key, lab in ((1, "time", "time (s), successful runs"), (2, "length", "path length (rad), successful runs")):
            data = [planners[n][key][planners[n]["success"]] for n in names]
            ax[k].boxplot([d if len(d) else [np.nan] for d in data], tick_labels=names, showfliers=True)
            ax[k].set_ylabel(lab)
            if key == "time":
                ax[k].set_yscale("log")
        for a in ax:
            a.set_xticks(range(1, len(names) + 1))
            a.set_xticklabels(names, rotation=35, ha="right", fontsize=8)
        n_runs = max(len(planners[n]["success"]) for n in names)
        fig.suptitle(f"{exp}: {n_runs} runs per planner")
        fig.tight_layout()
        files += save_figure(fig, out / f"{db.stem}_{slug(exp)}")
    if rep:
        fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
        names = list(rep)
        with_path = [1e3 * rep[n]["latency"][np.isfinite(rep[n]["latency"]) & (rep[n]["feasible"] == 1)] for n in names]
        ax[0].boxplot([a if len(a) else [np.nan] for a in with_path], tick_labels=names)
        ax[0].axhline(1e3 * LATENCY_S, color="tab:red", ls="--", label="paper: 30 ms")
        ax[0].set_ylabel("latency, steps with a new path (ms)")
        ax[0].set_yscale("log")
        ax[0].legend()
        for n in names:
            d = rep[n]
            steps = np.unique(d["step"])
            med = [np.nanmedian(d["latency"][d["step"] == s]) for s in steps]
            ax[1].plot(steps, 1e3 * np.asarray(med), label=n)
        ax[1].set_xlabel("step (5 ms)")
        ax[1].set_ylabel("median call time over runs (ms)")
        ax[1].set_yscale("log")
        ax[1].legend()
        fig.suptitle(f"{db.stem}: replanning latency, scene update -> new valid path")
        fig.tight_layout()
        files += save_figure(fig, out / f"{db.stem}_replanning")
    md = out / f"{db.stem}.md"
    md.write_text(table_markdown(db))
    files.append(md)
    return files

