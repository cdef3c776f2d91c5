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
    assert np.linalg.norm(r.waypoint - s) <= planner.online_speed * 0.005 + 1e-9
    goal_tip = hand.fk(p.goal, ["link_7.0_tip"])[0, :3, 3]
    blocked = Scene(np.vstack([p.scene.points, goal_tip]), np.r_[p.scene.radii, 0.01], t=0.0)  # a sphere on the goal
    r = planner.step(s, blocked, dt=0.005)
    assert not r.feasible and r.path is None
    assert chk.valid(r.waypoint[None])[0]
    for bad, msg in ((0.0, "dt must be > 0"), (np.nan, "dt must be finite"), ([0.005, 0.005], "dt must be a number"),
                     ("5ms", "dt must be a number")):
        with pytest.raises(ValueError, match=msg):
            planner.step(s, blocked, dt=bad)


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
    for kw, msg in (({"samples": -1}, "samples"), ({"samples": 2.5}, "samples"), ({"samples": [256]}, "samples"), ({"rate": np.nan}, "rate"),
                    ({"rate": -1.0}, "rate"), ({"seed": -3}, "seed"), ({"fd_step": 0.0}, "fd_step")):
        with pytest.raises(ValueError, match=msg):
            SafetyFilter(chk, **kw)


def test_safety_filter_on_a_large_cloud_keeps_rows_for_the_nearest_points(hand, model, gt):
    """A 60-point sphere surface arriving at 0.18 m/s on the fingertip of a hand told to stand still,
    beside 60 points far away (120 points: more than 8 per group): the barrier rows are the nearest
    points' only, and the exact distance to every point stays positive (without the filter: hit)."""
    from ompl_handnet.planning.safety import SafetyFilter, _ROW_POINTS

    p = middle_finger_2d()
    ss, si, space, chk = _setup(hand, model, p)
    s0 = space.from_full(p.start)
    tip = hand.fk(p.start, ["link_7.0_tip"])[0, :3, 3]
    k = np.arange(60) + 0.5
    z = 1 - 2 * k / 60
    u = np.c_[np.sqrt(1 - z**2) * np.cos(np.pi * (1 + 5**0.5) * k), np.sqrt(1 - z**2) * np.sin(np.pi * (1 + 5**0.5) * k), z]
    ball = tip + [0.0, 0.0, 0.03] + 0.006 * u
    far = tip + [0.0, 0.3, 0.0] + 0.01 * u
    vel, dt = np.array([0.0, 0.0, -0.18]), 0.005
    cloud = lambda t: np.vstack([ball + vel * t, far])
    sc = Scene(cloud(0.0), 0.0, t=0.0)
    chk.set_scene(sc)
    f = SafetyFilter(chk)
    rows = f.rows_points(s0)
    assert len(rows) <= _ROW_POINTS * 5 < len(sc.points) and np.all(rows < 60)  # the nearest: the ball's
    worst = {False: np.inf, True: np.inf}
    for use in (False, True):
        s = s0.copy()
        for i in range(1, 80):
            sc.set_points(cloud(i * dt), t=i * dt)
            if use:
                _, s = f(s, np.zeros_like(s), dt)
            worst[use] = min(worst[use], float(gt.min_distance(space.to_full(s), cloud((i + 1) * dt))))
    assert worst[False] < -0.005 and worst[True] > 0.0
    assert f.engaged > 0


_TRAPPED = {  # (suite split, problem, step): the state a planner's run reached there (recorded)
    ("dynamic16/test", "problem_0010.toml", 96): [
        0.1600060772601548, 0.25057199444830275, 0.012115745436130587, 0.28710079226063634, -0.06444551731084806,
        0.3010736212436761, 0.42792411216931553, 0.024312161519504334, 0.22267935010141543, 0.025259481936016508,
        0.13310528270132993, 0.7232939359512118, 0.6778132242099738, 0.3940025305017531, 0.26420177332518013,
        0.13000148098180236],
    ("dynamic16/train", "problem_0013.toml", 265): [
        -0.47, 0.3993590511796693, 0.9231162004311532, 0.765771416641174, 0.031939141662343136, 0.1020226585820337,
        0.0542365186896205, 0.21825581107569136, 0.17226642754389376, 0.051692827120371855, 0.2753842426553079,
        0.5220011627603935, 0.504219250487718, 0.47984440313188864, 0.5985449963003964, 0.9692302123070065],
}


@pytest.mark.parametrize("split, name, k0", list(_TRAPPED))
def test_safety_filter_keeps_a_trapped_hand_clear(hand, model, gt, split, name, k0):
    """Spheres close in on a hand that knows no path, and the evasive command goes through the filter
    for 80 steps from a state a planner's run reached (recorded). dynamic16_s1_0010: three spheres,
    one at 0.10 m/s, pin the index finger (DynamicPRMstar, step 96); with one barrier row per group
    (its nearest point) the finger stepped out of one sphere into another and was hit 7.3 mm deep.
    Train problem 13: four spheres at 0.10-0.17 m/s (DSRRTstar, step 265); with one linearisation per
    step (full steps at the velocity limits) the hand was hit 2.2 mm deep. Now the exact distance
    stays positive."""
    from ompl_handnet.planning.safety import SafetyFilter
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path(split) / name, validate=False)
    ss, si, space, chk = _setup(hand, model, p)
    s = space.from_full(np.array(_TRAPPED[split, name, k0]))
    dt = p.motion.dt
    sc = Scene(p.scene_at(k0 - 1).points, p.scene.radii, t=(k0 - 1) * dt)
    chk.set_scene(sc)
    f = SafetyFilter(chk)
    worst = np.inf
    for k in range(k0, k0 + 80):
        sc.set_points(p.scene_at(k).points, t=k * dt)
        _, s = f(s, evasive_velocity(s[None], chk)[0], dt)
        nxt = p.scene_at(k + 1)  # where the spheres are when the hand gets there
        worst = min(worst, float(gt.min_distance(space.to_full(s), nxt.points, nxt.radii)))
    assert f.engaged > 0
    assert worst > 0.0, f"hit {-worst * 1e3:.2f} mm deep"


def test_tree_keep_drops_nodes_and_remaps_parents():
    """Tree.keep: the kept nodes in order, parents renumbered, a kept node whose parent is dropped
    becomes a detached root; the root must stay."""
    from ompl_handnet.planning.planners.tree import Tree

    t = Tree(2)
    t.reset(np.zeros(2), 0.01, np.zeros(2))
    t.add(np.array([[1.0, 0], [2, 0], [0, 1], [0, 2]]), np.array([0, 1, 0, 3]), np.array([1.0, 2, 1, 2]),
          np.full(4, 0.01), np.zeros((4, 2)), np.full(4, 0.02))
    t.reroot(1)  # the root is no longer node 0
    remap = t.keep(np.array([True, True, False, False, True]))
    np.testing.assert_array_equal(remap, [0, 1, -1, -1, 2])
    assert t.root == 1 and len(t) == 3
    np.testing.assert_array_equal(t.q, [[0, 0], [1, 0], [0, 2]])
    np.testing.assert_array_equal(t.parent, [1, -1, -1])  # node 4's parent (3) was dropped: detached
    assert t.edge_d[2] == np.inf
    with pytest.raises(ValueError, match="root"):
        t.keep(np.array([True, False, True]))


def _solved_2d(hand, model, **params):
    p = middle_finger_2d()
    ss, si, space, chk = _setup(hand, model, p)
    planner = planning.make_planner("DSRRTstar", si, seed=1, **params)
    ss.setPlanner(planner)
    assert ss.solve(20.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    return p, space, planner


def test_online_replanning_keeps_its_budget_and_grows_the_tree(hand, model):
    """Online, the DS integration, the reconnection and the expansion poll the step's budget
    (``replan_time``); the expansion runs at least one iteration whatever the DS took, and a DS
    integration cut by the budget goes on at the next replanning. Outside the online calls nothing
    is left of the budget."""
    problem, space, p = _solved_2d(hand, model)
    s = space.from_full(problem.start)
    goal_tip = hand.fk(problem.goal, ["link_7.0_tip"])[0, :3, 3]
    blocked = Scene(np.vstack([problem.scene.points, goal_tip]), np.r_[problem.scene.radii, 0.01], t=0.0)
    p.replan_time = 0.0  # the budget is gone before the DS starts
    it0 = p.counters.get("iterations", 0)
    r = p.step(s, blocked, dt=0.005)
    assert not r.feasible
    assert p.counters["iterations"] == it0 + 1  # the one iteration
    run = p.executor._ds_run
    assert run is not None and not run.done and run.pos.max() == 1  # one step, then cut: it goes on next time
    r = p.step(s, blocked, dt=0.005)
    assert run.pos.max() == 2 or p.executor._ds_run is not run  # one DS step per replanning at least
    assert "_stop" not in vars(p)


def test_a_ds_integration_in_slices_equals_one_integration(hand, model):
    """DSRun: advanced in slices (a budget per control step) it ends where one integration ends."""
    from ompl_handnet.planning.planners.dsrrtstar import DSRun

    problem, space, p = _solved_2d(hand, model)
    idx = np.arange(min(6, len(p.nodes)))
    steps = p.ds_horizon(idx, p.q_goal)
    whole = DSRun(p, idx, p.q_goal, steps)
    assert whole.advance(lambda: False) and whole.done
    sliced, calls = DSRun(p, idx, p.q_goal, steps), [0]

    def every_third():
        calls[0] += 1
        return calls[0] % 3 == 0

    slices = 1
    while not sliced.advance(every_third):
        slices += 1
    assert slices > 1
    for name in ("pos", "alive", "reached"):
        np.testing.assert_array_equal(getattr(sliced, name), getattr(whole, name))
    for i, n in enumerate(whole.pos):  # each trajectory's accepted states
        np.testing.assert_array_equal(sliced.T[i, : n + 1], whole.T[i, : n + 1])


@pytest.mark.parametrize("joints", [None, [0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14]])
def test_the_compiled_ds_loop_integrates_what_the_python_loop_does(hand, model, joints):
    """DSRun in a static solve: the compiled chunks (query, step and bookkeeping in one call) give
    the trajectories, decisions and counts of the one-step Python loop, state for state, also
    where a state comes within d_safe (the checker decides it) and in a reduced space (12 of the 16
    joints, every group still moving: no rows decided exactly)."""
    import dataclasses

    from ompl_handnet.planning.planners.dsrrtstar import DSRun

    p = open_hand_to_fist()
    if joints is not None:  # the other joints stay where they start; 0.8 of the way (the fist collides)
        goal = p.start.copy()
        goal[joints] += 0.8 * (p.goal[joints] - p.start[joints])
        p = dataclasses.replace(p, joints=joints, goal=goal)
    ss, si, space, chk = _setup(hand, model, p)
    planner = planning.make_planner("DSRRTstar", si, seed=1)
    ss.setPlanner(planner)
    ss.solve(0.5)
    t, q_goal = planner.tree, space.from_full(p.goal)
    idx = np.unique(np.r_[t.root, np.argsort(np.linalg.norm(t.q - q_goal, axis=1))[:12]])
    assert chk.compiled_query_args(len(idx)) is not None
    runs = {}
    for compiled in (True, False):
        if not compiled:
            chk.compiled_query_args = lambda batch: None  # the Python loop
        steps0, checks0 = planner.counters.get("ds_steps", 0), chk.state_checks
        run = DSRun(planner, idx, q_goal, planner.ds_horizon(idx, q_goal))
        assert run.advance(lambda: False)
        runs[compiled] = run, planner.counters["ds_steps"] - steps0, chk.state_checks - checks0
    (a, na, ca), (b, nb, cb) = runs[True], runs[False]
    for name in ("pos", "alive", "reached"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for i in range(len(idx)):
        np.testing.assert_array_equal(a.T[i, : a.pos[i] + 1], b.T[i, : b.pos[i] + 1])
    assert na == nb and ca == cb and na > len(idx)
    assert (~a.alive).any()  # trajectories that came within d_safe: the checker's decisions were taken


def test_online_tree_at_its_budget_drops_detached_subtrees(hand, model):
    """At the node budget online the subtrees cut off from the root are dropped (curves and pending
    nodes renumbered); the connected tree is kept as it was."""
    problem, space, p = _solved_2d(hand, model)
    ex, t = p.executor, p.tree
    assert len(t) > 4
    child = int(np.flatnonzero(t.parent == t.root)[0])
    t.cut(np.array([child]))
    t.recompute_costs()
    keep = np.isfinite(t.cost)
    kept_q, kept_cost = t.q[keep].copy(), t.cost[keep].copy()
    p.curves = {int(k): np.zeros((1, space.dim)) for k in np.flatnonzero(keep)[:2]}
    ex._make_room()
    assert len(t) == keep.sum() and np.isfinite(t.cost).all()
    np.testing.assert_array_equal(t.q, kept_q)
    np.testing.assert_allclose(t.cost, kept_cost)
    assert all(0 <= k < len(t) for k in p.curves) and len(p.curves) == 2
    assert p.counters["online_prunes"] == 1


def test_the_robot_waits_before_a_detour(hand, model):
    """When the plan followed is blocked and the new one is 1.5x as long, the robot holds (the evasive
    command) for ``wait_time``, then takes the detour."""
    problem, space, p = _solved_2d(hand, model, wait_time=0.0175)
    s = space.from_full(problem.start)
    r = p.step(s, problem.scene, dt=0.005)
    assert r.feasible
    ex = p.executor
    ex._cost = 0.1  # as if the plan followed had been 0.1 rad long
    held = []
    for k in range(8):
        problem.scene.set_points(problem.scene.points, t=0.005 * (k + 1))
        r = p.step(s, problem.scene, dt=0.005)
        held.append(not r.feasible)
    assert held[:4] == [True] * 4 and not held[4]  # 0.0175 s at 0.005 s per step: 4 steps, then the detour


def test_tree_reroot_at_a_node_that_is_not_a_child_of_the_root():
    """Tree.reroot at a node further along (the robot went on along a plan whose tree path was cut):
    the node leaves its parent, the old root hangs from it by an edge of unknown clearance (NaN)."""
    from ompl_handnet.planning.planners.tree import Tree

    t = Tree(2)
    t.reset(np.zeros(2), 0.01, np.zeros(2))
    t.add(np.array([[1.0, 0], [2, 0], [3, 0]]), np.array([0, 1, 2]), np.array([1.0, 2, 3]),
          np.full(3, 0.01), np.zeros((3, 2)), np.full(3, 0.02))
    t.reroot(2)
    assert t.root == 2 and t.parent[2] == -1 and t.parent[0] == 2 and np.isnan(t.edge_d[0])
    np.testing.assert_array_equal(t.parent, [2, 0, -1, 2])  # node 1 stays under the old root
    np.testing.assert_allclose(t.cost, [2, 3, 0, 1])
    t.reroot(2)  # the root itself: nothing changes
    assert t.root == 2 and np.isnan(t.edge_d[0])


def test_the_robot_goes_on_along_a_blocked_plan_up_to_the_obstacle(hand, model):
    """With the goal blocked, the robot goes on along the last plan (valid commands, at most
    ``online_speed``) and stops short of the obstacle; with ``approach`` 0 it only evades."""
    problem, space, p = _solved_2d(hand, model)
    s = space.from_full(problem.start)
    r = p.step(s, problem.scene, dt=0.005)
    assert r.feasible
    plan = r.path
    goal_tip = hand.fk(problem.goal, ["link_7.0_tip"])[0, :3, 3]
    blocked = Scene(np.vstack([problem.scene.points, goal_tip]), np.r_[problem.scene.radii, 0.01], t=0.0)
    chk, q, moved = p.checker, r.waypoint, []
    for k in range(60):
        blocked.set_points(blocked.points, t=0.005 * (k + 1))
        r = p.step(q, blocked, dt=0.005)
        assert not r.feasible and chk.valid(r.waypoint[None])[0]
        assert np.linalg.norm(r.waypoint - q) <= p.online_speed * 0.005 + 1e-9
        moved.append(float(np.linalg.norm(r.waypoint - q)))
        q = r.waypoint
    assert moved[0] > 0  # it went on
    assert moved[-1] < 1e-6  # and stopped: at the obstacle, not through it
    A, B = plan[:-1], plan[1:]  # on the plan: its distance to the polyline
    u = np.clip(np.einsum("ki,ki->k", q - A, B - A) / np.maximum(np.einsum("ki,ki->k", B - A, B - A), 1e-12), 0, 1)
    assert np.min(np.linalg.norm(A + u[:, None] * (B - A) - q, axis=1)) < 0.01  # (the safety filter bends it a little)
    assert chk.distances(q[None])[0] > p.checker.d_safe
    p.approach = 0.0  # only the evasive command: inside its band (10 mm above d_safe) it pushes out
    r2 = p.step(q, blocked, dt=0.005)
    np.testing.assert_allclose(r2.velocity, evasive_velocity(q[None], chk)[0], atol=1e-6)


def test_the_root_moves_to_the_robot_when_an_obstacle_took_its_state(hand, model):
    """Between tree nodes, when the root's state became invalid and the robot's is not, replanning
    starts from the robot: the root moves there."""
    problem, space, p = _solved_2d(hand, model)
    s = space.from_full(problem.start)
    t = p.tree
    x = s + 0.01
    assert p.checker.valid(x[None])[0]
    p.executor.plan = None
    t.d[t.root] = -1.0  # as if an obstacle had taken the root's state
    p.step(x, None, dt=0.005)
    np.testing.assert_allclose(t.q[t.root], x)
    assert t.d[t.root] > p.checker.d_safe and p.counters["root_moves"] == 1




def test_the_online_loop_shortens_the_plan_it_follows(hand, model):
    """TreeExecutor._improve: random shortcuts of the plan, made tree rewirings, shorten it; the plan
    still runs from the root through valid edges to the goal, and the tree's costs stay its path
    lengths."""
    problem = open_hand_to_fist()
    ss, si, space, chk = _setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si, seed=1, shortcut_time=0.0)
    ss.setPlanner(p)
    assert ss.solve(5.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    ex, t = p.executor, p.tree
    before = ex._plan_cost(*ex.plan)
    ex._improve(time.perf_counter() + 0.5)
    node, curve = ex.plan
    assert ex._plan_cost(node, curve) < before and p.counters["shortcuts"] >= 1
    idx = t.path_indices(node)
    assert idx[0] == t.root
    P = np.concatenate([t.q[idx], curve])
    assert p.edges_valid(P[:-1], P[1:]).all()
    np.testing.assert_allclose(curve[-1], space.from_full(problem.goal))
    np.testing.assert_allclose(t.cost[node], np.linalg.norm(np.diff(t.q[idx], axis=0), axis=1).sum())
    assert np.all(t.d[idx] > chk.d_safe)


def test_a_cut_edge_is_restored_once_the_obstacles_may_have_freed_it(hand, model):
    """A cut edge remembers its parent and an upper bound of its clearance; while the obstacles have
    not moved enough to raise the bound above d_safe the edge is not re-checked, then it is, and a
    valid one hangs its subtree back."""
    problem, space, p = _solved_2d(hand, model)
    ex, t, d_safe = p.executor, p.tree, p.checker.d_safe
    p.step(space.from_full(problem.start), problem.scene, dt=0.005)
    child = np.flatnonzero((t.parent >= 0) & (t.parent != t.root) & np.isfinite(t.cost))
    c = int(child[0])
    parent = int(t.parent[c])
    t.cut(np.array([c]), d_safe - 1e-3)  # as if an obstacle had crossed the edge, 1 mm inside d_safe
    t.recompute_costs()
    assert t.cut_parent[c] == parent and not np.isfinite(t.cost[c])
    scene = problem.scene
    scene.set_points(scene.points, t=0.005)  # a new scene version, nothing moved
    assert ex.update(scene)["restored"] == 0 and t.parent[c] == -1
    shift = 2e-3 / p.lipschitz  # the points move far enough for the bound to pass d_safe
    scene.set_points(scene.points + [shift, 0.0, 0.0], t=0.01)
    info = ex.update(scene)
    assert info["restored"] >= 1 and t.parent[c] == parent and t.cut_parent[c] == -1
    assert t.edge_d[c] > d_safe and np.isfinite(t.cost[c])


def test_a_blocked_segment_from_the_robot_to_the_plan_is_replanned(hand, model):
    """The plan's first segment, from the robot to its next tree node, is checked (the robot is off
    the tree edge it follows once a shortcut or the safety filter has moved it): blocked, the robot
    replans from where it is, and every path the step returns is valid from the robot on."""
    problem, space, p = _solved_2d(hand, model)
    ex, t = p.executor, p.tree
    idx = t.path_indices(ex.plan[0])
    assert len(idx) > 1
    nxt = t.q[idx[1]]
    g = np.linspace(0.0, 0.6, 13)  # states near the root, inside the limits, seeing the next node blocked
    X = t.q[t.root] + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    p.online = True
    X = X[p.checker.valid(X) & ~p.edges_valid(X, np.repeat(nxt[None], len(X), axis=0))]
    assert len(X)
    x = X[np.argmin(np.linalg.norm(X - t.q[t.root], axis=1))]
    r = p.step(x, None, dt=0.005)
    assert p.counters["robot_segment_blocked"] == 1
    # the plans start at the robot now: the root is where the robot was, or where the step sent it
    # where the new plan was the DS from the root (the root follows the robot along it; which plan
    # the step's budget finds first varies with the machine's speed)
    assert min(np.abs(t.q[t.root] - x).max(), np.abs(t.q[t.root] - r.waypoint).max()) < 1e-12
    q = x
    for _ in range(20):
        if r.path is not None:
            np.testing.assert_allclose(r.path[0], q)
            assert p.edges_valid(r.path[:-1], r.path[1:]).all()
        q = r.waypoint
        r = p.step(q, None, dt=0.005)


def _solved_16d_prm(hand, model):
    problem = open_hand_to_fist()
    ss, si, space, chk = _setup(hand, model, problem)
    p = planning.make_planner("DynamicPRMstar", si, seed=1)
    ss.setPlanner(p)
    assert ss.solve(5.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    return problem, space, p


def test_dynamic_prm_skips_a_node_the_robot_has_passed(hand, model):
    """A robot on its way from node a to node b, whose path still runs back through a (its k nearest
    nodes are its way into the roadmap), goes on to b where the edge to b is valid; where it is not,
    the path stays as it was."""
    problem, space, p = _solved_16d_prm(hand, model)
    p.online = True
    path = p.query(space.from_full(problem.start), space.from_full(problem.goal))
    assert path is not None and len(path) >= 3
    a, b = path[1], path[2]
    x = a + 0.4 * (b - a)  # between a and b, on a checked edge
    back = np.stack([x, a, b, *path[3:]])
    bounds = p.edge_bounds(back[:-1], back[1:])
    kept, kb = p._skip_passed(back, bounds)
    np.testing.assert_array_equal(kept, np.stack([x, b, *path[3:]]))
    assert kb[0] > p.checker.d_safe and np.array_equal(kb[1:], bounds[2:])
    tip = hand.fk(space.to_full(0.5 * (x + b)), ["link_3.0_tip"])[0, :3, 3]
    p.checker.set_scene(Scene(np.vstack([p.checker.scene.points, tip]), np.r_[p.checker.scene.radii, 0.004], t=0.0))
    assert not p.edges_valid(x[None], b[None])[0]  # a sphere on the index tip's way from x to b
    same, sb = p._skip_passed(back, bounds)
    np.testing.assert_array_equal(same, back)
    np.testing.assert_array_equal(sb, bounds)


def test_dynamic_prm_robot_never_turns_back_on_a_static_scene(hand, model):
    """Online on an unchanging scene the robot follows one plan to the goal: the path left to go never
    gets longer from one step to the next (before, the shortest path from each step's state could run
    back through the node just passed, or switch to another), every path is valid from the robot on,
    and the goal is reached."""
    problem, space, p = _solved_16d_prm(hand, model)
    q, goal = space.from_full(problem.start), space.from_full(problem.goal)
    left = np.inf
    for _ in range(1000):
        r = p.step(q, problem.scene, dt=0.005)
        assert r.feasible
        np.testing.assert_allclose(r.path[0], q)
        assert p.edges_valid(r.path[:-1], r.path[1:]).all()
        now = float(np.linalg.norm(np.diff(r.path, axis=0), axis=1).sum())
        assert now <= left + 1e-9
        left, q = now, r.waypoint
        if np.linalg.norm(q - goal) < 1e-9:
            break
    np.testing.assert_allclose(q, goal, atol=1e-9)
    assert p.counters["plan_kept"] > 0


def test_dynamic_prm_drops_its_plan_where_an_obstacle_arrives(hand, model):
    """The plan's clearance bounds fall with the obstacles' motion and a segment is checked again once
    its bound reaches d_safe: a sphere that comes down onto the plan ends it, and the path of every
    step is valid in that step's scene."""
    from ompl_handnet.planning.planners.base import follow_path

    problem, space, p = _solved_16d_prm(hand, model)
    q = space.from_full(problem.start)
    sc = Scene(problem.scene.points, problem.scene.radii, t=0.0)
    plan = p.step(q, sc, dt=0.005).path
    target = follow_path(plan[0], plan, 0.8 * np.linalg.norm(np.diff(plan, axis=0), axis=1).sum())
    tip = hand.fk(space.to_full(target), ["link_3.0_tip"])[0, :3, 3]  # where the index tip passes, late on
    pts, radii = np.vstack([problem.scene.points, tip + [0.0, 0.0, 0.08]]), np.r_[problem.scene.radii, 0.006]
    q = plan[0]
    for k in range(1, 45):  # down onto the plan at 0.4 m/s
        pts[-1] = tip + [0.0, 0.0, max(0.08 - 0.002 * k, 0.0)]
        sc.set_points(pts, t=k * 0.005)
        r = p.step(q, sc, dt=0.005)
        if r.path is not None:
            np.testing.assert_allclose(r.path[0], q)
            assert p.edges_valid(r.path[:-1], r.path[1:]).all(), f"step {k}: a path through the sphere"
        q = r.waypoint
    assert not p.edges_valid(plan[:-1], plan[1:]).all()  # the sphere sits on the first plan
    assert p.counters["plan_kept"] > 0


def test_online_edges_to_a_goal_the_model_refuses_are_decided_exactly(hand, model):
    """dynamic16 train 40: the model puts the goal at 4.64 mm, the exact geometry at 5.31 (d_safe 5).
    Online, an edge into it is measured with its states near the goal decided exactly (they count
    as just above d_safe), so the lazy search can end a path there and the robot reaches the goal;
    before, every edge to it failed on the learned distance and the robot never moved."""
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path

    problem = load_scene(suite_path("dynamic16/train") / "problem_0040.toml", validate=False)
    ss, si, space, chk = _setup(hand, model, problem)
    p = planning.make_planner("DynamicPRMstar", si, seed=1)
    ss.setPlanner(p)
    assert ss.solve(5.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    q, goal = space.from_full(problem.start), space.from_full(problem.goal)
    assert chk.distances(goal[None])[0] <= chk.d_safe and chk.valid(goal[None])[0]
    near = goal + 0.05 * (q - goal) / np.linalg.norm(q - goal)
    S, _ = p.edge_states(near[None], goal[None])
    p.online = True
    assert chk.distances(S).min() <= chk.d_safe < p.edge_clearance(near[None], goal[None])[0]
    assert chk.decides_exactly(S).all() and not chk.decides_exactly(q[None])[0]
    dt = problem.motion.dt
    sc = Scene(problem.scene_at(0).points, problem.scene_at(0).radii, t=0.0)
    for k in range(1, 301):
        sc.set_points(problem.scene_at(k).points, t=k * dt)
        q = p.step(q, sc, dt=dt).waypoint
        if np.linalg.norm(q - goal) <= 0.05:
            break
    assert np.linalg.norm(q - goal) <= 0.05, f"{np.linalg.norm(q - goal):.3f} rad from the goal after 300 steps"


def test_the_ds_from_the_goal_finds_a_path_the_ds_from_the_start_does_not(hand, model, gt):
    """dynamic16 train problem 8: the modulated DS from the start stalls in front of a sphere, the DS
    from the goal towards the start does not (reverse_root_check). Its reversed trajectory is a chain
    of tree nodes from the root, then the goal: the solve needs no iteration, its path verifies on the
    exact geometry, and the online loop follows the chain towards the goal."""
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path
    from ompl_handnet.planning.verify import verify_path

    p = load_scene(suite_path("dynamic16/train") / "problem_0008.toml", validate=False)
    sc = p.scene_at(0)
    for reverse in (True, False):
        ss, space, chk = make_setup(hand, p.start, p.goal, sc, p.d_safe, p.joints, model, groundtruth=gt)
        pl = planning.make_planner("DSRRTstar", ss.getSpaceInformation(), seed=0, tighten=False, reverse_check=reverse)
        ss.setPlanner(pl)
        assert ss.solve(10.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
        Q = np.array([space.read(s) for s in ss.getSolutionPath().getStates()])
        assert verify_path(space.to_full(Q), gt, sc).valid
        np.testing.assert_allclose(Q[[0, -1]], space.from_full(np.stack([p.start, p.goal])))
        if not reverse:
            assert "reverse_root" not in pl.counters and pl.counters.get("iterations", 0) >= 1
            continue
        assert pl.counters["reverse_root"] == 1 and "iterations" not in pl.counters
        node, curve = pl.hit
        np.testing.assert_allclose(curve, Q[-1:])
        np.testing.assert_allclose(pl.tree.path(node), Q[:-1])  # the chain from the root, then the goal
        s = Q[0].copy()
        for _ in range(20):
            r = pl.step(s, sc, dt=0.005)
            assert r.feasible and chk.valid(r.waypoint[None])[0]
            s = r.waypoint
        assert np.linalg.norm(s - Q[-1]) < np.linalg.norm(Q[0] - Q[-1])  # on its way to the goal
