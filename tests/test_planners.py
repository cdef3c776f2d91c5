"""Our planners as OMPL planners: registry, og namespace, solving, verification, CRASH on errors."""
import numpy as np
import pytest
from ompl import base as ob
from ompl import geometric as og

import ompl_handnet.planning as planning
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import HandValidityChecker, Scene, make_space, verify_path
from ompl_handnet.planning.problems import middle_finger_2d, open_hand_to_fist


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def simple_setup(hand, model, problem, resolution=0.03):
    ss, space, chk = planning.make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe,
                                         problem.joints, model, resolution)
    return ss, ss.getSpaceInformation(), space, chk


OURS = ["DSRRTstar", "DynamicPRMstar", "VariableStepRRTstar", "PRRTstar", "ILQR"]
ALL = OURS + ["RRTstar", "PRMstar", "RRTConnect"]
SOLVERS = ("DSRRTstar", "DynamicPRMstar")  # must solve both reference problems


def test_registry_and_namespace():
    names = planning.planner_names()
    assert set(ALL) <= set(names)
    for n in OURS:
        assert getattr(og, n) is getattr(planning.planners, n)
    with pytest.raises(ValueError, match="unknown planner"):
        planning.make_planner("NoSuchPlanner", None)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("problem_fn", [middle_finger_2d, open_hand_to_fist])
def test_planners_through_simple_setup(hand, model, gt, name, problem_fn):
    """Every planner runs on both problems; DSRRTstar and DynamicPRMstar solve them. Whatever is
    reported as an exact solution verifies collision-free on the exact ground truth, and where the
    planner vouches for its own paths (``checks_own_paths``) the learned checker finds it valid."""
    problem = problem_fn()
    ss, si, space, chk = simple_setup(hand, model, problem)
    params = {"seed": 0} if name in OURS else ({"range": 0.5} if name == "RRTConnect" else {})
    ss.setPlannerAllocator(planning.allocator(name, **params))
    status = ss.solve(30.0 if name in SOLVERS else 1.0)
    assert status.getStatus() != ob.PlannerStatus.CRASH
    if name in SOLVERS:
        assert ss.haveExactSolutionPath(), status
    if ss.haveExactSolutionPath():
        path = og.PathGeometric(ss.getSolutionPath())
        check = verify_path(path, gt, problem.scene, resolution=0.01, space=space)
        assert check.collision_free, check.min_distance
        planner = ss.getPlanner()
        if getattr(planner, "checks_own_paths", False):  # solve() took the planner's word: hold it to it
            Q = np.array([space.read(s) for s in ss.getSolutionPath().getStates()])
            assert planner.path_valid(Q)
    if name in SOLVERS:  # reusable after clear()
        assert ss.getPlanner().counters["nodes"] >= 1
        ss.clear()
        ss.solve(30.0)
        assert ss.haveExactSolutionPath()


def test_dsrrtstar_polls_the_termination_condition_inside_an_iteration(hand, model):
    """One iteration's batched work (choose-parent rounds, rewiring, the DS check) stops as soon as the
    solve's termination condition holds; the condition is not kept after the solve (OMPL's ptc dies
    with it)."""
    problem = middle_finger_2d()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si, seed=0, max_parents=24)
    ss.setPlanner(p)
    ss.solve(0.3)
    assert "_stop" not in vars(p)
    calls = []
    tree_edges = p._tree_edges
    p._tree_edges = lambda A, B: calls.append(len(A)) or tree_edges(A, B)
    p._stop = lambda: True  # as if the time ran out during the iteration
    Qn = p.nodes[:1] + 0.05
    dn, gn = chk.distances_and_gradients(Qn)
    p._insert(Qn, np.atleast_1d(dn), np.atleast_2d(gn), np.array([0]))
    assert len(calls) == 1 and calls[0] <= 2  # the first round only (the two cheapest parents), no rewiring
    steps = p.counters.get("ds_steps", 0)
    assert p.ds_check(np.arange(min(5, len(p.nodes))), p.q_goal) is None
    assert p.counters.get("ds_steps", 0) == steps  # no DS step once the time is up


def test_dsrrtstar_solves_by_the_ds_from_the_start_when_it_reaches_the_goal(hand, model, gt):
    """Without an obstacle in the way the modulated DS from the start reaches the goal: the solve ends
    there (one node, no sampling) with a path that verifies on the exact geometry."""
    problem = middle_finger_2d()
    far = Scene(np.array([[0.5, 0.5, 0.5]]), np.array([0.01]))  # a sphere out of the hand's reach
    ss, si, space, chk = simple_setup(hand, model, problem)
    chk.set_scene(far)
    p = planning.make_planner("DSRRTstar", si, seed=0)
    ss.setPlanner(p)
    assert ss.solve(5.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    assert len(p.nodes) == 1 and p.counters["ds_steps"] > 0 and "iterations" not in p.counters
    gap = np.linalg.norm(p.nodes[0] - p.q_goal)  # its horizon: K more than the straight line takes
    assert p.ds_horizon(np.array([0]), p.q_goal)[0] == p.K + int(np.ceil(gap / (p.ds_speed * p.dt)))
    check = verify_path(og.PathGeometric(ss.getSolutionPath()), gt, far, resolution=0.01, space=space)
    assert check.collision_free


def test_a_static_solve_decides_edges_and_an_online_one_measures_them(hand, model):
    """edge_bounds: in a static solve the decision (above d_safe exactly where edges_valid holds, the
    next float above d_safe: a lower bound of the clearance); online (after update/step) the learned
    clearance itself, which a scene change's re-check needs."""
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si, seed=0)
    ss.setPlanner(p)
    ss.solve(10.0)
    assert not p.online
    rng = np.random.default_rng(0)
    A = rng.uniform(space.lower, space.upper, (40, space.dim))
    B = np.clip(A + rng.normal(0, 0.2, A.shape), space.lower, space.upper)
    valid, clear = p.edges_valid(A, B), p.edge_clearance(A, B)
    e = p.edge_bounds(A, B)
    assert 0 < valid.sum() < len(A)
    np.testing.assert_array_equal(e > chk.d_safe, valid)
    assert np.all(e[valid] <= clear[valid]) and np.all(e[~valid] == chk.d_safe)
    p.step(space.from_full(problem.start), problem.scene, dt=0.005)
    assert p.online
    np.testing.assert_array_equal(p.edge_bounds(A, B), clear)
    ss.clear()  # a new static solve decides again
    ss.solve(0.2)
    assert not p.online


def test_edges_are_checked_coarse_to_fine_with_the_same_answer(hand, model):
    """edges_valid checks long edges' every 8th state first (as the motion validator does): the same
    verdict as every state checked, edge by edge, and fewer states where long edges are invalid."""
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DynamicPRMstar", si, seed=0)
    ss.setPlanner(p)
    ss.solve(0.05)  # binds the planner to the checker and space
    rng = np.random.default_rng(1)
    A = rng.uniform(space.lower, space.upper, (60, space.dim))
    B = np.clip(A + rng.normal(0, 0.6, A.shape) * rng.uniform(0.02, 1.0, (60, 1)), space.lower, space.upper)
    S, first = p.edge_states(A, B)
    every = np.logical_and.reduceat(np.asarray(chk.valid(S), dtype=bool), first)
    counts = np.diff(np.r_[first, len(S)])
    assert 0 < every.sum() < len(A) and (counts > 16).any() and (counts <= 16).any()
    before = chk.state_checks
    np.testing.assert_array_equal(p.edges_valid(A, B), every)
    assert chk.state_checks - before < len(S)  # invalid long edges stopped at their coarse states
    assert p.edges_valid(A[:0], B[:0]).shape == (0,)


def test_dynamic_prm_screens_by_decision_in_a_static_solve(hand, model):
    """The coarse screen: in a static solve, d_safe where a screened state is not free and inf where
    all are (screen_free); online the smallest screened distance."""
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DynamicPRMstar", si, seed=0, coarse_points=3)
    ss.setPlanner(p)
    ss.solve(10.0)
    rng = np.random.default_rng(1)
    A = rng.uniform(space.lower, space.upper, (50, space.dim))
    B = np.clip(A + rng.normal(0, 0.3, A.shape), space.lower, space.upper)
    t = np.arange(1, 4) / 4
    S = (A[:, None] + t[None, :, None] * (B - A)[:, None]).reshape(-1, space.dim)
    free = chk.screen_free(S).reshape(len(A), 3).all(axis=1)
    static = p._coarse_check(A, B)
    assert 0 < free.sum() < len(A)
    np.testing.assert_array_equal(static, np.where(free, np.inf, chk.d_safe))
    p.online = True
    np.testing.assert_allclose(p._coarse_check(A, B), chk.screen(S).reshape(len(A), 3).min(axis=1))


def test_dsrrtstar_integrates_from_the_nodes_nearest_the_goal(hand, model):
    """A solution check integrates the DS from at most ``ds_nodes`` of the new nodes, those nearest
    the goal."""
    ss, p, space = _grown_tree(hand, model)
    p.ds_nodes, p.ds_probability = 5, 1.0
    seen = []
    p.ds_check = lambda idx, q_goal, steps=None: seen.append(np.array(idx)) or None
    assert len(p.nodes) >= 30
    p._pending = np.arange(30)
    p.solution_check(np.zeros(0, dtype=np.int64), p.q_goal, 1e-3, np.random.default_rng(0))
    gap = np.linalg.norm(p.nodes[:30] - p.q_goal, axis=1)
    assert len(seen) == 1 and len(seen[0]) == 5
    assert set(seen[0]) == set(np.argsort(gap, kind="stable")[:5])


def test_dsrrtstar_joins_a_goal_tree_and_grafts_it(hand, model, gt):
    """Up to ``bidirectional_dim`` a second tree grows from the goal; a join grafts it onto the start
    tree: one tree, every node connected, every edge valid and its stored clearance above d_safe,
    costs those from the root, the goal a node of it, the path verified on the exact geometry.
    (The DS checks are off: only the join can solve.)"""
    problem = middle_finger_2d()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si, seed=0, ds_probability=0.0)
    p.root_check = lambda q_goal, tol: None
    ss.setPlanner(p)
    assert ss.solve(10.0) and ss.haveExactSolutionPath()
    assert p.counters["joins"] == 1 and p.goal_tree is None
    t, d_safe = p.tree, chk.d_safe
    assert np.isfinite(t.cost).all() and (t.parent >= 0).sum() == len(t) - 1
    child = np.flatnonzero(t.parent >= 0)
    assert p.edges_valid(t.q[t.parent[child]], t.q[child]).all() and (t.edge_d[child] > d_safe).all()
    cost = t.cost.copy()
    t.recompute_costs()
    np.testing.assert_allclose(t.cost, cost)
    node, curve = p.hit
    np.testing.assert_array_equal(t.q[node], p.q_goal)
    assert p.counters["goal_tree_nodes"] > 1 and len(t) > p.counters["goal_tree_nodes"]
    check = verify_path(og.PathGeometric(ss.getSolutionPath()), gt, problem.scene, space=space)
    assert check.valid
    p16 = planning.make_planner("DSRRTstar", simple_setup(hand, model, open_hand_to_fist())[1])
    assert p16.bidirectional_dim == 8 < p16.getSpaceInformation().getStateDimension()  # 16-D: one tree


def _grown_tree(hand, model, iterations: int = 4, **params):
    """(ss, DSRRTstar, space): a 16-D tree of a few iterations from 16d_static's start, grown without a
    time limit or a DS check (a solve may end at its first DS check, before there is a tree); every
    edge checked in full unless ``params`` say otherwise."""
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si, seed=0, ds_probability=0.0, **{"lazy_points": 0, **params})
    ss.setPlanner(p)
    p._bind()
    p._batch, p._rng, p.q_goal = 64, np.random.default_rng(0), space.from_full(problem.goal)
    p._init_tree(space.from_full(problem.start))
    for _ in range(iterations):
        p.iterate(p._rng, p.q_goal, 1e-3)
    return ss, p, space


def test_choose_parent_is_the_first_valid_candidate_in_cost_order(hand, model):
    """Whatever the rounds of the batched check, each new state's parent is its first candidate (in
    cost order) whose edge is valid, and -1 where none is."""
    ss, p, space = _grown_tree(hand, model)
    rng = np.random.default_rng(3)
    near = rng.integers(0, len(p.nodes), 40)
    Qn = np.clip(p.nodes[near] + rng.normal(0, 0.3, (40, space.dim)), space.lower, space.upper)
    cand, _ = p._parent_plans(Qn, near)
    parent, _ = p._choose_parents(Qn, cand)
    for q, cands, par in zip(Qn, cand, parent):
        cands = cands[cands >= 0]
        ok = p.edges_valid(p.nodes[cands], np.repeat(q[None], len(cands), axis=0))
        assert par == (cands[np.argmax(ok)] if ok.any() else -1)
    assert (parent >= 0).any() and len({int((c >= 0).sum()) for c in cand}) > 1


def test_lazy_edges_are_checked_in_full_before_a_solution_uses_them(hand, model, gt):
    """With ``lazy_points`` a static solve's new edges are only screened (stored NaN: unknown, each
    passed the screening); ``confirm_path`` checks those on a node's tree path in full, keeps the
    valid ones (then every edge of the path is valid in full) and cuts an invalid one, whose node then
    hangs from a valid edge or is detached. The static solve's path is valid in full and verifies on
    the exact geometry."""
    ss, p, space = _grown_tree(hand, model, lazy_points=1)
    t, d_safe = p.tree, p.checker.d_safe
    unknown = np.flatnonzero(np.isnan(t.edge_d))
    assert len(unknown) > len(t) // 2 and p.counters["edges_screened"] >= len(unknown)
    assert np.isinf(p.screen_edges(t.q[t.parent[unknown]], t.q[unknown], 1)).all()
    far = int(np.argmax(np.where(np.isfinite(t.cost), t.cost, -1)))
    path = t.path_indices(far)
    if p.confirm_path(far):
        assert not np.isnan(t.edge_d[path[1:]]).any()
        assert p.edges_valid(t.q[path[:-1]], t.q[path[1:]]).all()
    # an edge through the obstacles, forged: node b hangs from a by it, unknown
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a, b = rng.integers(1, len(t), 2)
        if a != b and not t.is_ancestor(b, a) and not p.edges_valid(t.q[[a]], t.q[[b]])[0]:
            break
    else:
        pytest.fail("no invalid edge between two tree nodes")
    t.parent[b], t.edge_d[b] = a, np.nan
    t.recompute_costs()
    assert not p.confirm_path(b)
    assert t.parent[b] != a and p.counters["edges_refuted"] >= 1
    if t.parent[b] >= 0:
        assert t.edge_d[b] > d_safe and p.edges_valid(t.q[[t.parent[b]]], t.q[[b]])[0]
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    ss.setPlanner(planning.make_planner("DSRRTstar", si, seed=0, lazy_points=1))
    assert ss.solve(30.0) and ss.haveExactSolutionPath()
    Q = np.array([space.read(s) for s in ss.getSolutionPath().getStates()])
    assert ss.getPlanner().path_valid(Q)
    assert verify_path(space.to_full(Q), gt, problem.scene).valid


def test_a_start_the_model_refuses_is_left_by_edges_checked_in_full(hand, model, gt):
    """random16 train problem 5's start is refused by the model (3.9 mm, d_safe 5 mm) and admitted on
    the exact geometry (5.8 mm). DSRRTstar's tree leaves it only by its escape edges: each checked in
    full (not screened), ending 1.5 x the exact-decision radius out where the model accepts the
    state; no other node hangs from the start, whose stored distance is restored after the solve.
    The path verifies on the exact geometry. With ``escape_edges=0`` the tree grows from the start
    as from any node."""
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.planning.planners.base import ESCAPE_REACH
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path("random16/train") / "problem_0005.toml", validate=False)
    sc = p.scene_at(0)
    for escape in (4, 0):
        ss, space, chk = make_setup(hand, p.start, p.goal, sc, p.d_safe, p.joints, model, groundtruth=gt)
        s0 = space.from_full(p.start)
        assert chk.distances(s0) <= p.d_safe and chk.valid(s0[None])[0]
        pl = planning.make_planner("DSRRTstar", ss.getSpaceInformation(), seed=0, escape_edges=escape)
        ss.setPlanner(pl)
        assert ss.solve(20.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
        t = pl.tree
        kids = np.flatnonzero(t.parent == t.root)
        assert t.d[t.root] == np.nextafter(p.d_safe, np.inf)  # the admitted start's distance, as before the solve
        if escape == 0:
            assert "escape_edges" not in pl.counters and len(kids)  # the tree grew from the start itself
            continue
        assert 1 <= pl.counters["escape_edges"] == len(kids) <= escape
        np.testing.assert_allclose(np.linalg.norm(t.q[kids] - s0, axis=1)[np.all((t.q[kids] > space.lower)
                                   & (t.q[kids] < space.upper), axis=1)], ESCAPE_REACH * chk.endpoint_radius)
        assert (t.edge_d[kids] > p.d_safe).all() and (chk.distances(t.q[kids]) > p.d_safe).all()
        assert pl.edges_valid(np.repeat(s0[None], len(kids), axis=0), t.q[kids]).all()
        Q = np.array([space.read(s) for s in ss.getSolutionPath().getStates()])
        assert verify_path(space.to_full(Q), gt, sc).valid


@pytest.mark.parametrize("family, index, end", [("random16", 5, 0), ("dynamic16", 40, 1)])
def test_dynamic_prm_joins_a_refused_endpoint_by_checked_edges_alone(hand, model, gt, family, index, end):
    """random16 train problem 5's start and dynamic16 train problem 40's goal are refused by the model
    and admitted on the exact geometry. DynamicPRMstar joins that endpoint to the roadmap only by its
    escape nodes, each at the end of an edge checked in full and accepted by the model: the path's
    first (last) segment ends at one of them. It verifies on the exact geometry. Once the obstacles
    move, those edges are no longer taken as checked. With ``escape_edges=0`` there are none and the
    endpoint joins its nearest nodes."""
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path(f"{family}/train") / f"problem_{index:04d}.toml", validate=False)
    sc = p.scene_at(0)
    for escape in (4, 0):
        ss, space, chk = make_setup(hand, p.start, p.goal, sc, p.d_safe, p.joints, model, groundtruth=gt)
        q = space.from_full((p.start, p.goal)[end])
        assert chk.distances(q) <= p.d_safe and chk.valid(q[None])[0]
        # the roadmap's own path (tightening would move its waypoints off the roadmap's nodes)
        pl = planning.make_planner("DynamicPRMstar", ss.getSpaceInformation(), seed=0, escape_edges=escape, tighten=False)
        ss.setPlanner(pl)
        assert ss.solve(20.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
        Q = np.array([space.read(s) for s in ss.getSolutionPath().getStates()])
        assert verify_path(space.to_full(Q), gt, sc).valid
        if escape == 0:
            assert "escape_edges" not in pl.counters and pl._escapes == (None, None)
            continue
        x = pl._escapes[end]
        assert x is not None and 1 <= len(x[1]) == pl.counters["escape_edges"] <= escape
        np.testing.assert_array_equal(pl.roadmap.q[x[1]], x[2])
        assert (chk.distances(x[2]) > p.d_safe).all()
        assert pl.edges_valid(np.repeat(q[None], len(x[2]), axis=0), x[2]).all()
        step = Q[1] if end == 0 else Q[-2]
        assert np.abs(x[2] - step).max(axis=1).min() < 1e-12  # the path leaves (reaches) it by an escape node
        # their edges were checked in this scene only: moved obstacles (or the online loop) join it as before
        assert pl._escape_nodes(end, q) is not None
        sc.set_points(sc.points + 1e-4, radii=sc.radii)
        assert pl._escape_nodes(end, q) is None
        sc.set_points(sc.points - 1e-4, radii=sc.radii)


def test_admit_follows_the_checkers_decision(hand, model):
    """admit: a state whose learned distance is within d_safe is valid where the checker's decision
    (isValid's) says so, its distance then the next float above d_safe; others keep theirs."""
    problem = open_hand_to_fist()
    ss, si, space, chk = simple_setup(hand, model, problem)
    p = planning.make_planner("DSRRTstar", si)
    p._bind()
    Q = np.random.default_rng(2).uniform(space.lower, space.upper, (200, space.dim))
    d = chk.distances(Q)
    ok, d2 = p.admit(Q, d)
    np.testing.assert_array_equal(ok, (d > chk.d_safe) | chk.valid(Q))
    np.testing.assert_array_equal(d2[d > chk.d_safe], d[d > chk.d_safe])
    chk.valid = lambda S: np.ones(len(S), dtype=bool)  # a decision that admits everything
    ok, d2 = p.admit(Q, d)
    low = d <= chk.d_safe
    assert ok.all() and low.any() and np.all(d2[low] == np.nextafter(chk.d_safe, np.inf))


@pytest.mark.parametrize("name", SOLVERS)
def test_paper_planners_solve_where_only_the_decision_admits_states(hand, model, gt, name):
    """regrasp8's test problem 1: the fixed fingers' learned distance to the held rod is within d_safe
    in every configuration, and isValid (is_free: the exact capsule bounds prove those rows clear)
    admits start and goal. The paper planners judge their nodes the same way and solve it. (The
    checker of ``make_setup`` measures those constant rows exactly, so the plain learned checker
    here.)"""
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.planning.validity import BatchMotionValidator, HandValidityChecker
    from ompl_handnet.suite.generate import load_index, suite_path

    folder = suite_path("regrasp8/test")
    problem = load_scene(folder / load_index(folder)["problems"][1]["file"], validate=False)
    ss, si, space, chk = simple_setup(hand, model, problem)
    assert chk.frozen_groups and chk.distances(space.from_full(problem.start)) > chk.d_safe
    chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    ss.setStateValidityChecker(chk)
    si.setMotionValidator(BatchMotionValidator(si, chk))
    s = space.from_full(problem.start)
    assert chk.distances(s) <= chk.d_safe and chk.valid(s[None])[0]
    ss.setPlanner(planning.make_planner(name, si, seed=0))
    assert ss.solve(20.0).getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    check = verify_path(og.PathGeometric(ss.getSolutionPath()), gt, problem.scene, space=space)
    assert check.collision_free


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


def test_plan_with_the_refined_checker(model):
    """plan(checker="refined"): the model, exact near the margin; the path verifies; a bad name is refused."""
    from ompl_handnet import plan

    problem = middle_finger_2d()
    r = plan(problem.start, problem.goal, problem.scene, planner="RRTConnect", time_limit=10.0, seed=1, model=model,
             joints=problem.joints, checker="refined")
    assert r.solved and r.exact_valid, r.status
    with pytest.raises(ValueError, match="checker must be one of"):
        plan(problem.start, problem.goal, problem.scene, planner="RRTConnect", checker="nope")


def test_plan_seed_repeats_ompl_planners(model):
    """plan(seed=s) reseeds OMPL's random generators: an OMPL planner's path repeats, another seed differs."""
    from ompl_handnet import plan

    problem = middle_finger_2d()
    kw = dict(planner="RRTConnect", time_limit=5.0, model=model, joints=problem.joints, verify=False)
    a, b, c = (plan(problem.start, problem.goal, problem.scene, seed=s, **kw) for s in (5, 5, 6))
    assert a.solved and b.solved and c.solved
    assert np.array_equal(a.path, b.path)
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path)


@pytest.mark.parametrize("planner", ["DSRRTstar", "DynamicPRMstar", "RRTConnect"])
def test_plan_one_call(model, planner):
    from ompl_handnet import plan

    problem = open_hand_to_fist()
    # RRTConnect at its default range: with range 0.5 some of OMPL's random streams leave its start
    # tree stuck for over 30 s
    r = plan(problem.start, problem.goal, problem.scene, planner=planner, time_limit=30.0, seed=1, model=model)
    assert r.solved and r.exact_valid, r.status
    assert r.path.shape[1] == 16 and r.path.shape[0] >= 2
    np.testing.assert_allclose(r.path[0], problem.start)
    np.testing.assert_allclose(r.path[-1], problem.goal, atol=1e-3)
    assert r.length > np.linalg.norm(problem.goal - problem.start) and r.planner == planner


def test_plan_verify_modes(model, gt):
    """plan() certifies its result by default; "sample" samples it; False leaves it unchecked (None)."""
    from ompl_handnet import plan
    from ompl_handnet.planning.verify import verify_path

    problem = middle_finger_2d()
    kw = dict(planner="DynamicPRMstar", joints=problem.joints, time_limit=5.0, seed=0, model=model)
    r = plan(problem.start, problem.goal, problem.scene, **kw)
    assert r.solved and r.exact_valid and r.clearance_bound > 0 and r.verify_time > 0
    check = verify_path(r.path, gt, problem.scene)
    assert check.certified and check.clearance_bound == r.clearance_bound
    s = plan(problem.start, problem.goal, problem.scene, verify="sample", **kw)
    assert s.exact_valid and np.isnan(s.clearance_bound) and s.min_exact_distance > 0
    n = plan(problem.start, problem.goal, problem.scene, verify=False, **kw)
    assert n.solved and n.exact_valid is None and n.verify_time == 0 and np.isnan(n.min_exact_distance)
    with pytest.raises(ValueError, match="verify must be one of 'certify', 'sample' or False"):
        plan(problem.start, problem.goal, problem.scene, verify=True, **kw)


def test_plan_simplifies_before_it_verifies(model, gt):
    """plan(simplify=True) returns OMPL's simplification of the same solution (same seed): no longer, the
    same ends, certified on the exact geometry; its time is reported apart from the solve's."""
    from ompl_handnet import plan
    from ompl_handnet.planning.verify import verify_path

    problem = open_hand_to_fist()
    kw = dict(planner="RRTConnect", time_limit=30.0, seed=1, model=model)
    raw = plan(problem.start, problem.goal, problem.scene, **kw)
    simp = plan(problem.start, problem.goal, problem.scene, simplify=True, **kw)
    assert raw.exact_valid and simp.exact_valid and raw.simplify_time == 0 and simp.simplify_time > 0
    assert simp.length <= raw.length + 1e-9
    np.testing.assert_allclose(simp.path[[0, -1]], raw.path[[0, -1]])
    assert verify_path(simp.path, gt, problem.scene).certified
    assert plan(problem.start, problem.goal, problem.scene, simplify=0.5, **kw).exact_valid  # at most 0.5 s


@pytest.mark.parametrize("planner", ALL)
@pytest.mark.parametrize("problem_fn", [middle_finger_2d, open_hand_to_fist])
def test_plan_one_call_every_planner(model, planner, problem_fn):
    from ompl_handnet import plan

    problem = problem_fn()
    params = {"range": 0.5} if planner == "RRTConnect" and problem.joints is None else {}
    r = plan(problem.start, problem.goal, problem.scene, planner=planner, joints=problem.joints,
             time_limit=30.0 if planner in SOLVERS else 1.0, seed=0, model=model, **params)
    assert r.status != "Crash"
    assert not r.solved or r.exact_valid  # an exact solution is a verified one
    if planner in SOLVERS:
        assert r.solved and r.exact_valid
    np.testing.assert_allclose(r.path[0], problem.start)


def _moved_onto_path(hand, model, planner_name):
    """Plan the 2-D problem without the obstacle, then put the problem's sphere on the path."""
    problem = middle_finger_2d()
    empty = middle_finger_2d()
    empty.scene = Scene()
    ss, si, space, chk = simple_setup(hand, model, empty)
    p = planning.make_planner(planner_name, si, seed=0)
    ss.setPlanner(p)
    ss.solve(10.0)
    assert ss.haveExactSolutionPath()
    path = np.array([space.read(s) for s in og.PathGeometric(ss.getSolutionPath()).getStates()])
    new_chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    dense = np.concatenate([space.motion_states(a, b) for a, b in zip(path[:-1], path[1:])])
    assert not new_chk.valid(dense).all(), "the moved obstacle must invalidate the current path"
    return problem, space, p, path


def test_dsrrtstar_dynamic_loop(hand, model, gt):
    """An obstacle moved onto the current path invalidates it; the next step returns a valid detour."""
    problem, space, p, _ = _moved_onto_path(hand, model, "DSRRTstar")
    s0 = space.from_full(problem.start)
    p.replan_time = 5.0  # this step may expand the tree (the default is the 20 ms of a control loop)
    r = p.step(s0, problem.scene)
    assert r.feasible and r.replanned
    np.testing.assert_allclose(r.path[0], s0)
    np.testing.assert_allclose(r.path[-1], space.from_full(problem.goal), atol=1e-3)
    assert verify_path(space.to_full(r.path), gt, problem.scene, resolution=0.01).collision_free
    assert np.linalg.norm(r.waypoint - s0) <= p.online_speed * 0.005 + 1e-9
    # the robot follows it to the goal, the obstacle oscillating (the authors' x += 0.018 sin(k/20)),
    # with a control loop's replanning budget again
    p.replan_time = 0.02
    q, X0 = s0.copy(), problem.scene.points.copy()
    for k in range(600):
        X = X0.copy()
        X[:, 0] += 0.018 * np.sin(k / 20)
        problem.scene.set_points(X, t=k * 0.005)
        r = p.step(q, problem.scene)
        q = r.waypoint
        if np.linalg.norm(q - space.from_full(problem.goal)) < 0.02:
            break
    assert np.linalg.norm(q - space.from_full(problem.goal)) < 0.02, q


def test_dynamic_prm_update_and_query(hand, model, gt):
    problem, space, p, old = _moved_onto_path(hand, model, "DynamicPRMstar")
    info = p.update(problem.scene)
    assert info["unchecked"] > 0 or info["moved"] > 0
    s0, g0 = space.from_full(problem.start), space.from_full(problem.goal)
    path = p.query(s0, g0)
    assert path is not None
    np.testing.assert_allclose(path[[0, -1]], np.stack([s0, g0]))
    assert verify_path(space.to_full(path), gt, problem.scene, resolution=0.01).collision_free
    with pytest.raises(ValueError):
        p.query(np.array([0.0, np.nan]), g0)


def test_ilqr_reports_without_crashing(hand, model):
    """iLQR (the paper's baseline, 0 % success there) returns a trajectory, exact only when valid."""
    problem = middle_finger_2d()
    ss, si, space, chk = simple_setup(hand, model, problem)
    ss.setPlanner(og.ILQR(si, max_iterations=20))
    status = ss.solve(5.0)
    assert status.getStatus() in (ob.PlannerStatus.EXACT_SOLUTION, ob.PlannerStatus.APPROXIMATE_SOLUTION)
    assert ss.getSolutionPath().getStateCount() >= ss.getPlanner().horizon


def test_plan_command_line(tmp_path):
    import json
    import subprocess
    import sys

    problem = middle_finger_2d()
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"start": problem.start.tolist(), "goal": problem.goal.tolist(), "joints": problem.joints,
                             "obstacles": {"points": problem.scene.points.tolist(), "radii": problem.scene.radii.tolist()}}))
    out = tmp_path / "path.csv"
    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "plan", str(f), "--seed", "0", "--simplify", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "verified collision-free on the exact geometry True" in r.stdout and "simplified in" in r.stdout
    assert np.loadtxt(out, delimiter=",").shape[1] == 16
    bad = tmp_path / "bad.json"
    bad.write_text('{"start": [0, 0]}')
    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "plan", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "missing key 'goal'" in r.stderr


def test_the_trees_distance_matrix_is_the_euclidean_one(rng):
    """distance_matrix (one BLAS product) against the broadcast norm: within 1e-12 rad on joint-range
    values, never negative or NaN for coincident rows, and the nearest row is the same."""
    from ompl_handnet.planning.planners.tree import distance_matrix

    A, B = rng.uniform(-0.5, 1.7, (40, 16)), rng.uniform(-0.5, 1.7, (300, 16))
    B[7] = A[3]  # coincident rows
    D, ref = distance_matrix(A, B), np.linalg.norm(A[:, None] - B[None], axis=2)
    assert D.shape == (40, 300) and np.isfinite(D).all() and (D >= 0).all()
    np.testing.assert_allclose(D, ref, atol=1e-7)  # rows that coincide: up to ~1e-7 (the squares' rounding)
    far = ref > 1e-3
    np.testing.assert_allclose(D[far], ref[far], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(D.argmin(axis=1), ref.argmin(axis=1))
    assert distance_matrix(A[:0], B).shape == (0, 300)
