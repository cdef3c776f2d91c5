"""Our planners as OMPL planners: registry, og namespace, solving, verification, CRASH on errors."""
import numpy as np
import pytest
from ompl import base as ob
from ompl import geometric as og

import ompl_handnet.planning as planning
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import BatchMotionValidator, HandValidityChecker, Scene, make_space, verify_path
from ompl_handnet.planning.problems import middle_finger_2d, open_hand_to_fist


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def simple_setup(hand, model, problem, resolution=0.03):
    space = make_space(hand, joints=problem.joints, fixed=problem.start, resolution=resolution)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    ss.setStateValidityChecker(chk)
    si.setMotionValidator(BatchMotionValidator(si, chk))
    ss.setStartAndGoalStates(space.new_state(si, space.from_full(problem.start)),
                             space.new_state(si, space.from_full(problem.goal)), 1e-3)
    return ss, si, space, chk


def test_registry_and_namespace():
    names = planning.planner_names()
    for n in ("DSRRTstar", "PRRTstar", "VariableStepRRTstar", "RRTstar", "PRMstar", "RRTConnect"):
        assert n in names
    assert og.DSRRTstar is planning.planners.DSRRTstar
    with pytest.raises(ValueError, match="unknown planner"):
        planning.make_planner("NoSuchPlanner", None)


@pytest.mark.parametrize("name", ["DSRRTstar", "VariableStepRRTstar", "PRRTstar"])
@pytest.mark.parametrize("problem_fn", [middle_finger_2d, open_hand_to_fist])
def test_planners_solve_and_verify(hand, model, gt, name, problem_fn):
    problem = problem_fn()
    if name != "DSRRTstar" and problem.name == "open_hand_to_fist":
        pytest.skip("the paper's baselines solve 2-17 % of the 16-D runs: not a unit test")
    ss, si, space, chk = simple_setup(hand, model, problem)
    ss.setPlannerAllocator(planning.allocator(name, seed=0))
    status = ss.solve(30.0)
    assert ss.haveExactSolutionPath(), status
    path = og.PathGeometric(ss.getSolutionPath())
    check = verify_path(path, gt, problem.scene, resolution=0.01, space=space)
    assert check.collision_free, check.min_distance
    planner = ss.getPlanner()
    assert planner.counters["nodes"] >= 1
    # reusable after clear()
    ss.clear()
    ss.solve(30.0)
    assert ss.haveExactSolutionPath()


def test_bad_parameters_and_crash(hand, model):
    problem = middle_finger_2d()
    ss, si, space, chk = simple_setup(hand, model, problem)
    with pytest.raises(ValueError, match="no parameters"):
        og.DSRRTstar(si, nodes=3)
    p = og.DSRRTstar(si, seed=0)
    ss.setPlanner(p)

    def boom(*a):
        raise RuntimeError("model failure")

    chk.distances_and_gradients = boom
    status = ss.solve(1.0)
    assert status.getStatus() == ob.PlannerStatus.CRASH


def test_project_to_boundary(hand, model, gt):
    """The paper's sliding: a path through the obstacle is put on its boundary (d_safe = 0)."""
    from ompl_handnet.planning.sliding import project_to_boundary

    problem = middle_finger_2d()
    space = make_space(hand, joints=problem.joints, fixed=problem.start)
    chk = HandValidityChecker(ob.SpaceInformation(space.space), model, problem.scene, 0.0, space=space)
    line = np.linspace(space.from_full(problem.start), space.from_full(problem.goal), 30)
    proj, err = project_to_boundary(line, chk, iterations=30)
    assert err < 5e-4  # learned |d| on the projected waypoints
    moved = np.abs(chk.distances(line)) < 0.015
    exact = gt.min_distance(space.to_full(proj[moved]), problem.scene.points, problem.scene.radii)
    assert moved.sum() >= 8 and np.abs(exact).max() < 2e-3  # on the exact boundary to within 2 mm
    np.testing.assert_array_equal(proj[[0, -1]], line[[0, -1]])


@pytest.mark.parametrize("planner", ["DSRRTstar", "RRTConnect"])
def test_plan_one_call(model, planner):
    from ompl_handnet import plan

    problem = open_hand_to_fist()
    params = {"range": 0.5} if planner == "RRTConnect" else {}
    r = plan(problem.start, problem.goal, problem.scene, planner=planner, time_limit=30.0, seed=1, model=model, **params)
    assert r.solved and r.exact_valid, r.status
    assert r.path.shape[1] == 16 and r.path.shape[0] >= 2
    np.testing.assert_allclose(r.path[0], problem.start)
    np.testing.assert_allclose(r.path[-1], problem.goal, atol=1e-3)
    assert r.length > np.linalg.norm(problem.goal - problem.start) and r.planner == planner


def test_plan_command_line(tmp_path):
    import json
    import subprocess
    import sys

    problem = middle_finger_2d()
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"start": problem.start.tolist(), "goal": problem.goal.tolist(), "joints": problem.joints,
                             "obstacles": {"points": problem.scene.points.tolist(), "radii": problem.scene.radii.tolist()}}))
    out = tmp_path / "path.csv"
    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "plan", str(f), "--seed", "0", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "verified collision-free on the exact geometry True" in r.stdout
    assert np.loadtxt(out, delimiter=",").shape[1] == 16
    bad = tmp_path / "bad.json"
    bad.write_text('{"start": [0, 0]}')
    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "plan", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "missing key 'goal'" in r.stderr
