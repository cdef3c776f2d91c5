"""Bad input files and arguments (issue 12): problem files, scene files, benchmark configs, benchmark
databases and the CLI's arguments. Every error is a ValueError (CLI: exit status 2, one line
``ompl-handnet: error: ...``) naming the file (and the line or key); nothing is run or written first.
"""
import json
import sqlite3
from pathlib import Path

import pytest

from ompl_handnet import cli
from ompl_handnet.benchmark import load_config, run_benchmark
from ompl_handnet.planning.scenefile import load_problem_file, load_scene

ROOT = Path(__file__).parents[1]
CFG = ROOT / "benchmarks" / "configs" / "2d_static.cfg"
START = [0.0] * 12 + [0.5, 0.0, 0.0, 0.0]
GOAL = [0.0] * 5 + [1.0, 0.25] + [0.0] * 5 + [0.5, 0.0, 0.0, 0.0]
GOOD = {"start": START, "goal": GOAL, "obstacles": {"points": [[0.075, 0.0, 0.109]], "radii": [0.008]},
        "joints": ["joint_5.0", 6], "d_safe": 0.005}


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("ompl-handnet: error: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------- problem files (ompl-handnet plan FILE)
def test_problem_file_loads(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(GOOD))
    p = load_problem_file(f)
    assert p.joints == [5, 6] and p.scene.points.shape == (1, 3) and p.d_safe == 0.005 and p.name == "p"
    f.write_text(json.dumps({"start": START, "goal": START}))
    assert load_problem_file(f).scene.empty


PROBLEM_CASES = {
    "misspelt obstacle key": ({"obstacles": {"pts": [[0, 0, 0]]}}, "unknown keys ['pts']"),
    "obstacles as a list": ({"obstacles": [[0, 0, 0]]}, "'obstacles' must be an object"),
    "unknown top key": ({"obstacle": {}}, "unknown keys ['obstacle']"),
    "short start": ({"start": [0.0] * 3}, "'start' must have shape (16,), got (3,)"),
    "goal not numbers": ({"goal": ["a"] * 16}, "'goal' must be numbers"),
    "goal NaN": ({"goal": [float("nan")] * 16}, "'goal' contains NaN or inf"),
    "start outside limits": ({"start": [9.0] * 16}, "start is outside the joint limits"),
    "negative d_safe": ({"d_safe": -0.001}, "'d_safe' must be a finite non-negative number"),
    "inf d_safe": ({"d_safe": float("inf")}, "'d_safe' must be a finite non-negative number"),
    "d_safe as a string": ({"d_safe": "5mm"}, "'d_safe' must be a finite non-negative number"),
    "joints as a string": ({"joints": "joint_5.0"}, "'joints' must be a non-empty list"),
    "unknown joint": ({"joints": ["nope"]}, "'nope' is not a joint of allegro_left"),
    "joint index out of range": ({"joints": [16]}, "16 is not a joint of allegro_left"),
    "joint twice": ({"joints": [5, "joint_5.0"]}, "lists a joint twice"),
    "inactive joints differ": ({"joints": [5]}, "start and goal differ in joints that are not active"),
    "negative radius": ({"obstacles": {"points": [[0, 0, 0]], "radii": -1}}, "'radii' must be a finite non-negative"),
    "radii shape": ({"obstacles": {"points": [[0, 0, 0]], "radii": [0.1, 0.2]}}, "'radii' must have shape (1,)"),
    "points shape": ({"obstacles": {"points": [0, 0, 0]}}, "'points' must have shape (N, 3)"),
}


@pytest.mark.parametrize("case", PROBLEM_CASES, ids=list(PROBLEM_CASES))
def test_problem_file_errors_name_the_file_and_key(tmp_path, case):
    change, msg = PROBLEM_CASES[case]
    f = tmp_path / "problem.json"
    f.write_text(json.dumps({**GOOD, **change}))
    with pytest.raises(ValueError) as e:
        load_problem_file(f)
    assert msg in str(e.value) and str(f) in str(e.value)


def test_plan_cli_rejects_bad_problem_files(tmp_path, run_cli):
    cases = {"typo.json": json.dumps({**GOOD, "obstacles": {"pts": [[0, 0, 0]]}}),
             "list.json": "[1, 2, 3]", "broken.json": '{"start": [1,\n 2,,]}'}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        rc, err = run_cli("plan", tmp_path / name)
        assert rc == 2 and str(tmp_path / name) in one_error_line(err), (name, err)
    assert f"{tmp_path / 'broken.json'}:2: not valid JSON" in err
    (tmp_path / "twice.json").write_text('{"start": %s, "goal": %s, "d_safe": 0.005, "d_safe": 0.0}' % (START, GOAL))
    with pytest.raises(ValueError, match="keys given twice: \\['d_safe'\\]"):
        load_problem_file(tmp_path / "twice.json")
    rc, err = run_cli("plan", tmp_path / "missing.json")
    assert rc == 2 and "cannot read problem file" in one_error_line(err) and "missing.json" in err


# ---------------------------------------------------------------- scene files (TOML)
def _scene_text() -> str:
    return Path(load_scene("2d_static", validate=False).extra["file"]).read_text()


SCENE_CASES = {
    "unknown top key": (lambda t: t + "\ncolor = 'red'\n", "unknown keys ['color']"),
    "hand not a string": (lambda t: t.replace('hand = "allegro_left"', "hand = 3"), "'hand' must be a hand name"),
    "unknown hand": (lambda t: t.replace('hand = "allegro_left"', "hand = 'nope'"), "'hand': unknown hand 'nope'"),
    "name not a string": (lambda t: t.replace('name = "2d_static"', "name = 3"), "'name' must be a string"),
    "joints not a list": (lambda t: t.replace('joints = ["joint_5.0", "joint_6.0"]', 'joints = "joint_5.0"'),
                          "'joints' must be a non-empty list"),
    "joint unknown": (lambda t: t.replace('joints = ["joint_5.0", "joint_6.0"]', 'joints = ["joint_5.0", 3.5]'),
                      "3.5 is not a joint of allegro_left"),
    "obstacle as a table": (lambda t: t.replace("[[obstacle]]", "[obstacle]"), "'obstacle' must be an array of tables"),
    "motion not a table": (lambda t: "motion = 3\n" + t, "[motion]: must be a table"),
    "d_safe NaN": (lambda t: t.replace("d_safe = 0.005", "d_safe = nan"), "'d_safe' must be a finite non-negative"),
}


@pytest.mark.parametrize("case", SCENE_CASES, ids=list(SCENE_CASES))
def test_scene_file_errors_name_the_file_and_key(tmp_path, case):
    edit, msg = SCENE_CASES[case]
    text = _scene_text()
    for s in ('name = "2d_static"', "d_safe = 0.005", 'joints = ["joint_5.0", "joint_6.0"]', "[[obstacle]]", 'hand = "allegro_left"'):
        assert s in text
    f = tmp_path / "scene.toml"
    f.write_text(edit(text))
    with pytest.raises(ValueError) as e:
        load_scene(f, validate=False)
    assert msg in str(e.value) and str(f) in str(e.value), str(e.value)


def test_scene_obstacle_and_motion_values(tmp_path):
    f = tmp_path / "scene.toml"
    base = _scene_text()
    for extra, msg in [("[[obstacle]]\ntype = 'capsule'\np0 = [0, 0, 0]\np1 = [0, 0, 0.1]\nradius = 0.01\nn = 2.5\n",
                        "'n' must be an integer >= 2"),
                       ("[[obstacle]]\ntype = 'mesh'\nfile = 3\n", "'file' must be a mesh file name"),
                       ("[motion]\ntype = 'sinusoid'\ndirection = [1, 0, 0]\namplitude = 0.01\nsteps_per_radian = 20\ndt = 0\n",
                        "'dt' must be a finite positive number")]:
        f.write_text(base + "\n" + extra)
        with pytest.raises(ValueError) as e:
            load_scene(f, validate=False)
        assert msg in str(e.value) and str(f) in str(e.value), str(e.value)


# ---------------------------------------------------------------- undecodable files
@pytest.mark.parametrize("data", [b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", b"name = caf\xe9\n", b"\x00\x00\x00"],
                         ids=["binary", "latin-1", "nul"])
def test_undecodable_files_are_named(tmp_path, data, run_cli):
    for suffix, load, what in ((".cfg", load_config, "benchmark config"), (".toml", lambda f: load_scene(f, validate=False), "scene file"),
                               (".json", load_problem_file, "problem file")):
        f = tmp_path / f"bad{suffix}"
        f.write_bytes(data)
        with pytest.raises(ValueError) as e:
            load(f)
        assert f"cannot read {what} {f}" in str(e.value), str(e.value)
    rc, err = run_cli("benchmark", tmp_path / "bad.cfg")
    assert rc == 2 and str(tmp_path / "bad.cfg") in one_error_line(err)


# ---------------------------------------------------------------- benchmark configs
CONFIG_CASES = {  # added line -> message (the line is the last line)
    "DSRRTstar.x = dq_u=abc": "DSRRTstar parameter 'dq_u' must be a number, got 'abc'",
    "DSRRTstar.x = i_max=2.5": "DSRRTstar parameter 'i_max' must be an integer, got 2.5",
    "DSRRTstar.x = dq_u=nan": "DSRRTstar parameter 'dq_u' must be finite, got nan",
    "DSRRTstar.x = dq_u=1e999": "DSRRTstar parameter 'dq_u' must be finite",
    "DynamicPRMstar.x = n_samples=True": "DynamicPRMstar parameter 'n_samples' must be an integer, got True",
    "ILQR.x = seed=-3": "ILQR parameter 'seed' must be >= 0, got -3",
    "RRTConnect.x = range=abc": "RRTConnect parameter range=abc: must be a number (setRange takes a float)",
    "RRTstar.x = delayCC=2": "delayCC=2: must be True or False",
    "RRTstar.x = name=foo": "setName does not take one number or boolean",
    "PRMstar.x = maxNearestNeighbors=5": "PRMstar rejects its parameters maxNearestNeighbors=5",
    "RRTConnect.x = range=1 range=2": "parameter 'range' is given twice",
    "RRTConnect.x = =3": "planner parameters are key=value pairs",
}


def test_config_parameter_errors_name_the_line(tmp_path):
    good = CFG.read_text()
    f = tmp_path / "c.cfg"
    for line, msg in CONFIG_CASES.items():
        text = good.rstrip("\n") + "\n" + line + "\n"
        f.write_text(text)
        with pytest.raises(ValueError) as e:
            load_config(f)
        assert f"{f}:{len(text.splitlines())}: " in str(e.value) and msg in str(e.value), (line, str(e.value))
    f.write_text(good + "\nDSRRTstar.a = dq_u=1 i_max=10 seed=3\nRRTstar.b = range=0.3 delayCC=false checker=exact\n")
    cfg = load_config(f)
    assert cfg.planners[-2].params == {"dq_u": 1, "i_max": 10, "seed": 3}
    assert cfg.planners[-1].params == {"range": 0.3, "delayCC": False} and cfg.planners[-1].checker == "exact"


def test_config_value_errors_name_the_line(tmp_path):
    good = CFG.read_text()
    f = tmp_path / "c.cfg"
    for old, new, msg in [("time_limit = 5.0", "time_limit = inf", "time_limit must be a finite number"),
                          ("time_limit = 5.0", "time_limit = 0", "time_limit must be > 0"),
                          ("run_count = 20", "run_count = 0", "run_count must be >= 1"),
                          ("resolution = 0.03", "resolution = nan", "resolution must be a finite number"),
                          ("scene = 2d_static", "scene = nope", "unknown scene 'nope'"),
                          ("scene = 2d_static", "scene = nope.toml", "nope.toml does not exist"),
                          ("[planner]", "[planner]\n[planner]", "section [planner] appears twice"),
                          ("DSRRTstar =", "DSRRTstar =\nDSRRTstar = dq_u=1", "'DSRRTstar' appears twice in [planner]"),
                          ("[problem]", "[problem]\nthis is not ini", "cannot parse 'this is not ini'")]:
        assert old in good
        text = good.replace(old, new)
        f.write_text(text)
        with pytest.raises(ValueError) as e:
            load_config(f)
        line = max(n for n, s in enumerate(text.splitlines(), 1) if s.startswith(new.splitlines()[-1]))
        assert msg in str(e.value) and f"{f}:{line}: " in str(e.value), str(e.value)


# ---------------------------------------------------------------- benchmark overrides
def test_benchmark_overrides_are_checked(tmp_path, run_cli):
    for args, msg in [(("--runs", "0"), "--runs: must be an integer >= 1"),
                      (("--time-limit", "nan"), "--time-limit: must be a finite number > 0"),
                      (("--time-limit", "0"), "--time-limit: must be a finite number > 0"),
                      (("--time-limit=-inf",), "--time-limit: must be a finite number > 0"),
                      (("--steps", "0"), "--steps: must be an integer >= 1")]:
        rc, err = run_cli("benchmark", CFG, "--out", tmp_path / "out", *args)
        assert rc == 2 and msg in one_error_line(err), err
    cfg = load_config(CFG)
    for kw, msg in [({"runs": 0}, "runs must be an integer >= 1"), ({"runs": 1.5}, "runs must be an integer"),
                    ({"time_limit": float("nan")}, "time limit must be a finite number"),
                    ({"time_limit": 0}, "time limit must be a finite number"), ({"steps": 0}, "steps must be")]:
        with pytest.raises(ValueError, match=msg):
            run_benchmark(cfg, out=tmp_path / "out", **kw)
    assert not (tmp_path / "out").exists()


def test_benchmark_fails_when_a_planner_crashes_in_every_run(tmp_path, run_cli, monkeypatch):
    from ompl_handnet.planning.planners import DSRRTstar

    def broken(self, *a, **k):
        raise RuntimeError("planner bug")

    monkeypatch.setattr(DSRRTstar, "_solve", broken)
    f = tmp_path / "crash.cfg"
    f.write_text("[problem]\nname = crash\nscene = 2d_static\n[benchmark]\ntime_limit = 0.2\nrun_count = 2\n"
                 "[planner]\nDSRRTstar =\nRRTConnect =\n")
    rc, err = run_cli("benchmark", f, "--out", tmp_path / "out", "--quiet")
    assert rc == 1, err
    assert "ompl-handnet: error: planner crash/DSRRTstar crashed in 2 of 2 runs" in err and "crash.log" in err
    assert "RRTConnect crashed" not in err
    assert (tmp_path / "out" / "crash.db").exists()


# ---------------------------------------------------------------- plot inputs
def test_plot_rejects_files_that_are_not_benchmark_databases(tmp_path, run_cli):
    (tmp_path / "empty.db").write_bytes(b"")
    (tmp_path / "run.log").write_text("ompl version 2.0\nExperiment x\n")
    (tmp_path / "garbage.db").write_bytes(b"\x00\x01not sqlite at all" * 10)
    con = sqlite3.connect(tmp_path / "other.db")
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    (tmp_path / "folder.db").mkdir()
    cases = {"missing.db": "no such file", "empty.db": "an empty file", "run.log": "an OMPL log",
             "garbage.db": "not an SQLite file", "other.db": "no experiments, plannerConfigs, runs table",
             "folder.db": "it is a folder"}
    for name, msg in cases.items():
        out = tmp_path / f"out_{name}"
        rc, err = run_cli("plot", tmp_path / name, "--out", out)
        line = one_error_line(err)
        assert rc == 2 and str(tmp_path / name) in line and msg in line, (name, err)
        assert not out.exists(), name
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("out")) == []
    assert not (tmp_path / "missing.db").exists()


# ---------------------------------------------------------------- every subcommand's bad arguments
BAD_ARGS = [
    (["dataset", "self", "--n", "0"], "--n: must be an integer >= 1"),
    (["dataset", "self", "--n", "10", "--balance", "nan"], "--balance: must be a finite number"),
    (["dataset", "self", "--n", "10", "--balance", "1.5"], "--balance: must be a finite number >= 0 and <= 1"),
    (["dataset", "self", "--n", "10", "--workers", "-1"], "--workers: must be an integer >= 0"),
    (["train", "self", "--data", "x", "--epochs", "0"], "--epochs: must be an integer >= 1"),
    (["train", "self", "--data", "x", "--lr", "inf"], "--lr: must be a finite number > 0"),
    (["train", "self", "--data", "x", "--w", "1", "nan", "1"], "--w: must be a finite number >= 0"),
    (["train", "self", "--data", "x", "--hidden", "10", "-3"], "--hidden: must be an integer >= 1"),
    (["train", "self", "--data", "no_such_dataset"], "dataset 'no_such_dataset' not found"),
    (["train", "self", "--data", "x", "--device", "foo"], "--device 'foo' is not a torch device"),
    (["export", "--weights", "/no/such/folder/w.safetensors"], "--weights: '/no/such/folder/w.safetensors': folder"),
    (["export", "--weights", "w.safetensors", "--base", "/no/such.safetensors"], "/no/such.safetensors does not exist"),
    (["export", "--weights", "w.safetensors", "--base", "allegro_lfet"], "no shipped weights for 'allegro_lfet'"),
    (["train", "self", "--data", "x", "--architecture", "pair"], "invalid choice: 'pair'"),
    (["train", "object", "--model", "thumb", "--data", "x", "--architecture", "pairs"],
     "--architecture pairs is for self-collision networks"),
    (["evaluate", "--self-data", "x", "--baseline", "/no/such.safetensors"], "/no/such.safetensors does not exist"),
    (["evaluate", "--self-data", "x", "--object-data", "nope=y"], "unknown object model 'nope'"),
    (["plan", "--time-limit", "nan"], "--time-limit: must be a finite number > 0"),
    (["plan", "--seed", "-1"], "--seed: must be an integer >= 0"),
    (["plan", "--planner", "nope"], "unknown planner 'nope'"),
    (["plan", "--problem", "nope"], "unknown problem 'nope'"),
    (["plan", "--out", "/no/such/folder/p.csv"], "folder /no/such/folder does not exist"),
    (["demo", "--time-limit", "0"], "--time-limit: must be a finite number > 0"),
    (["sim", "rope", "--steps", "-5"], "--steps: must be an integer >= 1"),
    (["sim", "nope"], "invalid choice: 'nope'"),
    (["benchmark", "/no/such.cfg"], "cannot read benchmark config /no/such.cfg: no such file"),
    (["info", "nope"], "unknown hand 'nope'"),
    (["nope"], "invalid choice: 'nope'"),
    ([], "the following arguments are required: command"),
]


@pytest.mark.parametrize("argv,msg", BAD_ARGS, ids=[" ".join(a[:3]) or "none" for a, _ in BAD_ARGS])
def test_bad_arguments_exit_2_with_one_line(argv, msg, run_cli):
    rc, err = run_cli(*argv)
    assert rc == 2 and msg in one_error_line(err), err


def test_output_paths_that_are_files(tmp_path, run_cli):
    f = tmp_path / "file"
    f.write_text("x")
    for argv in (["demo", "--out", f], ["sim", "rope", "--out", f], ["benchmark", CFG, "--out", f],
                 ["plot", "x.db", "--out", f], ["evaluate", "--self-data", "x", "--out", f / "sub"]):
        rc, err = run_cli(*argv)
        assert rc == 2 and "is not a folder" in one_error_line(err), err


def test_keyboard_interrupt_exits_130(monkeypatch, run_cli):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_info", interrupted)
    rc, err = run_cli("info")
    assert rc == 130 and err.strip() == "ompl-handnet: interrupted"


def test_benchmark_task_settings_are_checked(tmp_path, run_cli):
    """run_block, split and the backend flags: bad values are named before anything runs."""
    cfg = Path(__file__).parents[1] / "benchmarks" / "configs" / "2d_static.cfg"
    for bad in (0, -1, 1.5, float("nan"), True, "two"):
        with pytest.raises(ValueError, match="run_block"):
            run_benchmark(cfg, run_block=bad, out=tmp_path)
    with pytest.raises(ValueError, match="split must be one of 'experiment', 'planner'"):
        run_benchmark(cfg, split="planners", out=tmp_path)
    for argv in (["--backend", "rey"], ["--run-block", "0"], ["--split", "run"], ["--workers", "-1"]):
        code, err = run_cli("benchmark", cfg, "--out", tmp_path, *argv)
        assert code == 2 and argv[0] in err, (argv, err)
    code, err = run_cli("benchmark", cfg, "--out", tmp_path, "--address", "10.0.0.1:6379")
    assert code == 2 and "--address is for the ray backend" in err
    assert not list(tmp_path.iterdir())  # nothing written
