"""Exact path verification: the certified continuous check and the travel bounds it rests on."""
import numpy as np
import pytest

from ompl_handnet.planning import Scene
from ompl_handnet.planning.verify import verify_path


def test_travel_bound_holds_for_every_hull_vertex(hand, gt, rng):
    """No vertex of any body travels farther along a straight joint segment than MotionBounds says."""
    geo, mb = gt.geometry, gt.motion_bounds
    A = hand.sample(20, rng)
    B = np.clip(A + rng.normal(0, 0.3, A.shape), hand.lower, hand.upper)
    t = np.linspace(0, 1, 101)
    Q = (A[:, None] + t[None, :, None] * (B - A)[:, None]).reshape(-1, hand.dof)
    T = geo.body_poses(Q).reshape(len(A), len(t), len(geo.bodies), 4, 4)
    static = mb.travel(A, B)  # (S, G): lever arms from the joints' origins, any configuration
    bound = mb.travel(A, B, mb.axis_reach(A), mb.axis_reach(B))  # tightened from the axes at the ends
    assert bound.shape == (len(A), len(hand.groups)) and np.all(bound[:, hand.groups.index("palm")] == 0)
    assert np.all(bound <= static + 1e-15) and np.median(bound[:, 1:] / static[:, 1:]) < 0.97
    for m, body in enumerate(geo.bodies):
        x = np.einsum("stij,vj->stvi", T[:, :, m, :3, :3], body.vertices) + T[:, :, m, None, :3, 3]
        travelled = np.linalg.norm(np.diff(x, axis=1), axis=-1).sum(axis=1).max(axis=1)  # chords: <= the arc
        assert np.all(travelled <= bound[:, geo.body_group[m]] + 1e-12), body.name
    assert np.all(bound.max(axis=1) > 0)


def test_first_order_travel_bound_holds_and_is_tighter(hand, gt, rng):
    """The bound from the bodies' velocities at a segment's ends plus its second-order remainder
    (MotionBounds.end_data) is never below any hull vertex's travel, on segments from 0.005 to 1.5 rad,
    never above the lever arms' bound, and much tighter than it on short segments."""
    geo, mb = gt.geometry, gt.motion_bounds
    n = 60
    A = hand.sample(n, rng)
    step = rng.choice([0.005, 0.03, 0.1, 0.3, 0.8, 1.5], size=n)
    u = rng.normal(size=A.shape)
    B = np.clip(A + step[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True), hand.lower, hand.upper)
    arms = mb.travel(A, B, mb.axis_reach(A), mb.axis_reach(B))
    bound = mb.travel(A, B, mb.end_data(A), mb.end_data(B))
    assert bound.shape == arms.shape and np.all(bound <= arms)
    t = np.linspace(0, 1, 201)
    Q = (A[:, None] + t[None, :, None] * (B - A)[:, None]).reshape(-1, hand.dof)
    T = geo.body_poses(Q).reshape(n, len(t), len(geo.bodies), 4, 4)
    most = np.zeros_like(bound)
    for m, body in enumerate(geo.bodies):
        x = np.einsum("stij,vj->stvi", T[:, :, m, :3, :3], body.vertices) + T[:, :, m, None, :3, 3]
        g = geo.body_group[m]
        most[:, g] = np.maximum(most[:, g], np.linalg.norm(np.diff(x, axis=1), axis=-1).sum(axis=1).max(axis=1))
    assert np.all(most <= bound + 1e-12)
    short = (step <= 0.1)[:, None] & (most > 0)
    assert np.median(bound[short] / arms[short]) < 0.8
    with pytest.raises(ValueError, match="end_data"):
        mb.travel(A, B, mb.end_data(A), mb.axis_reach(B))


def test_travel_bounds_refuse_bad_input(hand, gt, rng):
    """The compiled travel bounds check no indices: bad configurations are refused before them."""
    mb = gt.motion_bounds
    A = hand.sample(3, rng)
    bad = A.copy()
    bad[1, 4] = np.nan
    for f in (mb.axis_reach, mb.end_data):
        with pytest.raises(ValueError, match="NaN"):
            f(bad)
        with pytest.raises(ValueError):
            f(A[:, :15])  # a wrong shape
    with pytest.raises(ValueError, match="NaN"):
        mb.travel(A, bad)
    with pytest.raises(ValueError):
        mb.travel(A, A[:, :15])
    with pytest.raises(ValueError, match="as many"):
        mb.travel(A, A[:2])
    ends = mb.end_data(A)
    ends[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        mb.travel(A, A, ends, mb.end_data(A))


def _hidden_collision(hand, gt, delta=2e-6):
    """A 0.01 rad segment of joint_0.0 and a point the index tip passes through only between its ends
    (penetration ``delta`` at the midpoint, free by ~12 µm at both ends)."""
    q = np.zeros(hand.dof)
    q[[1, 2]] = 0.3
    j = hand.joint_names.index("joint_0.0")
    qa, qb = q.copy(), q.copy()
    qa[j] -= 0.005
    qb[j] += 0.005
    geo, g = gt.geometry, hand.groups.index("index")
    tip = [m for m, b in enumerate(geo.bodies) if b.group == "index"][-1]
    T = geo.body_poses(np.stack([qa, q, qb]))[:, tip]
    c = T[:, :3, :3] @ geo.bodies[tip].center + T[:, :3, 3]
    v = (c[2] - c[0]) / np.linalg.norm(c[2] - c[0])
    a = np.cross(v, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    U = np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * np.cross(v, a)  # directions across the motion
    lo, hi = np.zeros(len(U)), np.full(len(U), 0.05)
    for _ in range(40):  # along each direction, the point at depth delta below the tip's surface
        s = 0.5 * (lo + hi)
        inside = gt.point_distances(q, c[1] + s[:, None] * U)[:, g] < -delta
        lo, hi = np.where(inside, s, lo), np.where(inside, hi, s)
    X = c[1] + lo[:, None] * U
    D = gt.point_distances(np.stack([qa, q, qb]), X).min(axis=2)
    hidden = np.flatnonzero((D[0] > 0) & (D[2] > 0) & (D[1] < 0))
    assert len(hidden), "no hidden collision found"
    return qa, qb, X[hidden[0]]


def test_certificate_finds_a_collision_between_samples(hand, gt):
    qa, qb, x = _hidden_collision(hand, gt)
    scene = Scene(x[None])
    path = np.stack([qa, qb])
    sampled = verify_path(path, gt, scene, resolution=0.01, method="sample")
    assert sampled.collision_free and sampled.n_states == 2  # the samples are the ends, both free
    assert not verify_path(path, gt, scene, resolution=0.005, method="sample").collision_free  # it is there
    check = verify_path(path, gt, scene)
    assert not check.collision_free and not check.certified and not check.valid
    assert check.min_distance < 0 and check.clearance_bound < 0


def test_certified_path_agrees_with_dense_sampling(hand, gt, rng):
    from ompl_handnet.planning.problems import open_hand_to_fist

    p = open_hand_to_fist()
    mid = 0.5 * (p.start + p.goal)
    mid[hand.joint_names.index("joint_0.0")] += 0.1
    path = np.stack([p.start, np.clip(mid, hand.lower, hand.upper), p.start])
    dense = verify_path(path, gt, Scene(), resolution=0.002, method="sample")
    check = verify_path(path, gt, Scene())
    assert check.certified == check.collision_free == dense.collision_free
    assert check.clearance_bound <= dense.min_distance + 1e-12  # a lower bound of the sampled minimum
    assert dense.min_distance <= check.min_distance + 1e-12  # the certificate evaluated fewer states
    assert check.n_states < dense.n_states
    with pytest.raises(ValueError, match="method must be one of certify, sample"):
        verify_path(path, gt, method="dense")


def test_certificate_with_a_margin(hand, gt):
    """Certified above a margin means clearance above it; the same free path is refused at a margin above
    its sampled clearance."""
    from ompl_handnet.planning.problems import open_hand_to_fist

    p = open_hand_to_fist()
    q1 = p.start.copy()
    q1[hand.joint_names.index("joint_13.0")] = hand.upper[hand.joint_names.index("joint_13.0")]  # thumb swings over
    path = np.stack([p.start, q1])
    dense = verify_path(path, gt, p.scene, resolution=0.001, method="sample")
    assert dense.valid and dense.min_distance > 0.002
    ok = verify_path(path, gt, p.scene, margin=0.5 * dense.min_distance)
    assert ok.certified and 0.5 * dense.min_distance < ok.clearance_bound <= dense.min_distance + 1e-12
    assert not verify_path(path, gt, p.scene, margin=dense.min_distance + 1e-4).collision_free


def test_distance_columns_equal_the_unpruned_distances(hand, gt, rng):
    """The per-column distances the certificate uses: sphere-pruned, bit-identical to every point measured."""
    from conftest import points_near_hand

    Q = hand.sample(30, rng)
    X = points_near_hand(rng, 20)
    r = rng.uniform(0, 0.01, len(X))
    D = gt.distance_columns(Q, X, r)
    ref = np.concatenate([gt.self_distances(Q), (gt.point_distances(Q, X) - r[None, :, None]).min(axis=1)], axis=1)
    assert D.shape == (30, len(hand.group_pairs) + len(hand.groups)) and np.array_equal(D, ref)
    assert np.array_equal(D.min(axis=1), gt.min_distance(Q, X, r))
    assert np.all(np.isinf(gt.distance_columns(Q)[:, len(hand.group_pairs):]))


def test_distance_columns_at_least_bound_only_the_columns_far_enough(hand, gt, rng):
    """With ``at_least``, a column is its measured distance wherever that is below ``at_least`` and
    otherwise a lower bound of it that is at least ``at_least`` (what the certificate needs); bad
    shapes are refused."""
    from conftest import points_near_hand

    Q = hand.sample(30, rng)
    X = points_near_hand(rng, 20)
    r = rng.uniform(0, 0.01, len(X))
    D = gt.distance_columns(Q, X, r)
    for level in (0.0, 0.01, 0.03, "mixed"):
        if level == "mixed":  # columns at -inf are not wanted: bounds (here with others measured)
            need = np.where(rng.random(D.shape) < 0.5, -np.inf, 0.02)
        else:
            need = np.full(D.shape, level) + rng.uniform(0, 0.01, D.shape)
        B = gt.distance_columns(Q, X, r, at_least=need)
        assert np.all(B <= D + 1e-12)  # never above the distance
        assert np.array_equal(B[D < need], D[D < need])  # measured where it is below the need
        assert np.all((B == D) | (B >= need))  # elsewhere at least the need
        assert (B < D).any()  # some columns were not measured
    with pytest.raises(ValueError, match="at_least must be"):
        gt.distance_columns(Q, X, r, at_least=np.zeros(3))
    with pytest.raises(ValueError, match="at_least must be"):
        gt.distance_columns(Q, X, r, at_least=np.full(D.shape, np.nan))
    with pytest.raises(TypeError):
        gt.distance_columns(Q, X, r, at_lest=np.zeros(D.shape))  # a misspelt keyword


def test_exact_decision_equals_the_distance_against_the_margin(hand, gt, rng):
    """``GroundTruth.is_free``: ``min_distance > d_safe``, state by state, whatever the margin; one
    configuration gives a bool; a bad margin is refused."""
    from ompl_handnet.planning.problems import open_hand_to_fist

    p = open_hand_to_fist()
    Q = np.clip(p.start + rng.normal(0, 0.4, (40, hand.dof)), hand.lower, hand.upper)
    X, r = p.scene.points, p.scene.radii
    d = gt.min_distance(Q, X, r)
    assert (d <= 0.005).any() and (d > 0.005).any()
    for d_safe in (0.0, 0.005, float(np.median(np.maximum(d, 0))), 0.03):
        np.testing.assert_array_equal(gt.is_free(Q, X, r, d_safe), d > d_safe)
    np.testing.assert_array_equal(gt.is_free(Q, d_safe=0.005), gt.min_distance(Q) > 0.005)
    assert gt.is_free(Q[0], X, r, 0.005) is bool(d[0] > 0.005)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="d_safe"):
            gt.is_free(Q, X, r, bad)
    with pytest.raises(ValueError, match="shape"):
        gt.is_free(Q[:, :3], X, r, 0.005)
    with pytest.raises(TypeError):
        gt.is_free(Q, X, r, dsafe=0.005)  # a misspelt keyword


def test_certification_gives_up_beyond_its_state_budget(hand, gt, monkeypatch):
    """A path that would need more states than the budget is reported not certified, not checked forever."""
    from ompl_handnet.planning import verify
    from ompl_handnet.planning.problems import open_hand_to_fist

    p = open_hand_to_fist()
    q1 = p.start.copy()
    q1[hand.joint_names.index("joint_13.0")] = hand.upper[hand.joint_names.index("joint_13.0")]
    path = np.stack([p.start, q1])  # free (test_certificate_with_a_margin); 16.7 mm from everything
    full = verify_path(path, gt, p.scene, margin=0.015)
    assert full.certified and full.n_states > 4
    monkeypatch.setattr(verify, "MAX_CERTIFY_STATES", 4)
    check = verify_path(path, gt, p.scene, margin=0.015)
    assert not check.certified and not check.collision_free and check.n_states <= 4
