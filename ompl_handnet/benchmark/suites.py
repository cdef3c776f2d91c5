"""Tables and figures of a suite benchmark database (one experiment per problem and checker).

Per problem the database holds the family and the exact baseline (OMPL RRTConnect with the exact
checker, measured when the problem was generated) as experiment parameters. A run is a success when
it is verified (``verified_success``: an exact solution, collision-free on the exact geometry and
inside the joint limits). Definitions, per planner and family:

- success: successful runs / runs;
- time: median over successful runs of the solve time (the time to the first solution for the
  planners that stop there: ours, RRTConnect);
- speed-up: per problem, exact baseline / median time of its successful runs (a problem without a
  successful run has speed-up 0); the table gives the median over problems. Two baselines: the one
  stored with the problem (measured when it was generated, up to that limit), and — when the config
  has an entry with ``checker=exact`` — that entry in the same run (same machine and load; over the
  problems it solved within the time limit);
- length: median path length of successful runs (after OMPL's simplification when the benchmark
  simplified, ``simplified_solution_length``);
- clearance: median of the smallest exact distance along the path (``min_exact_clearance`` + d_safe, m;
  the exact distances at the states certification evaluated).
"""
from __future__ import annotations

import numpy as np

__all__ = ["is_suite_database", "load_suite_runs", "suite_table_markdown", "plot_suite"]


def is_suite_database(db) -> bool:
    """Whether ``db``'s experiments carry a problem family (a suite benchmark)."""
    from .plot import table_columns, connect_readonly, check_database

    con = connect_readonly(check_database(db))
    try:
        return "family" in table_columns(con, "experiments")
    finally:
        con.close()


def load_suite_runs(db) -> dict:
    """``{(family, planner): dict}`` with per-run arrays ``problem``, ``time``, ``success``, ``length``,
    ``clearance`` and per-problem ``baseline`` (s), over the learned-checker and other experiments
    alike (a planner label says which checker it used)."""
    from .plot import table_columns, connect_readonly, check_database

    con = connect_readonly(check_database(db))
    try:
        cols = table_columns(con, "runs")
        simp = "r.simplified_solution_length" if "simplified_solution_length" in cols else "NULL"
        clr = "r.min_exact_clearance" if "min_exact_clearance" in cols else "NULL"
        rows = con.execute(f"""SELECT e.family, e.scene, e.d_safe, e.exact_baseline_s, p.name, r.time, r.verified_success,
                                      r.solution_length, {simp}, {clr}
                               FROM runs r JOIN experiments e ON r.experimentid = e.id
                               JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY e.id, p.id, r.id""").fetchall()
    finally:
        con.close()
    out: dict = {}
    for fam, problem, d_safe, base, planner, t, ok, length, slen, clear in rows:
        name = planner.removeprefix("geometric_")
        d = out.setdefault((fam, name), {k: [] for k in ("problem", "time", "success", "length", "clearance", "baseline")})
        d["problem"].append(problem)
        d["time"].append(t)
        d["success"].append(bool(ok))
        d["length"].append(np.nan if (slen if slen is not None else length) is None else (slen if slen is not None else length))
        d["clearance"].append(np.nan if clear is None else clear + d_safe)  # the path's smallest exact distance
        d["baseline"].append(base)
    return {k: {f: np.asarray(v, dtype=object if f == "problem" else float) for f, v in d.items()} for k, d in out.items()}


def _per_problem_speedup(d: dict, reference: dict | None = None) -> np.ndarray:
    """Per problem: exact baseline / median successful time (0 without a successful run). The
    baseline is the stored one, or with ``reference`` (the in-run exact entry's runs) its median
    successful time (problems it did not solve are left out)."""
    ref = {}
    if reference is not None:
        for prob in dict.fromkeys(reference["problem"]):
            ok = (reference["problem"] == prob) & (reference["success"] == 1)
            if ok.any():
                ref[prob] = float(np.median(reference["time"][ok]))
    out = []
    for prob in dict.fromkeys(d["problem"]):
        if reference is not None and prob not in ref:
            continue
        m = d["problem"] == prob
        ok = m & (d["success"] == 1)
        base = ref[prob] if reference is not None else d["baseline"][m][0]
        out.append(base / np.median(d["time"][ok]) if ok.any() else 0.0)
    return np.asarray(out)


def _exact_reference(runs: dict, family: str) -> dict | None:
    """The runs of the family's entry with the exact checker (label ending in ``.exact``), if any."""
    keys = [k for k in runs if k[0] == family and k[1].endswith(".exact")]
    return runs[keys[0]] if keys else None


def _fmt(v, f="{:.2f}"):
    return "–" if v is None or not np.isfinite(v) else f.format(v)


def suite_table_markdown(db) -> str:
    """Per family and planner: success, median time, median speed-up vs the exact baseline, median
    length and clearance (definitions in this module's docstring)."""
    runs = load_suite_runs(db)
    lines = ["Success = verified on the exact geometry (collision-free, inside the joint limits). Time: median of "
             "successful runs. Speed-up: per problem, exact RRTConnect baseline / median successful time (0 when "
             "unsolved), median over problems. Length: after simplification where the benchmark simplified.", "",
             "| family | planner | problems | runs | success | median time (s) | median speed-up (stored baseline) | "
             "median speed-up (exact entry, same run) | problems solved in every run | median length (rad) | "
             "median min exact distance (mm) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (fam, name), d in runs.items():
        ref = _exact_reference(runs, fam)
        vs_run = _per_problem_speedup(d, ref) if ref is not None and ref is not d else np.zeros(0)
        ok = d["success"] == 1
        probs = list(dict.fromkeys(d["problem"]))
        every = sum(bool(ok[d["problem"] == p].all()) for p in probs)
        t = np.median(d["time"][ok]) if ok.any() else None
        L = np.nanmedian(d["length"][ok]) if ok.any() else None
        c = 1e3 * np.nanmedian(d["clearance"][ok]) if ok.any() and np.isfinite(d["clearance"][ok]).any() else None
        lines.append(f"| {fam} | {name} | {len(probs)} | {len(ok)} | {ok.mean():.2f} | {_fmt(t, '{:.3f}')} | "
                     f"{_fmt(float(np.median(_per_problem_speedup(d))), '{:.1f}')}× | "
                     f"{f'{np.median(vs_run):.1f}× ({len(vs_run)} problems)' if len(vs_run) else '–'} | "
                     f"{every}/{len(probs)} | {_fmt(L)} | {_fmt(c, '{:.1f}')} |")
    lines.append("")
    from .plot import replanning_markdown

    lines.append(replanning_markdown(db))
    return "\n".join(lines)


def plot_suite(db, out) -> list:
    """``<db>_suite.png/.pdf``: per-family success, ECDF of solve time, speed-up vs the exact baseline,
    path length and minimum exact clearance per planner; and ``<db>.md`` (the table)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plot import save_figure

    db, out = Path(db), Path(out)
    runs = load_suite_runs(db)
    families = list(dict.fromkeys(f for f, _ in runs))
    planners = list(dict.fromkeys(p for _, p in runs))
    colors = {p: plt.cm.tab10(i % 10) for i, p in enumerate(planners)}
    fig, ax = plt.subplots(1, 5, figsize=(22, 4.2))
    w = 0.8 / max(1, len(planners))
    for i, p in enumerate(planners):  # per-family success
        ax[0].bar(np.arange(len(families)) + i * w, [runs[(f, p)]["success"].mean() if (f, p) in runs else 0 for f in families],
                  w, color=colors[p], label=p)
    ax[0].set_xticks(np.arange(len(families)) + w * (len(planners) - 1) / 2)
    ax[0].set_xticklabels(families, rotation=20)
    ax[0].set_ylim(0, 1.05)
    ax[0].set_ylabel("success (verified)")
    ax[0].legend(fontsize=7)
    for p in planners:
        rows = [runs[(f, p)] for f in families if (f, p) in runs]
        t = np.concatenate([np.where(r["success"] == 1, r["time"], np.inf) for r in rows])
        ts = np.sort(t)
        ax[1].step(ts, np.arange(1, len(ts) + 1) / len(ts), where="post", color=colors[p], label=p)
        s = np.sort(np.concatenate([_per_problem_speedup(r) for r in rows]))
        ax[2].step(np.maximum(s, 1e-2), np.arange(1, len(s) + 1) / len(s), where="post", color=colors[p], label=p)
    ax[1].set_xscale("log")
    ax[1].set_xlabel("solve time (s); unsolved runs never reach 1")
    ax[1].set_ylabel("fraction of runs")
    ax[2].set_xscale("log")
    ax[2].axvline(1.0, color="grey", ls=":")
    ax[2].set_xlabel("speed-up vs the stored exact baseline, per problem (unsolved at 0.01)")
    ax[2].set_ylabel("fraction of problems")
    from matplotlib.ticker import NullFormatter

    for a in ax[1:3]:  # a range under a decade labels every minor tick, over each other
        a.xaxis.set_minor_formatter(NullFormatter())
    for k, key, lab, scale in ((3, "length", "path length (rad)", 1.0), (4, "clearance", "min exact distance (mm)", 1e3)):
        data = [np.concatenate([scale * runs[(f, p)][key][runs[(f, p)]["success"] == 1] for f in families if (f, p) in runs])
                for p in planners]
        ax[k].boxplot([d[np.isfinite(d)] if np.isfinite(d).any() else [np.nan] for d in data], tick_labels=planners)
        ax[k].set_ylabel(lab)
        ax[k].set_title("successful runs", fontsize=9)
        ax[k].tick_params(axis="x", labelrotation=35, labelsize=7)
    fig.suptitle(f"{db.stem}: {', '.join(families)} ({len(planners)} planners)")
    fig.tight_layout()
    files = save_figure(fig, out / f"{db.stem}_suite")
    md = out / f"{db.stem}.md"
    md.write_text(suite_table_markdown(db))
    return files + [md]
