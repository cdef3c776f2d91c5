"""Online behaviour: budgets never end a solve early, the evasive command when no path is known, and
the one online step of both paper planners."""
import numpy as np
import pytest
from ompl import base as ob

import ompl_handnet.planning as planning
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import Scene
from ompl_handnet.planning.ds import evasive_velocity
from ompl_handnet.planning.problems import middle_finger_2d, open_hand_to_fist


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def _setup(hand, model, problem):
    ss, space, chk = planning.make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe,
                                         problem.joints, model, 0.03)
    return ss, ss.getSpaceInformation(), space, chk


@pytest.mark.parametrize("name, budget", [("DSRRTstar", "i_max"), ("DynamicPRMstar", "max_samples")])
def test_a_budget_never_ends_a_solve(hand, model, name, budget):
    """With a tiny budget the planner keeps going (the budget grows) until it solves or time is up."""
    p = open_hand_to_fist()
    ss, si, space, chk = _setup(hand, model, p)
    planner = planning.make_planner(name, si, seed=3, **{budget: 20, "n_samples" if name == "DynamicPRMstar" else "batch": 16})
    ss.setPlanner(planner)
    status = ss.solve(3.0)
    assert planner.counters.get("budget_growths", 0) >= 1
    assert status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION or planner.counters["time_s"] >= 2.5


def test_evasive_command_pushes_away_from_an_arriving_obstacle(hand, model):
    p = middle_finger_2d()
    ss, si, space, chk = _setup(hand, model, p)
    s = space.from_full(p.start)
    far = Scene(np.array([[0.3, 0.3, 0.3]]), 0.005, t=0.0)
    chk.set_scene(far)
    np.testing.assert_array_equal(evasive_velocity(s[None], chk)[0], 0.0)  # nothing near: stay
    tip = hand.fk(p.start, ["link_7.0_tip"])[0, :3, 3]
    sc = Scene(tip[None] + [[0.0, 0.0, 0.03]], 0.005, t=0.0)
    sc.set_points(tip[None] + [[0.0, 0.0, 0.021]], t=0.05)  # 0.18 m/s towards the fingertip
    chk.set_scene(sc)
    d0 = chk.distances(s[None])[0]
    v = evasive_velocity(s[None], chk)[0]
    assert np.linalg.norm(v) > 0 and np.abs(v).max() <= 7.0 + 1e-9  # the Allegro's joint velocity limits
    assert np.linalg.norm(evasive_velocity(s[None], chk, max_speed=2.0)[0]) <= 2.0 + 1e-9
    _, g = chk.distances_and_gradients(s[None])
    assert float(g[0] @ v) > 0  # the hand moves so that the distance grows
    assert d0 < p.d_safe + 0.01  # near: inside the band, the command pushes out


@pytest.mark.parametrize("name", ["DSRRTstar", "DynamicPRMstar"])
def test_online_step_of_both_paper_planners(hand, model, gt, name):
    """step() returns a path and a waypoint; when the goal is blocked, a (safe) command without a path."""
    p = middle_finger_2d()
    ss, si, space, chk = _setup(hand, model, p)
    planner = planning.make_planner(name, si, seed=1)
    ss.setPlanner(planner)
    assert ss.solve(20.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION  # ~0.2 s on an idle machine
    s = space.from_full(p.start)
    r = planner.step(s, p.scene, dt=0.005)
    assert r.feasible and r.path is not None and r.waypoint.shape == s.shape
    assert np.linalg.norm(r.waypoint - s) <= 4.0 * 0.005 + 1e-9
    goal_tip = hand.fk(p.goal, ["link_7.0_tip"])[0, :3, 3]
    blocked = Scene(np.vstack([p.scene.points, goal_tip]), np.r_[p.scene.radii, 0.01], t=0.0)  # a sphere on the goal
    r = planner.step(s, blocked, dt=0.005)
    assert not r.feasible and r.path is None
    assert chk.valid(r.waypoint[None])[0]
