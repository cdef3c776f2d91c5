"""OMPL integration: the learned checker inside OMPL's planners, Benchmark, and bad input."""
import numpy as np
import pytest
from ompl import base as ob
from ompl import geometric as og
from ompl import tools as ot
from ompl import util as ou

from ompl_handnet.groundtruth import GroundTruth
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import (BatchMotionValidator, ExactValidityChecker, HandValidityChecker,
                                   RefinedValidityChecker, Scene, make_space, verify_path)
from ompl_handnet.planning.problems import open_hand_to_fist

from conftest import points_near_hand


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def setup(hand, model, problem, batch=True, resolution=0.03):
    # 0.03 rad between checked states while planning; verify_path re-checks every path at 0.01 rad
    space = make_space(hand, resolution=resolution)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    ss.setStateValidityChecker(chk)
    if batch:
        si.setMotionValidator(BatchMotionValidator(si, chk))
    ss.setStartAndGoalStates(space.new_state(si, problem.start), space.new_state(si, problem.goal), 1e-3)
    return ss, si, space, chk


@pytest.mark.parametrize("planner", ["RRTConnect", "RRTstar"])
def test_ompl_planners_solve_open_hand_to_fist(hand, model, gt, planner):
    from ompl_handnet.planning.api import seed_ompl

    problem = open_hand_to_fist()
    seed_ompl({"RRTConnect": 0, "RRTstar": 1}[planner])  # the same run every time (solved in 2 s / 8 s here)
    ss, si, space, chk = setup(hand, model, problem)
    assert not chk.valid(space.motion_states(problem.start, problem.goal)).all()  # the straight line is blocked
    p = getattr(og, planner)(si)
    if planner == "RRTstar":  # RRTConnect at its default range (0.5 rad took it 30 s on some RNG streams);
        p.setRange(0.5)  # RRT* at 0.5 rad (at its default, 1.3 rad, it found no path in 60 s on one)
    if planner == "RRTstar":  # stop at the first solution (any cost satisfies)
        obj = ob.PathLengthOptimizationObjective(si)
        obj.setCostThreshold(ob.Cost(float("inf")))
        ss.setOptimizationObjective(obj)
    ss.setPlanner(p)
    status = ss.solve(60.0)
    assert ss.haveExactSolutionPath(), status
    path = og.PathGeometric(ss.getSolutionPath())
    check = verify_path(path, gt, problem.scene, resolution=0.01, space=space)
    assert check.collision_free, check.min_distance
    assert chk.errors == 0


def test_prmstar_and_simple_setup(hand, model, gt):
    from ompl_handnet.planning.problems import middle_finger_2d

    problem = middle_finger_2d()
    space = make_space(hand, joints=problem.joints, fixed=problem.start)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    ss.setStateValidityChecker(chk)
    si.setMotionValidator(BatchMotionValidator(si, chk))
    ss.setStartAndGoalStates(space.new_state(si, problem.start[problem.joints]),
                             space.new_state(si, problem.goal[problem.joints]), 1e-3)
    obj = ob.PathLengthOptimizationObjective(si)
    obj.setCostThreshold(ob.Cost(float("inf")))  # the first solution is good enough: stop there, not at a time
    ss.setOptimizationObjective(obj)  # (a fixed 2 s was too short for a 2-D PRM* on a busy machine)
    ss.setPlanner(og.PRMstar(si))
    ss.solve(30.0)
    assert ss.haveExactSolutionPath()
    check = verify_path(og.PathGeometric(ss.getSolutionPath()), gt, problem.scene, space=space)
    assert check.collision_free


def test_benchmark_runs_with_the_checker(hand, model, tmp_path):
    problem = open_hand_to_fist()
    ss, si, space, chk = setup(hand, model, problem)
    b = ot.Benchmark(ss, "checker")
    b.addPlanner(og.RRTConnect(si))
    b.benchmark(ot.Request(5.0, 1024.0, 2, 0.05, False, False, False))
    log = tmp_path / "bench.log"
    b.saveResultsToFile(str(log))
    text = log.read_text()
    assert "geometric_RRTConnect" in text and "2 runs" in text
    assert chk.errors == 0


def test_checker_agrees_with_ground_truth(hand, model, gt, rng):
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    X = points_near_hand(rng, 4)
    scene = Scene(X, 0.004)
    chk = HandValidityChecker(si, model, scene, 0.0, space=space)
    S = hand.sample(10_000, rng)
    learned = chk.valid(S)
    exact = gt.min_distance(S, X, np.full(4, 0.004)) > 0
    assert (learned == exact).mean() >= 0.97


@pytest.mark.parametrize("joints,precision", [(None, "float32"), ([0, 1, 2, 3, 12, 13, 14, 15], "float32"),
                                              (None, "bfloat16")])
def test_isvalid_is_the_batched_decision_state_by_state(hand, model, rng, joints, precision):
    """OMPL's one-state isValid and the batched ``valid`` (checkMotion's) give the same answers, on
    the whole hand and on a subspace (inactive joints from ``fixed``), in the compiled path and in
    torch's (bfloat16)."""
    space = make_space(hand, joints=joints)
    si = ob.SpaceInformation(space.space)
    chk = HandValidityChecker(si, model, Scene(points_near_hand(rng, 6), 0.004), 0.005, space=space,
                              precision=precision)
    si.setStateValidityChecker(chk)
    si.setup()
    S = space.from_full(hand.sample(300, rng))
    st = si.allocState()

    def one_by_one():
        out = []
        for s in S:
            space.write(st, s)
            out.append(chk.isValid(st))
        return np.array(out)

    batch = chk.valid(S)
    np.testing.assert_array_equal(one_by_one(), batch)
    assert 0 < batch.mean() < 1 and chk.errors == 0
    chk.scene.set_points(chk.scene.points + 0.02)  # a moved cloud: the one-state call sees it
    moved = chk.valid(S)
    assert (moved != batch).any()
    np.testing.assert_array_equal(one_by_one(), moved)


def test_batched_motion_validator_matches_the_default(hand, model, rng):
    space = make_space(hand, resolution=0.02)
    default_si = ob.SpaceInformation(space.space)
    batched_si = ob.SpaceInformation(space.space)
    scene = Scene(points_near_hand(rng, 3), 0.005)
    c1 = HandValidityChecker(default_si, model, scene, 0.005, space=space)
    c2 = HandValidityChecker(batched_si, model, scene, 0.005, space=space)
    default_si.setStateValidityChecker(c1)
    batched_si.setStateValidityChecker(c2)
    batched_si.setMotionValidator(BatchMotionValidator(batched_si, c2))
    default_si.setup()
    batched_si.setup()
    a, b = default_si.allocState(), default_si.allocState()
    agree, valid = 0, 0
    A = hand.sample(1000, rng)
    B = A + rng.normal(scale=0.06, size=A.shape)
    B = np.clip(B, hand.lower, hand.upper)
    for x, y in zip(A, B):
        space.write(a, x)
        space.write(b, y)
        r1, r2 = default_si.checkMotion(a, b), batched_si.checkMotion(a, b)
        agree += r1 == r2
        valid += r1
    assert agree == 1000
    assert 50 < valid < 950  # both outcomes occur


def test_exact_checker_interface(hand, gt, rng):
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    problem = open_hand_to_fist()
    chk = ExactValidityChecker(si, gt, problem.scene, 0.005, space=space)
    s = space.new_state(si, problem.start)
    assert chk.isValid(s)
    assert chk.clearance(s) == pytest.approx(gt.min_distance(problem.start, problem.scene.points, problem.scene.radii) - 0.005)
    g = chk.clearance_gradient(s)
    assert g.shape == (16,) and np.isfinite(g).all()
    S = hand.sample(5, rng)
    assert chk.distances(S).shape == (5,) and chk.gradients(S).shape == (5, 16)
    np.testing.assert_array_equal(chk.screen(S), chk.distances(S))  # exact: screening is the answer


def test_refined_checker_is_exact_near_the_margin(hand, model, gt, rng):
    """Within the band the refined checker answers with the exact distance; outside it, the model's.
    On states near the obstacles (many within a few mm of d_safe) its validity equals the exact one
    wherever the model's error is below the band, and it never differs from exact inside the band."""
    problem = open_hand_to_fist()
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    learned = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    ref = RefinedValidityChecker(si, model, gt, problem.scene, problem.d_safe, space=space, band=0.003)
    # states along the blocked straight segment: many near the boundary
    S = space.motion_states(problem.start, problem.goal)
    S = np.concatenate([S, S + rng.normal(0, 0.02, S.shape)])
    S = np.clip(S, space.lower, space.upper)
    dl, dr = learned.distances(S), ref.distances(S)
    de = gt.min_distance(space.to_full(S), problem.scene.points, problem.scene.radii)
    near = np.abs(dl - problem.d_safe) < 0.003
    assert near.any() and (~near).any()
    np.testing.assert_allclose(dr[near], de[near], atol=1e-9)  # the exact answer in the band
    np.testing.assert_array_equal(dr[~near], dl[~near])  # the model's elsewhere
    assert ref.refined == near.sum()
    assert (ref.valid(S) == (de > problem.d_safe))[np.abs(dl - de) < 0.003].all()
    d, g = ref.distances_and_gradients(S[:5])
    np.testing.assert_array_equal(g, learned.gradients(S[:5]))  # gradients stay the model's
    with pytest.raises(ValueError, match="band"):
        RefinedValidityChecker(si, model, gt, problem.scene, problem.d_safe, space=space, band=float("nan"))


def test_learned_checker_decides_exactly_near_the_start_and_goal(hand, model, gt):
    """random16 train problem 5's start is free on the exact geometry (5.8 mm, d_safe 5 mm) and refused
    by the model (3.9 mm): the learned checker of ``make_setup`` accepts it (its exact decision near
    the endpoints), isValid and the batched call alike, while refused states further than the radius
    stay refused; the plain checker refuses the start. Bad endpoints are refused with a clear error."""
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path("random16/train") / "problem_0005.toml", validate=False)
    sc = p.scene_at(0)
    ss, space, chk = make_setup(hand, p.start, p.goal, sc, p.d_safe, p.joints, model, groundtruth=gt)
    s0 = space.from_full(p.start)
    plain = HandValidityChecker(ss.getSpaceInformation(), model, sc, p.d_safe, space=space)
    assert chk.distances(s0) < p.d_safe < gt.min_distance(p.start, sc.points, sc.radii)
    assert not plain.valid(s0[None])[0] and not plain.isValid(space.new_state(ss.getSpaceInformation(), s0))
    assert chk.valid(s0[None])[0] and chk.isValid(space.new_state(ss.getSpaceInformation(), s0))
    assert chk.endpoint_exact == 2
    rng = np.random.default_rng(0)
    S = np.clip(s0 + rng.normal(0, 0.5, (400, space.dim)), space.lower, space.upper)
    far = np.linalg.norm(space.expand(S)[:, None] - chk._endpoints[None], axis=2).min(axis=1) > 0.25
    refused = ~plain.valid(S)
    assert (refused & far).any()
    np.testing.assert_array_equal(chk.valid(S)[far], plain.valid(S)[far])  # the model's answer away from them
    ends = space.expand(s0[None])
    with pytest.raises(ValueError, match=r"endpoints must have shape \(16,\) or \(B, 16\)"):
        chk.decide_endpoints_exactly(np.zeros((2, 3)), gt)
    with pytest.raises(ValueError, match="endpoints contains NaN"):
        chk.decide_endpoints_exactly(np.where(np.arange(16) == 3, np.nan, ends), gt)
    for bad, match in ((-1.0, "radius must be >= 0"), (float("nan"), "radius must be finite"),
                       ([0.1, 0.2], "radius must be a number")):
        with pytest.raises(ValueError, match=match):
            chk.decide_endpoints_exactly(ends, gt, radius=bad)
    with pytest.raises(TypeError):
        chk.decide_endpoints_exactly(ends, gt, raduis=0.25)  # a misspelt keyword


def test_learned_checker_decides_the_frozen_rows_exactly(hand, model, gt):
    """regrasp8_s1_0003 (middle and ring move): the fixed fingers' learned distance to the held object (4.59 mm) is below
    d_safe (5 mm), the exact one above (5.11 mm), so the model refuses every state of the 8-D
    space. The learned checker of ``make_setup`` measures those rows on the exact geometry (once per
    scene) and asks the model for the rest: it accepts the start, its distances are the smaller of
    the model's moving rows and the exact frozen rows, and a scene that moves is measured anew."""
    from ompl_handnet.planning.api import make_setup
    from ompl_handnet.planning.scenefile import load_scene
    from ompl_handnet.suite.generate import suite_path

    p = load_scene(suite_path("regrasp8/test") / "problem_0003.toml", validate=False)
    sc = p.scene_at(0)
    ss, space, chk = make_setup(hand, p.start, p.goal, sc, p.d_safe, p.joints, model, groundtruth=gt)
    si = ss.getSpaceInformation()
    assert len(chk.frozen_groups) == 3 and "palm" in chk.frozen_groups  # the palm and the two fixed fingers
    assert not any(set(map(int, hand.group_joints[g])) & set(map(int, space.joints)) for g in chk.frozen_groups)
    frozen = [hand.groups.index(g) for g in chk.frozen_groups]
    cols = gt.distance_columns(space.fixed, sc.points, sc.radii)[0]
    pairs = [k for k, (a, b) in enumerate(hand.group_pairs) if a in chk.frozen_groups and b in chk.frozen_groups]
    exact = min(cols[pairs].min(), cols[len(hand.group_pairs) + np.array(frozen)].min())
    plain = HandValidityChecker(si, model, sc, p.d_safe, space=space)
    s0 = space.from_full(p.start)
    assert plain.distances(s0) < p.d_safe < exact
    assert chk.valid(s0[None])[0] and chk.isValid(space.new_state(si, s0))
    rng = np.random.default_rng(0)
    S = np.clip(s0 + rng.normal(0, 0.3, (200, space.dim)), space.lower, space.upper)
    moving = model.excluding(chk.frozen_groups).min_distance(space.expand(S), sc.points, radii=sc.radii,
                                                             precision="float32")
    np.testing.assert_allclose(chk.distances(S), np.minimum(moving, exact), atol=1e-9)
    np.testing.assert_array_equal(chk.valid(S), np.minimum(moving, exact) > p.d_safe)
    d, g = chk.distances_and_gradients(S)
    np.testing.assert_allclose(d, chk.distances(S), atol=1e-9)
    assert np.isfinite(g).all() and g.shape == (200, space.dim)
    before = chk._frozen()
    sc.set_points(sc.points + np.array([0.0, 0.0, 0.002]), radii=sc.radii)  # the object moves: measured anew
    cols = gt.distance_columns(space.fixed, sc.points, sc.radii)[0]
    assert chk._frozen() == pytest.approx(min(cols[pairs].min(), cols[len(hand.group_pairs) + np.array(frozen)].min()))
    assert chk._frozen() != before
    ss16, _, chk16 = make_setup(hand, p.start, p.goal, sc, p.d_safe, None, model, groundtruth=gt)
    assert chk16.frozen_groups == () and chk16._model is model  # 16-D: the palm alone stays learned
    from ompl_handnet.groundtruth import GroundTruth

    with pytest.raises(ValueError, match="ground truth is for hand 'allegro_right'"):
        plain.decide_frozen_exactly(GroundTruth("allegro_right", workers=0))


def test_small_batches_run_torch_on_one_thread(model):
    """Planner-sized queries run on one torch intra-op thread (robust on a busy machine), restored after."""
    import torch

    from ompl_handnet.learn.threads import SMALL_BATCH, small_batch_threads

    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with small_batch_threads(10):
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with small_batch_threads(SMALL_BATCH):
            assert torch.get_num_threads() == 2
        model.min_distance(np.repeat(((model.hand.lower + model.hand.upper) / 2)[None], 3, axis=0))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(n)


def test_screening_is_close_to_the_checkers_answer(hand, model, rng):
    """screen() may use bfloat16 for large batches: within 2 mm of the float32 distances (measured: 0.8 mm)."""
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    problem = open_hand_to_fist()
    chk = HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    S = hand.sample(6000, rng)  # enough network rows for bfloat16 (where the CPU has it)
    assert np.abs(chk.screen(S) - chk.distances(S)).max() < 2e-3
    assert isinstance(chk.screen(S[0]), float)


def test_bad_input(hand, model, right_hand):
    space = make_space(hand)
    si = ob.SpaceInformation(space.space)
    chk = HandValidityChecker(si, model, None, 0.005, space=space)  # empty scene: self-collision only
    with pytest.raises(ValueError, match="shape"):
        chk.distances(np.zeros((3, 15)))
    with pytest.raises(ValueError, match="NaN"):
        chk.distances(np.full(16, np.nan))
    with pytest.raises(ValueError, match="shape"):
        chk.screen_free(np.zeros((3, 15)))
    with pytest.raises(ValueError, match="NaN"):
        chk.screen_free(np.full(16, np.nan))
    with pytest.raises(ValueError, match="shape"):
        space.write(si.allocState(), np.zeros(3))
    s = si.allocState()
    space._buffer.write(s, np.full(16, np.nan))  # a NaN state reaching the callback from OMPL
    assert chk.isValid(s) is False and chk.clearance(s) == -np.inf
    with pytest.raises(ValueError, match="hand 'allegro_left'"):
        HandValidityChecker(ob.SpaceInformation(make_space(right_hand).space), model, None, 0.005,
                            space=make_space(right_hand))
    small = make_space(hand, joints=[5, 6])
    with pytest.raises(ValueError, match="dimension"):
        HandValidityChecker(si, model, None, 0.005, space=small)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        Scene(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        Scene([])  # a malformed empty cloud; an explicit (0, 3) cloud is "self-collision only"
    empty = HandValidityChecker(si, model, Scene(np.zeros((0, 3))), 0.005, space=space)
    q_open = np.clip(np.zeros(16), hand.lower, hand.upper)
    assert empty.distances(q_open) == pytest.approx(chk.distances(q_open))
    with pytest.raises(ValueError, match="joints"):
        make_space(hand, joints=[3, 3])


def test_exceptions_inside_callbacks_do_not_reach_ompl(hand, model):
    problem = open_hand_to_fist()
    ss, si, space, chk = setup(hand, model, problem, batch=False)

    def boom(Q):
        raise RuntimeError("model crashed")

    chk._min_distance = chk._free = chk._one_free = boom  # every query path
    ss.setPlanner(og.RRTConnect(si))
    status = ss.solve(0.5)  # every state invalid: no solution, but no exception either
    assert not ss.haveExactSolutionPath()
    assert chk.errors > 0
