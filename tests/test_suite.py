"""Problem suites: generation (rules, files, resume), the scene format round trip, and a suite benchmark
through the whole pipeline (config -> ompl.tools.Benchmark -> database -> figures)."""
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from ompl_handnet.planning.scenefile import Motion, load_scene, save_scene
from ompl_handnet.suite import FAMILIES, check_candidate, generate_suite, load_index, shipped_suites, suite_path


def test_every_family_draws_problems_of_its_kind(gt):
    for name, fam in FAMILIES.items():
        for k in range(20):
            p = fam.draw(np.random.default_rng([5, k]), gt.hand)
            assert p.start.shape == (16,) and p.goal.shape == (16,) and p.d_safe == 0.005
            assert gt.hand.within_limits(np.stack([p.start, p.goal])).all()
            assert len(p.joints or p.start) == fam.dim and not p.scene.empty
            if p.joints is not None:  # the inactive joints stay where they are
                fixed = np.setdiff1d(np.arange(16), p.joints)
                np.testing.assert_array_equal(p.start[fixed], p.goal[fixed])
            assert (p.motion is not None) == (name == "dynamic16")
            if p.motion is not None:
                assert p.motion.speed() <= 0.2 + 1e-9


def test_scene_round_trip_with_tracks(tmp_path):
    p = load_scene("16d_static", validate=False)
    n = len(p.scene)
    p.motion = Motion(0.005, np.tile([0.05, 0.0, 0.0], (n, 1)), np.tile([0.0, 0.01, 0.0], (n, 1)), np.full(n, 0.5),
                      np.linspace(0, 1, n), 200)
    p.extra["suite"] = {"family": "fist16", "seed": 3, "index": 7, "exact_baseline_s": 1.25, "exact_baseline_planner": "RRTConnect"}
    f = save_scene(p, tmp_path / "p.toml")
    q = load_scene(f, validate=False)
    for k in (0, 13, 199):
        np.testing.assert_allclose(q.scene_at(k).points, p.scene_at(k).points, atol=1e-9)
    assert q.extra["suite"] == p.extra["suite"] and q.motion.horizon_steps == 200
    bad = f.read_text().replace("[suite]", "[suite]\nfamliy = 'x'")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(ValueError, match="famliy"):
        load_scene(tmp_path / "bad.toml", validate=False)


def test_generate_is_resumable_and_checked(tmp_path, gt):
    out = tmp_path / "f2"
    index = generate_suite("finger2", 2, 4, out, workers=1, baseline_limit=2.0, progress=False)
    idx = load_index(index.parent)
    assert idx["family"] == "finger2" and idx["n"] == 2 and len(idx["problems"]) == 2
    first = (out / "problem_0000.toml").read_text()
    for rec in idx["problems"]:
        p = load_scene(rec["path"], validate=True, groundtruth=gt)  # start/goal free, straight line not
        assert check_candidate(p, gt) is None and 0 < p.extra["suite"]["exact_baseline_s"] <= 2.0
    (out / "problem_0001.toml").unlink()
    generate_suite("finger2", 2, 4, out, workers=1, baseline_limit=2.0, progress=False)  # resumes: only problem 1
    assert (out / "problem_0000.toml").read_text() == first
    assert load_scene(out / "problem_0001.toml", validate=False).extra["suite"]["index"] == 1
    with pytest.raises(ValueError, match="another suite"):
        generate_suite("finger2", 2, 5, out, workers=1, progress=False)
    with pytest.raises(ValueError, match="unknown family"):
        generate_suite("fist17", 2, 0, tmp_path / "x", progress=False)


def test_suite_paths():
    assert set(shipped_suites()) >= {f"{f}/test" for f in FAMILIES}  # the reporting split of every family
    assert set(shipped_suites()) >= {f"{f}/train" for f in FAMILIES}  # the splits parameters are chosen on
    for s in shipped_suites():
        idx = load_index(suite_path(s))
        assert idx["n"] >= 50 and len(idx["problems"]) == idx["n"], s
    with pytest.raises(ValueError, match="shipped suite"):
        suite_path("nope/test")


def test_suite_benchmark_short_form(tmp_path):
    """Two problems of a shipped suite through ompl.tools.Benchmark into one database, and the suite figures."""
    from ompl_handnet.benchmark import load_config, plot_database, run_benchmark

    cfg = tmp_path / "s.cfg"
    cfg.write_text("[problem]\nname = suite_short\nsuite = fist16/test\nproblems = 2\n\n[benchmark]\ntime_limit = 0.5\n"
                   "run_count = 1\nsimplify = true\n\n[planner]\nDynamicPRMstar =\nRRTConnect =\n")
    r = run_benchmark(load_config(cfg), out=tmp_path / "out", quiet=True)
    con = sqlite3.connect(r["db"])
    exps = con.execute("SELECT name, family, exact_baseline_s FROM experiments").fetchall()
    assert len(exps) == 2 and all(f == "fist16" and b > 0 for _, f, b in exps)
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 4
    bad = con.execute("SELECT COUNT(*) FROM runs WHERE verified_success = 1 AND exact_collision_free IS NOT 1").fetchone()[0]
    assert bad == 0
    con.close()
    files = plot_database(r["db"], tmp_path / "fig")
    assert {f.name for f in files} >= {"suite_short_suite.png", "suite_short.md"}
    assert "| fist16 | DynamicPRMstar |" in (tmp_path / "fig" / "suite_short.md").read_text()
