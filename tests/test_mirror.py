"""The right hand as the left one's mirror image: the kinematic map, the mirrored model, planning on it."""
import numpy as np
import pytest

from ompl_handnet.groundtruth import GroundTruth
from ompl_handnet.hand import Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.mirror import Mirror, problem_for


@pytest.fixture(scope="module")
def mirror(right_hand):
    return Mirror(right_hand)


@pytest.fixture(scope="module")
def models():
    return DistanceModel.load("allegro_left"), DistanceModel.load("allegro_right")


@pytest.fixture(scope="module")
def right_gt(right_hand):
    g = GroundTruth(right_hand, workers=0, progress=False)
    yield g
    g.close()


def test_declared_mirror_holds(mirror, right_hand):
    assert mirror.source.name == "allegro_left"
    assert list(np.flatnonzero(mirror.joint_signs < 0)) == [0, 4, 8]
    assert list(mirror.point_signs) == [1, -1, 1]
    q = right_hand.sample(4, 3)
    np.testing.assert_allclose(mirror.poses(mirror.source.fk(mirror.q(q))), right_hand.fk(q), atol=1e-12)
    np.testing.assert_array_equal(mirror.q(mirror.q(q)), q)  # its own inverse
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 16\)"):
        mirror.q(np.zeros((2, 15)))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        mirror.points(np.zeros(4))
    with pytest.raises(ValueError, match="Q contains NaN"):
        mirror.q(np.full(16, np.nan))
    with pytest.raises(ValueError, match="X contains NaN or inf"):
        mirror.points([[0.0, np.inf, 0.0]])
    with pytest.raises(ValueError, match="not declared as another hand's mirror image"):
        Mirror(mirror.source)


def test_wrong_declaration_is_refused(right_hand, tmp_path):
    text = right_hand.spec.source.read_text().replace('negate = ["joint_0.0", "joint_4.0", "joint_8.0"]',
                                                       'negate = ["joint_0.0"]')
    (tmp_path / "hand.toml").write_text(text)
    with pytest.raises(ValueError, match="is not allegro_left's mirror image as declared"):
        Mirror(Hand.load(tmp_path / "hand.toml"))
    (tmp_path / "hand.toml").write_text(text.replace('axis = "y"', 'axis = "w"'))
    with pytest.raises(ValueError, match="mirror.axis"):
        Hand.load(tmp_path / "hand.toml")


def test_mirrored_model_answers_as_the_left_on_mirrored_inputs(models, mirror, rng):
    """The right model is the left one composed with the mirror: same float32 answers, gradients mirrored."""
    left, right = models
    assert right.hand.name == "allegro_right" and right.metadata["mirrored_from"]["hand"] == "allegro_left"
    Q = right.hand.sample(300, rng)
    X = rng.uniform([-0.05, -0.1, -0.12], [0.15, 0.1, 0.12], (24, 3))
    np.testing.assert_allclose(right.self_distances(Q), left.self_distances(mirror.q(Q)), atol=1e-6)
    np.testing.assert_allclose(right.point_distances(Q, X), left.point_distances(mirror.q(Q), mirror.points(X)), atol=1e-6)
    for B in (1, 300):  # the compiled small-batch path and the batch path
        d, g, gx = right.min_distance(Q[:B], X, grad=True)
        dl, gl, gxl = left.min_distance(mirror.q(Q[:B]), mirror.points(X), grad=True)
        np.testing.assert_allclose(d, dl, atol=1e-6)
        np.testing.assert_allclose(g, mirror.q(gl), atol=1e-5)
        np.testing.assert_allclose(gx, mirror.points(gxl), atol=1e-5)


def test_mirrored_model_against_the_right_hands_ground_truth(models, right_gt, rng):
    """Measured on the right hand's own exact geometry (the full tables: docs/model_evaluation_allegro_right.md)."""
    _, right = models
    Q = right.hand.sample(400, rng)
    d, t = right.self_distances(Q).min(axis=1), right_gt.self_distances(Q).min(axis=1)
    assert np.mean(np.abs(d - t)) < 2e-3
    assert np.mean((d > 0) == (t > 0)) > 0.95
    X = rng.uniform([-0.05, -0.1, -0.12], [0.15, 0.1, 0.12], (400, 1, 3))
    dp, tp = right.point_distances(Q, X), right_gt.point_distances(Q, X)
    near = tp < 0.05
    assert np.mean(np.abs(dp - tp)[near]) < 2e-3


def test_mirror_model_refuses_other_hands(models):
    from ompl_handnet.learn.mirror import mirror_model

    left, right = models
    with pytest.raises(ValueError, match="already for 'allegro_right'"):
        mirror_model(right, "allegro_right")
    with pytest.raises(ValueError, match="not declared as another hand's mirror image"):
        mirror_model(right, "allegro_left")


def test_plan_on_the_right_hand(right_hand, right_gt):
    """The 16-D scene mirrored onto the right hand, planned with its mirrored model, verified on its geometry."""
    from ompl_handnet.planning import plan
    from ompl_handnet.planning.problems import open_hand_to_fist
    from ompl_handnet.planning.scenefile import problem_issue

    left = open_hand_to_fist()
    p = problem_for(left, right_hand)
    assert p.extra["hand"] == "allegro_right" and problem_issue(p, right_gt) is None
    np.testing.assert_array_equal(p.scene.points[:, 1], -left.scene.points[:, 1])
    assert problem_for(p, left_hand := Hand.load("allegro_left")).extra["hand"] == left_hand.name
    r = plan(p.start, p.goal, p.scene, planner="DynamicPRMstar", time_limit=5.0, d_safe=p.d_safe, seed=0,
             hand="allegro_right")
    assert r.solved and r.exact_valid and r.clearance_bound > 0
    with pytest.raises(ValueError, match="for hand 'allegro_left', not 'allegro_right'"):
        plan(p.start, p.goal, p.scene, hand="allegro_right", model=DistanceModel.load("allegro_left"))


def test_benchmark_config_hand_key(tmp_path):
    from pathlib import Path

    from ompl_handnet.benchmark.config import load_config

    cfg = load_config(Path(__file__).parent.parent / "benchmarks" / "configs" / "16d_static_right.cfg")
    assert cfg.hand == "allegro_right" and cfg.scene == "16d_static"
    bad = tmp_path / "bad.cfg"
    bad.write_text("[problem]\nsuite = fist16/test\nhand = allegro_right\n[benchmark]\ntime_limit = 1\nrun_count = 1\n"
                   "[planner]\nRRTConnect =\n")
    with pytest.raises(ValueError, match="'hand' is for a scene"):
        load_config(bad)
    bad.write_text(bad.read_text().replace("suite = fist16/test", "scene = 16d_static").replace("allegro_right", "nohand"))
    with pytest.raises(ValueError, match="nohand"):
        load_config(bad)


def test_mirror_command_reproduces_the_shipped_weights(run_cli, tmp_path):
    """`ompl-handnet mirror` on the shipped left weights gives the shipped right networks exactly."""
    from safetensors.torch import load_file

    from ompl_handnet.learn.model import shipped_weights

    rc, err = run_cli("mirror", "--weights", "allegro_left", "--hand", "allegro_right", "--out", tmp_path / "r.safetensors")
    assert rc == 0, err
    made, shipped = load_file(str(tmp_path / "r.safetensors")), load_file(str(shipped_weights("allegro_right")))
    assert made.keys() == shipped.keys()
    assert all(bool((made[k] == shipped[k]).all()) for k in made)
    rc, err = run_cli("mirror", "--weights", "allegro_left", "--hand", "allegro_left", "--out", tmp_path / "x.safetensors")
    assert rc == 2 and "not declared as another hand's mirror image" in err
