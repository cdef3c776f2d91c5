"""Benchmark pipeline: config -> ompl.tools.Benchmark -> OMPL log -> SQLite (ompl_benchmark_statistics) -> plots.

Every shipped config runs in a short form (2 runs, short limits), so the whole pipeline stays whole.
"""
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

CONFIGS = sorted((Path(__file__).parents[1] / "benchmarks" / "configs").glob("*.cfg"))
# the suite and checker configs share one code path each: the moving suite (a static one runs in
# tests/test_suite.py) and the 2-D checker comparison run in the short form; every config is loaded
# (test_every_config_loads). The refined checker's config is not run: its exact checks overrun short limits
# by minutes (tests/test_ompl_integration.py runs that checker through OMPL)
RUN = [c for c in CONFIGS if not c.stem.startswith(("suite_", "checkers_", "refined_"))
       or c.stem in ("suite_dynamic16", "checkers_2d")]


def test_every_config_loads():
    from ompl_handnet.benchmark import load_config

    for c in CONFIGS:
        cfg = load_config(c)
        assert cfg.planners and (cfg.scene or cfg.suite), c


def cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "ompl_handnet.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("config", RUN, ids=[c.stem for c in RUN])
def test_config_short_form(tmp_path, config, run_cli):
    from ompl_handnet.benchmark import load_config

    # a suite's short form: 1 problem (of the moving suite: its replanning harness runs too), 1 run
    suite = ["--problems", 1] if load_config(config).suite else []
    runs = 2 if config.stem == "2d_static" else 1  # the run loop once with two runs; one run elsewhere (CI time)
    # in this process (an interpreter start-up costs ~5 s; test_bad_configs_name_the_line runs the command as a user does)
    rc, err = run_cli("benchmark", config, "--runs", runs, "--time-limit", 0.5, "--steps", 4, "--out", tmp_path,
                      "--quiet", *suite)
    assert rc == 0, err
    db = tmp_path / f"{config.stem}.db"
    logs = tmp_path / f"{config.stem}_logs" if suite else tmp_path  # a suite: one OMPL log per problem, in a folder
    n_logs = len(list(logs.glob("*.log")))
    assert db.exists() and (n_logs >= 1 if suite else (logs / f"{config.stem}.log").exists())
    assert not list(tmp_path.glob(".partial-*"))
    con = sqlite3.connect(db)
    if suite:  # one log per experiment (problem and checker)
        assert n_logs == con.execute("SELECT COUNT(*) FROM experiments").fetchone()[0]
    cols = {c[1] for c in con.execute("PRAGMA table_info(runs)")}
    assert {"exact_collision_free", "verified_success", "model_queries", "time", "status"} <= cols
    n_problems = 1  # one experiment per problem (and checker)
    pairs = con.execute("SELECT COUNT(*) FROM (SELECT DISTINCT experimentid, plannerid FROM runs)").fetchone()[0]
    n_entries = sum(1 for line in config.read_text().split("[planner]")[1].splitlines()
                    if "=" in line.split(";")[0] and not line.lstrip().startswith("#"))
    assert pairs == n_entries * n_problems  # every planner entry ran on every problem
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == runs * pairs
    # a verified success is an exact solution whose path is collision-free on the exact geometry
    bad = con.execute("SELECT COUNT(*) FROM runs WHERE verified_success = 1 AND (exact_collision_free IS NOT 1)").fetchone()[0]
    assert bad == 0
    settings = dict(con.execute("SELECT name, settings FROM plannerConfigs").fetchall())
    ds = [s for n, s in settings.items() if n.endswith("DSRRTstar")]
    assert not ds or "alpha2" in ds[0]
    if "dynamic" in config.stem:
        n = con.execute("SELECT COUNT(*) FROM replanning").fetchone()[0]
        assert n == 2 * runs * 4 * n_problems  # two planners, four steps
    con.close()
    rc, err = run_cli("plot", db, "--out", tmp_path)
    assert rc == 0, err
    assert (tmp_path / f"{config.stem}.md").read_text().count("|") > 10
    assert list(tmp_path.glob(f"{config.stem}_*.png"))


def test_bad_configs_name_the_line(tmp_path, run_cli):
    good = (CONFIGS[0]).read_text()
    cases = {
        "unknown planner": (good + "\nNoSuchPlanner =\n", "unknown planner 'NoSuchPlanner'"),
        "bad number": (good.replace("time_limit = 5.0", "time_limit = fast"), "time_limit must be a number"),
        "unknown key": (good.replace("[benchmark]", "[benchmark]\ntimelimit = 3"), "unknown key 'timelimit'"),
        "bad parameter": (good + "\nRRTConnect.x = rnage=0.5\n", "has no parameters ['rnage']"),
        "no scene": (good.replace("scene = ", "scenery = "), "unknown key 'scenery'"),
    }
    for name, (text, msg) in cases.items():  # in this process (each interpreter start-up costs ~5 s)
        f = tmp_path / f"{name.replace(' ', '_')}.cfg"
        f.write_text(text)
        rc, err = run_cli("benchmark", f, "--out", tmp_path / "out")
        assert rc == 2, (name, err)
        assert msg in err and f"{f}:" in err, (name, err)
        assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    r = cli("benchmark", tmp_path / "missing.cfg")  # and once as a user runs it
    assert r.returncode == 2 and "cannot read" in r.stderr


def test_scene_files_validate(tmp_path):
    from ompl_handnet.planning.scenefile import load_scene, scene_names

    assert {"2d_static", "16d_static", "2d_dynamic", "16d_dynamic", "8d_regrasp"} <= set(scene_names())
    p = load_scene("2d_dynamic", validate=False)
    assert p.motion is not None and abs(p.scene_at(10).points[0, 0] - p.scene.points[0, 0] - 0.018 * __import__("math").sin(0.5)) < 1e-12
    text = (Path(load_scene("2d_static", validate=False).extra["file"])).read_text()
    f = tmp_path / "s.toml"
    f.write_text(text.replace("goal = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.25,", "goal = [0.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.0,"))
    with pytest.raises(ValueError, match="straight line from start to goal is collision-free"):
        load_scene(f)
    f.write_text(text.replace("radius = 0.008", "radius = 0.008\ncolour = 'red'"))
    with pytest.raises(ValueError, match="unknown keys \\['colour'\\]"):
        load_scene(f)
    f.write_text(text.replace("center = [0.075, 0.0, 0.109]", "center = [0.0, 0.0, 0.05]"))
    with pytest.raises(ValueError, match="start is not collision-free"):
        load_scene(f)
