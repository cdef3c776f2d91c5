"""Online behaviour: budgets never end a solve early, the evasive command when no path is known, and
the one online step of both paper planners."""
import time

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
    t0 = time.perf_counter()
    status = ss.solve(3.0)
    wall = time.perf_counter() - t0  # from before OMPL starts its timer: at least the limit if it ended the solve
    assert planner.counters.get("budget_growths", 0) >= 1
    assert status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION or wall >= 3.0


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


def test_barrier_qp_is_the_penalised_projection():
    """One constraint: the least change of the command that satisfies it; many: the KKT conditions hold."""
    from ompl_handnet.planning.safety import barrier_qp

    g = np.array([0.03, -0.04])
    u = barrier_qp(np.zeros(2), g[None], np.array([0.1]), -np.full(2, 7.0), np.full(2, 7.0), 1e8)
    np.testing.assert_allclose(u, g * 0.1 / (g @ g), rtol=1e-4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        G, b, v = rng.normal(size=(6, 16)) * 0.05, rng.normal(size=6) * 0.2, rng.normal(size=16) * 3
        lo, hi = np.full(16, -7.0), np.full(16, 7.0)
        w = 1e6
        u = barrier_qp(v, G, b, lo, hi, w)
        assert np.all(u >= lo) and np.all(u <= hi)
        r = np.maximum(b - G @ u, 0.0)
        grad = (u - v) - w * G.T @ r
        held = ((u <= lo) & (grad > 0)) | ((u >= hi) & (grad < 0))
        assert np.abs(np.where(held, 0.0, grad)).max() < 1e-5


def test_safety_filter_keeps_the_hand_out_of_an_arriving_obstacle(hand, model, gt):
    """A sphere at 0.18 m/s onto the fingertip of a hand told to stand still: hit 16 mm deep without
    the filter; with it the exact distance stays positive. Far from everything a command passes as is."""
    from ompl_handnet.planning.safety import SafetyFilter

    p = middle_finger_2d()
    ss, si, space, chk = _setup(hand, model, p)
    s0 = space.from_full(p.start)
    tip = hand.fk(p.start, ["link_7.0_tip"])[0, :3, 3]
    c0, vel, dt = tip + [0.0, 0.0, 0.03], np.array([0.0, 0.0, -0.18]), 0.005
    sc = Scene(c0[None], 0.005, t=0.0)
    chk.set_scene(sc)
    f = SafetyFilter(chk)
    v = np.array([0.5, -0.3])
    np.testing.assert_allclose(f(s0, v, dt)[0], v)  # 30 mm away at the first step: admitted as is
    assert f.engaged == 0
    worst = {False: np.inf, True: np.inf}
    for use in (False, True):
        s = s0.copy()
        for k in range(1, 80):
            sc.set_points((c0 + vel * k * dt)[None], t=k * dt)
            if use:
                u, s = f(s, np.zeros_like(s), dt)
                assert np.all(np.abs(u) <= hand.velocity_limit[space.joints] + 1e-9)
            nxt = (c0 + vel * (k + 1) * dt)[None]
            worst[use] = min(worst[use], float(gt.min_distance(space.to_full(s), nxt, [0.005])))
    assert worst[False] < -0.01 and worst[True] > 0.0
    assert f.engaged > 0
    with pytest.raises(ValueError, match="v contains NaN"):
        f(s0, np.array([np.nan, 0.0]), dt)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        f(s0, np.zeros(3), dt)
    with pytest.raises(ValueError, match="dt must be"):
        f(s0, v, 0.0)
