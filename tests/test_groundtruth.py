"""Exact signed distances: sign convention, known configurations, pruning, determinism, MuJoCo."""
import numpy as np
import pytest

from ompl_handnet.groundtruth import GroundTruth
from ompl_handnet.sim import MujocoDistances

from conftest import points_near_hand

# A thumb-index pinch (index joint_1.0 varies; everything else fixed), hand-picked on this model:
# at joint_1.0 = 1.1 the tips are 8 mm apart, at 1.3 the index is pushed 4 mm into the thumb.
PINCH = np.zeros(16)
PINCH[:4] = [0.0, 1.1, 1.0, 1.0]
PINCH[12:] = [1.25, 0.2, -0.1, 1.7]


def col(gt, a, b):
    return gt.group_pairs.index((a, b))


def test_shapes(gt, rng):
    Q = gt.hand.sample(7, rng)
    X = points_near_hand(rng, 4)
    assert gt.self_distances(Q).shape == (7, 10)
    assert gt.self_distances(Q[0]).shape == (10,)
    assert gt.point_distances(Q, X).shape == (7, 4, 5)
    assert gt.point_distances(Q, np.broadcast_to(X, (7, 4, 3))).shape == (7, 4, 5)
    assert gt.point_distances(Q[0], X).shape == (4, 5)
    assert gt.point_distances(Q, np.zeros((0, 3))).shape == (7, 0, 5)
    assert gt.min_distance(Q).shape == (7,)
    assert isinstance(gt.min_distance(Q[0], X), float)


def test_open_hand_is_free(gt):
    d = gt.self_distances(np.clip(np.zeros(16), gt.hand.lower, gt.hand.upper))
    assert (d > 0.005).all(), d


def test_pinch_pushed_through(gt):
    ti = col(gt, "thumb", "index")
    q_push = PINCH.copy()
    q_push[1] = 1.3
    d_open, d_push = gt.self_distances(np.stack([PINCH, q_push]))
    assert d_open[ti] > 0.005
    assert -0.006 < d_push[ti] < -0.002  # penetration depth, negative
    others = np.delete(np.arange(10), ti)
    assert (d_push[others] > 0.005).all()  # only that pair collides
    assert gt.min_distance(q_push) == pytest.approx(d_push[ti])


def test_penetration_depth_is_a_separation_distance(gt):
    """EPA depth: moving the thumb out by |d| + 0.1 mm separates it, by |d| - 0.1 mm does not."""
    import coal

    q = PINCH.copy()
    q[1] = 1.3
    k = gt._kernel
    T = gt.geometry.body_poses(q)[0]
    names = gt.geometry.body_names
    i, j = names.index("link_3.0_tip"), names.index("link_15.0_tip")
    tf = lambda M: coal.Transform3s(M[:3, :3].copy(), M[:3, 3].copy())
    req, res = k.req, coal.DistanceResult()
    d = coal.distance(k.convex[i], tf(T[i]), k.convex[j], tf(T[j]), req, res)
    assert d < 0
    n = np.asarray(res.normal)  # from body i towards body j
    for extra, sign in [(1e-4, 1), (-1e-4, -1)]:
        Tj = T[j].copy()
        Tj[:3, 3] += n * (abs(d) + extra)
        d2 = coal.distance(k.convex[i], tf(T[i]), k.convex[j], tf(Tj), req, coal.DistanceResult())
        assert np.sign(d2) == sign


def test_points_inside_and_outside(gt):
    q = np.clip(np.zeros(16), gt.hand.lower, gt.hand.upper)
    tip = gt.hand.fk(q, ["link_7.0_tip"])[0, :3, 3]  # middle fingertip frame origin
    far = tip + np.array([0.0, 0.0, 0.1])
    d = gt.point_distances(q, np.stack([tip, far]))
    middle = gt.groups.index("middle")
    assert d[0, middle] < 0  # inside the fingertip
    assert d[1, middle] == pytest.approx(np.min(d[1]), abs=1e-12) and 0.05 < d[1, middle] < 0.1


def test_pruning_is_exact(gt, rng):
    """The pruned minimum equals the brute-force minimum over every body pair."""
    import coal

    Q = gt.hand.sample(30, rng)
    X = points_near_hand(rng, 15)
    k, g = gt._kernel, gt.geometry
    T = g.body_poses(Q)
    tf = lambda M: coal.Transform3s(M[:3, :3].copy(), M[:3, 3].copy())
    brute = np.full((30, 10), np.inf)
    bp = np.full((30, 15, 5), np.inf)
    for b in range(30):
        for (i, j), c in zip(g.self_pairs, g.self_pair_column):
            d = coal.distance(k.convex[i], tf(T[b, i]), k.convex[j], tf(T[b, j]), k.req, coal.DistanceResult())
            brute[b, c] = min(brute[b, c], d)
        for m in range(len(g.bodies)):
            for n in range(15):
                p = coal.Transform3s(np.eye(3), X[n].copy())
                d = coal.distance(k.convex[m], tf(T[b, m]), k.point, p, k.req, coal.DistanceResult())
                bp[b, n, g.body_group[m]] = min(bp[b, n, g.body_group[m]], d)
    np.testing.assert_allclose(gt.self_distances(Q), brute, atol=1e-7)
    np.testing.assert_allclose(gt.point_distances(Q, X), bp, atol=1e-6)
    # states repeated in runs and out of order (the pruned queries' shape): the same per state
    rep = np.array([3, 3, 3, 0, 7, 7, 3, 0])
    np.testing.assert_array_equal(k.point_distances(Q[rep], np.repeat(X[None, :4], len(rep), axis=0)),
                                  k.point_distances(Q, np.repeat(X[None, :4], 30, axis=0))[rep])


def test_min_distance_below_a_value_is_exact_below_it(gt, rng):
    """``min_distance(below=b)``: the exact minimum where it is below ``b``, else ``b`` (a lower
    bound); with sphere obstacles, and self-collision only. A NaN or a string is refused."""
    Q = gt.hand.sample(40, rng)
    X, r = points_near_hand(rng, 12), np.full(12, 0.004)
    for args in ((X, r), (None, None)):
        d = gt.min_distance(Q, *args)
        b = float(np.median(d))
        got = gt.min_distance(Q, *args, below=b)
        np.testing.assert_array_equal(got[d < b], d[d < b])
        np.testing.assert_array_equal(got[d >= b], b)
    for bad in (np.nan, "x", np.ones(3)):
        with pytest.raises(ValueError, match="below"):
            gt.min_distance(Q[:2], X, below=bad)


def test_agrees_with_mujoco(gt, rng):
    """An independent implementation (MuJoCo's own URDF kinematics and mj_geomDistance) within 0.2 mm."""
    md = MujocoDistances(gt.hand)
    Q = gt.hand.sample(200, rng)
    np.testing.assert_allclose(md.self_distances(Q), gt.self_distances(Q), atol=2e-4)
    X = points_near_hand(rng, 200)
    # 200 configurations x 1 point each, plus 5 configurations x 40 shared points
    np.testing.assert_allclose(md.point_distances(Q, X[:, None]), gt.point_distances(Q, X[:, None]), atol=2e-4)
    np.testing.assert_allclose(md.point_distances(Q[:5], X[:40]), gt.point_distances(Q[:5], X[:40]), atol=2e-4)


def test_left_right_mirror(gt, right_hand, rng):
    """The right hand at q with the abduction joints negated matches the left hand at q."""
    right = GroundTruth(right_hand, workers=0)
    Q = gt.hand.sample(100, rng)
    Qr = Q.copy()
    Qr[:, [0, 4, 8]] *= -1
    np.testing.assert_allclose(right.self_distances(Qr), gt.self_distances(Q), atol=5e-4)


def test_deterministic_across_runs_and_workers(gt, rng):
    Q = gt.hand.sample(2500, rng)  # large enough to go to the worker pool
    X = points_near_hand(rng, 3)
    a = gt.self_distances(Q)
    pa = gt.point_distances(Q[:800], X)
    gt.self_distances(gt.hand.sample(50, rng))  # other calls in between must not matter
    with GroundTruth(gt.hand, workers=2) as par:
        b = par.self_distances(Q)
        pb = par.point_distances(Q[:800], X)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(gt.self_distances(Q[::-1])[::-1], a)


def test_exact_mesh_option(gt, rng):
    Q = gt.hand.sample(3, rng)
    X = points_near_hand(rng, 40)
    hull = gt.point_distances(Q, X)
    mesh = gt.point_distances(Q, X, exact_mesh=True)
    assert (hull <= mesh + 1e-7).all()  # hulls contain the meshes
    assert np.median(mesh - hull) < 5e-4
    q = np.clip(np.zeros(16), gt.hand.lower, gt.hand.upper)
    tip = gt.hand.fk(q, ["link_7.0_tip"])[0, :3, 3]
    assert gt.point_distances(q, tip[None], exact_mesh=True)[0, gt.groups.index("middle")] < 0


@pytest.mark.parametrize(
    "X, msg",
    [
        (np.zeros((4, 2)), "shape"),
        (np.zeros((2, 4, 3)), "point sets"),
        (np.array([[0, 0, np.nan]]), "NaN"),
    ],
)
def test_bad_points(gt, X, msg):
    with pytest.raises(ValueError, match=msg):
        gt.point_distances(np.zeros((3, 16)), X)


def test_bad_configurations(gt):
    with pytest.raises(ValueError, match="shape"):
        gt.self_distances(np.zeros(12))
    with pytest.raises(ValueError, match="NaN"):
        gt.min_distance(np.full(16, np.nan))
    with pytest.raises(ValueError, match="unknown hand"):
        GroundTruth("no_such_hand")


def test_out_of_limit_is_allowed(gt):
    q = gt.hand.upper + 0.2
    assert not gt.hand.within_limits(q)
    assert np.isfinite(gt.self_distances(q)).all()


def test_segment_distances_bound_the_closest_points_tightly(rng):
    """The capsule pair bound of the exact self distances: never above the true distance between two
    segments (found by minimising over both parameters), within a micron of it, for general, point,
    parallel, collinear and nearly parallel pairs."""
    from scipy.optimize import minimize

    from ompl_handnet.bounds import segment_distances

    n = 400
    A1, B1, A2, B2 = (rng.normal(size=(n, 3)) * 0.05 for _ in range(4))
    B1[:50] = A1[:50]  # a point and a segment
    B2[50:100] = A2[50:100]
    B1[100:130], B2[100:130] = A1[100:130], A2[100:130]  # two points
    A2[130:200] = A1[130:200] + rng.normal(size=(70, 3)) * 0.01  # parallel
    B2[130:200] = A2[130:200] + (B1[130:200] - A1[130:200]) * rng.uniform(-2, 2, (70, 1))
    u = rng.uniform(-1, 2, (2, 50, 1))  # collinear
    A2[200:250], B2[200:250] = A1[200:250] + (B1 - A1)[200:250] * u[0], A1[200:250] + (B1 - A1)[200:250] * u[1]
    B2[250:300] = A2[250:300] + (B1 - A1)[250:300] + rng.normal(size=(50, 3)) * 1e-9  # nearly parallel
    lb = segment_distances(A1, B1, A2, B2)
    s = np.linspace(0, 1, 41)
    for k in range(n):
        d1, d2 = B1[k] - A1[k], B2[k] - A2[k]
        f = lambda x: np.sum((A1[k] + d1 * x[0] - A2[k] - d2 * x[1]) ** 2)
        grid = (((A1[k] + d1 * s[:, None])[:, None] - (A2[k] + d2 * s[:, None])[None]) ** 2).sum(-1)
        i, j = np.unravel_index(grid.argmin(), grid.shape)
        res = minimize(f, [s[i], s[j]], bounds=[(0, 1), (0, 1)], method="L-BFGS-B", options={"ftol": 1e-20, "gtol": 1e-14})
        true = np.sqrt(min(res.fun, grid.min()))
        assert true - 1e-6 <= lb[k] <= true, (k, lb[k], true)


def test_compiled_segment_distances_match_the_numpy_ones(rng):
    """The compiled pair bound's segment distance (one pair at a time) takes the numpy version's
    branches: the same values on general, point, parallel and collinear pairs."""
    from ompl_handnet.bounds import segment_distances
    from ompl_handnet.compiled_bounds import _segment_distance

    n = 300
    A1, B1, A2, B2 = (rng.normal(size=(n, 3)) * 0.05 for _ in range(4))
    B1[:50] = A1[:50]
    B2[50:100] = A2[50:100]
    B1[100:130], B2[100:130] = A1[100:130], A2[100:130]
    A2[130:200] = A1[130:200] + rng.normal(size=(70, 3)) * 0.01
    B2[130:200] = A2[130:200] + (B1[130:200] - A1[130:200]) * rng.uniform(-2, 2, (70, 1))
    u = rng.uniform(-1, 2, (2, 50, 1))
    A2[200:250], B2[200:250] = A1[200:250] + (B1 - A1)[200:250] * u[0], A1[200:250] + (B1 - A1)[200:250] * u[1]
    expected = segment_distances(A1, B1, A2, B2)
    got = np.array([_segment_distance(A1[k], B1[k], A2[k], B2[k]) for k in range(n)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


def test_compiled_bounds_match_numpy_and_stay_below_coal(gt, rng):
    """The ground truth's compiled bounds: the hull planes' maxima are the numpy expression's bits (any
    batch), and the pair bounds are the spheres' and capsules' numpy bounds to rounding, never above
    coal's distance."""
    from ompl_handnet.bounds import segment_distances

    K = gt._kernel
    xl = rng.normal(size=(37, len(K.bound_planes), 3)) * 0.04
    h = K._plane_bounds(xl)
    for m, P in enumerate(K.bound_planes):  # the numpy form it replaces, one body at a time
        x = xl[:, m]
        ref = (x[:, 0:1] * P[:, 0] + x[:, 1:2] * P[:, 1] + x[:, 2:3] * P[:, 2] - P[:, 3]).max(-1)
        assert np.array_equal(h[:, m], ref)
        full = K.g.bodies[m].planes
        ref = (x[:, 0:1] * full[:, 0] + x[:, 1:2] * full[:, 1] + x[:, 2:3] * full[:, 2] - full[:, 3]).max(-1)
        assert np.array_equal(K._inside_depth(x, np.full(len(x), m)), ref)
    assert np.array_equal(K._plane_bounds(xl[5:6]), h[5:6])  # batch-independent

    Q = gt.hand.sample(20, rng)
    T = K.g.body_poses(Q)
    R, p = np.ascontiguousarray(T[..., :3, :3]), np.ascontiguousarray(T[..., :3, 3])
    i, j = K._pair_i, K._pair_j
    lb = K._compiled.pair_lower_bounds(R, p, K.centers, K.radii, K.capsule_ends, K.capsule_radii, i, j)
    cw = np.einsum("bmij,mj->bmi", R, K.centers) + p
    ends = np.einsum("bmij,mej->bmei", R, K.capsule_ends) + p[:, :, None]
    ref = np.maximum(np.linalg.norm(cw[:, i] - cw[:, j], axis=-1) - (K.radii[i] + K.radii[j]),
                     segment_distances(ends[:, i, 0], ends[:, i, 1], ends[:, j, 0], ends[:, j, 1])
                     - (K.capsule_radii[i] + K.capsule_radii[j]))
    np.testing.assert_allclose(lb, ref, rtol=0, atol=1e-15)
    rows = np.repeat(np.arange(len(Q)), len(i))
    cands = np.tile(np.arange(len(i)), len(Q))
    exact = np.empty(len(rows))
    for k, (b, c) in enumerate(zip(rows, cands)):  # coal on each pair (the kernel's exact call)
        Ri = R[b, i[c]]
        tf = K.coal.Transform3s()
        tf.setRotation(Ri.T @ R[b, j[c]])
        tf.setTranslation(Ri.T @ (p[b, j[c]] - p[b, i[c]]))
        K.res.clear()
        exact[k] = K.coal.distance(K.convex[i[c]], K.eye, K.convex[j[c]], tf, K.req, K.res)
    assert (lb.ravel() <= exact + 1e-9).all()


def test_compiled_body_frames_match_the_forward_kinematics(gt, rng):
    """The ground truth poses its bodies by the compiled FK: HandGeometry.body_poses (Pinocchio's
    placements) to rounding, the same bits whatever the batch."""
    K = gt._kernel
    Q = gt.hand.sample(30, rng)
    R, p = K.body_frames(Q)
    T = gt.geometry.body_poses(Q)
    np.testing.assert_allclose(R, T[..., :3, :3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(p, T[..., :3, 3], rtol=0, atol=1e-14)
    R1, p1 = K.body_frames(Q[7:8])
    assert np.array_equal(R1[0], R[7]) and np.array_equal(p1[0], p[7])
