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
    for n in ("DSRRTstar", "VariableStepRRTstar", "RRTstar", "PRMstar", "RRTConnect"):
        assert n in names
    assert og.DSRRTstar is planning.planners.DSRRTstar
    with pytest.raises(ValueError, match="unknown planner"):
        planning.make_planner("NoSuchPlanner", None)


@pytest.mark.parametrize("name", ["DSRRTstar", "VariableStepRRTstar"])
@pytest.mark.parametrize("problem_fn", [middle_finger_2d, open_hand_to_fist])
def test_planners_solve_and_verify(hand, model, gt, name, problem_fn):
    problem = problem_fn()
    if name == "VariableStepRRTstar" and problem.name == "open_hand_to_fist":
        pytest.skip("the paper's variable-step RRT* solves 17 % of the 16-D runs: not a unit test")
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
