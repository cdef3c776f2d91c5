"""DistanceModel with the shipped weights: conventions, gradients, errors, agreement with GroundTruth."""
import numpy as np
import pytest
import torch

from ompl_handnet.learn.model import DistanceModel, shipped_weights

from conftest import points_near_hand


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def test_shapes_and_types(model, rng):
    Q = model.hand.sample(6, rng)
    X = points_near_hand(rng, 4)
    assert model.self_distances(Q).shape == (6, 10)
    assert model.point_distances(Q, X).shape == (6, 4, 5)
    assert model.point_distances(Q, np.broadcast_to(X, (6, 4, 3))).shape == (6, 4, 5)
    assert model.self_distances(Q[0]).shape == (10,)
    assert isinstance(model.min_distance(Q[0]), float)
    d, gq, gx = model.min_distance(Q, X, grad=True)
    assert d.shape == (6,) and gq.shape == (6, 16) and gx.shape == (6, 4, 3)
    assert isinstance(d, np.ndarray) and d.dtype == np.float64
    d, gq, gx = model.min_distance(Q, grad=True)
    assert gx is None
    t = torch.as_tensor(Q, dtype=torch.float32)
    out = model.min_distance(t, torch.as_tensor(X), grad=True)
    assert all(isinstance(o, torch.Tensor) for o in out) and out[0].device == t.device
    assert model.point_distances(Q, np.zeros((0, 3))).shape == (6, 0, 5)


def test_matches_its_own_parts(model, rng):
    Q = model.hand.sample(50, rng)
    X = points_near_hand(rng, 3)
    d = model.min_distance(Q, X)
    ref = np.minimum(model.self_distances(Q).min(1), model.point_distances(Q, X).min(axis=(1, 2)))
    np.testing.assert_allclose(d, ref, atol=1e-6)
    d2, _, _ = model.min_distance(Q, X, grad=True)
    np.testing.assert_allclose(d2, d, atol=1e-6)


def test_gradients_match_finite_differences(model, rng):
    """∂d/∂q and ∂d/∂x against central differences of the model itself (float64), 1e-4 relative."""
    Qn = model.hand.sample(20, rng)
    tips = model.hand.fk(Qn, ["link_3.0_tip", "link_7.0_tip", "link_15.0_tip"])[..., :3, 3]  # (20, 3, 3)
    Q = torch.as_tensor(Qn, dtype=torch.float64)
    X = torch.as_tensor(tips + rng.normal(scale=0.01, size=tips.shape), dtype=torch.float64)  # near the fingers
    d, gq, gx = model.min_distance(Q, X, grad=True)
    eps = 1e-6
    fq = torch.stack([(model.min_distance(Q + eps * e, X) - model.min_distance(Q - eps * e, X)) / (2 * eps)
                      for e in torch.eye(16, dtype=torch.float64)], dim=1)
    fx = torch.zeros_like(gx)
    for n in range(3):
        for k in range(3):
            E = torch.zeros_like(X)
            E[:, n, k] = eps
            fx[:, n, k] = (model.min_distance(Q, X + E) - model.min_distance(Q, X - E)) / (2 * eps)
    # rows where the minimum switches between outputs within eps have no derivative: skip them
    ok = torch.isclose(torch.linalg.norm(fq, dim=1), torch.linalg.norm(gq, dim=1), rtol=1e-3)
    assert ok.float().mean() > 0.9
    ds, dp = model.self_distances(Q).amin(1), model.point_distances(Q, X).amin((1, 2))
    assert (dp < ds).sum() >= 5 and (gx.abs().sum((1, 2)) > 0).sum() >= 5  # object-net gradients are tested too
    scale = gq[ok].abs().max()
    assert (gq[ok] - fq[ok]).abs().max() <= 1e-4 * scale
    assert (gx[ok] - fx[ok]).abs().max() <= 1e-4 * max(gx[ok].abs().max(), 1e-12)


def test_agrees_with_ground_truth(model, gt, rng):
    Q = gt.hand.sample(1000, rng)
    p, t = model.self_distances(Q), gt.self_distances(Q)
    acc = ((p.min(1) > 0) == (t.min(1) > 0)).mean()
    assert acc > 0.93
    assert np.median(np.abs(p - t)) < 0.002
    X = points_near_hand(rng, 5)
    pp, tp = model.point_distances(Q[:200], X), gt.point_distances(Q[:200], X)
    assert ((pp > 0) == (tp > 0)).mean() > 0.95
    assert np.median(np.abs(pp - tp)) < 0.003


def test_metadata(model):
    m = model.metadata
    assert m["hand"] == "allegro_left" and len(m["geometry_hash"]) == 64
    assert set(m["nets"]) == {"self", "object.palm", "object.thumb", "object.index"}
    assert m["nets"]["self"]["kind"] == "pairs" and m["nets"]["self"]["hidden"] == [96, 64, 32]
    assert "training" in m and all(v.get("command") for v in m["training"].values())
    assert model.safety_margin is not None and 0 <= model.safety_margin < 0.02
    assert shipped_weights("allegro_left").stat().st_size < 5e6


def test_wrong_hand_or_geometry_is_refused(tmp_path, model):
    with pytest.raises(ValueError, match="for hand 'allegro_left', not 'allegro_right'"):
        DistanceModel.load("allegro_left", hand="allegro_right")
    with pytest.raises(ValueError, match="no shipped weights"):
        DistanceModel.load("shadow_hand")
    bad = tmp_path / "other.safetensors"
    model.save(bad)
    import json

    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(bad), framework="pt") as f:
        meta = json.loads(f.metadata()["ompl_handnet"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    meta["geometry_hash"] = "f" * 64
    save_file(tensors, str(bad), metadata={"ompl_handnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="other geometry"):
        DistanceModel.load(bad)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a weights file")
    with pytest.raises(ValueError, match="not a safetensors"):
        DistanceModel.load(junk)


@pytest.mark.parametrize("bad, msg", [(np.zeros(15), "shape"), (np.full((2, 16), np.nan), "NaN")])
def test_bad_inputs(model, bad, msg):
    with pytest.raises(ValueError, match=msg):
        model.min_distance(bad)
    with pytest.raises(ValueError, match=msg):
        model.min_distance(torch.as_tensor(bad))


def test_bad_points(model):
    with pytest.raises(ValueError, match="shape"):
        model.point_distances(np.zeros(16), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        model.min_distance(np.zeros(16), np.array([[np.nan, 0, 0]]))


# ---------------------------------------------------------------------- pruning by exact bounds
def test_body_spheres_pose_like_pinocchio_and_bound_the_exact_distance(hand, gt, rng):
    from ompl_handnet.bounds import BodySpheres
    from ompl_handnet.geometry import HandGeometry

    geo = HandGeometry(hand)
    spheres = BodySpheres(geo)
    Q = hand.sample(30, rng)
    T = geo.body_poses(Q)
    C = np.stack([b.center for b in geo.bodies])
    ref = np.einsum("bmij,mj->bmi", T[..., :3, :3], C) + T[..., :3, 3]
    np.testing.assert_allclose(spheres.centers(Q).transpose(2, 0, 1), ref, atol=1e-12)
    X = points_near_hand(rng, 25)
    r = rng.uniform(0.0, 0.01, 25)
    lb = spheres.point_lower_bounds(Q, X, r)
    exact = gt.point_distances(Q, X) - r[None, :, None]
    assert lb.shape == exact.shape == (30, 25, 5)
    assert (lb <= exact + 1e-12).all()
    np.testing.assert_allclose(spheres.point_lower_bounds(Q, np.broadcast_to(X, (30, 25, 3)), r), lb, atol=1e-12)
    lb32 = spheres.point_lower_bounds(torch.as_tensor(Q, dtype=torch.float32), X, r).numpy()
    assert (lb32 <= exact).all()


def test_bounding_capsules_hold_their_bodies_and_pose_like_pinocchio(hand, rng):
    from ompl_handnet.bounds import BodySpheres, point_segment_distances
    from ompl_handnet.geometry import HandGeometry

    geo = HandGeometry(hand)
    spheres = BodySpheres(geo)
    k = spheres.kinematics()
    P = geo.body_placement
    for m, body in enumerate(geo.bodies):  # every hull vertex inside its capsule (so the hull is)
        V = np.einsum("ij,vj->vi", P[m, :3, :3], body.vertices) + P[m, :3, 3]  # in the joint frame
        assert point_segment_distances(V, *k.segment[m]).max() <= k.segment_radius[m]
    assert (spheres.segment_radius <= spheres.radius).all()
    assert (spheres.segment_radius < 0.6 * spheres.radius).sum() >= 7  # the long finger links: about half
    Q = hand.sample(20, rng)
    T = geo.body_poses(Q)
    a, b = spheres.segments(Q)
    for end, got in zip(k.segment.transpose(1, 0, 2), (a, b)):
        local = np.einsum("mij,mj->mi", np.linalg.inv(P)[:, :3, :3], end - P[:, :3, 3])  # in the body frame
        ref = np.einsum("bmij,mj->bmi", T[..., :3, :3], local) + T[..., :3, 3]
        np.testing.assert_allclose(got.transpose(2, 0, 1), ref, atol=1e-12)


@pytest.mark.parametrize("B", [1, 40, 2000])  # numpy path, numpy path, torch path
def test_pruning_skips_only_rows_the_exact_bounds_rule_out(model, rng, B):
    """Pruned answers and gradients are the unpruned ones, except where the unpruned minimum is a
    point row whose exact lower bound is not below the pruned answer: the network predicted that
    row closer than the exact geometry allows, and pruning dropped it (never lowering the answer)."""
    Q = model.hand.sample(B, rng)
    X = points_near_hand(rng, 30)
    r = np.full(30, 0.004)
    try:
        model.prune = False
        full = model.min_distance(Q, X, grad=True, radii=r, precision="float32")
        full_d = model.min_distance(Q, X, radii=r, precision="float32")
        rows = model.point_distances(Q, X) - r[None, :, None]  # every row, unpruned
    finally:
        model.prune = True
    pruned = model.min_distance(Q, X, grad=True, radii=r, precision="float32")
    same = np.abs(pruned[0] - full[0]) <= 1e-6
    assert (pruned[0] >= full[0] - 1e-6).all()
    lb = model.spheres.point_lower_bounds(Q, X, r)
    # where they differ, every row the network put below the pruned answer is ruled out by its bound
    P = pruned[0][:, None, None]
    assert ((rows >= P - 1e-6) | (lb >= P - 1e-6))[~same].all()
    assert same.mean() > 0.9  # the networks rarely undershoot an exact bound
    for a, b in zip(full, pruned):
        np.testing.assert_allclose(a[same], b[same], atol=1e-6)
    np.testing.assert_allclose(model.min_distance(Q, X, radii=r, precision="float32")[same], full_d[same], atol=1e-6)


def test_is_free_is_min_distance_above_d_safe_except_where_the_exact_bounds_prove_it_free(model, rng):
    """The decision query answers ``min_distance > d_safe`` state by state, in one-state, batched
    compiled and torch calls alike, except where a row the network put at or below d_safe has an
    exact lower bound above d_safe: there it says free, and the exact bound proves that row clear."""
    Q = model.hand.sample(400, rng)
    X = points_near_hand(rng, 30)
    r = np.full(30, 0.004)
    d_safe = 0.005
    by_min = model.min_distance(Q, X, radii=r) > d_safe
    single = np.array([model.is_free(q, X, d_safe, radii=r) for q in Q])
    assert all(type(model.is_free(q, X, d_safe, radii=r)) is bool for q in Q[:3])
    batched = model.is_free(Q[:64], X, d_safe, radii=r)
    saved, model.compiled_max_rows = model.compiled_max_rows, 0
    try:
        via_torch = model.is_free(Q, X, d_safe, radii=r)
        tensor = model.is_free(torch.as_tensor(Q), torch.as_tensor(X), d_safe, radii=r)
    finally:
        model.compiled_max_rows = saved
    np.testing.assert_array_equal(single[:64], batched)
    np.testing.assert_array_equal(single, via_torch)
    np.testing.assert_array_equal(single, tensor.numpy())
    assert not (by_min & ~single).any()  # never less free than the distance says
    differ = single != by_min
    assert differ.mean() < 0.02
    lb = model.spheres.point_lower_bounds(Q, X, r)
    rows = model.point_distances(Q, X) - r[None, :, None]
    for b in np.nonzero(differ)[0]:  # each such state: its self value clear, its low rows bounded clear
        assert model.min_distance(Q[b]) > d_safe
        assert (lb[b][rows[b] <= d_safe] > d_safe).all()
    np.testing.assert_array_equal(np.array([model.is_free(q, None, d_safe) for q in Q[:50]]),
                                  model.min_distance(Q[:50]) > d_safe)  # no points: the self decision
    for bad in (float("nan"), float("inf"), "5 mm", None, -0.001):
        with pytest.raises(ValueError, match="d_safe"):
            model.is_free(Q[0], X, bad, radii=r)
    with pytest.raises(ValueError, match="precision"):
        model.is_free(Q[0], X, d_safe, radii=r, precision="float23")
    with pytest.raises(ValueError):
        model.is_free(Q[0, :15], X, d_safe, radii=r)  # a wrong shape
    with pytest.raises(ValueError, match="NaN"):
        model.is_free(np.full(16, np.nan), X, d_safe, radii=r)


def test_big_numpy_batches_run_as_compiled_chunks(model, rng):
    """Beyond compiled_max_rows a numpy batch on a CPU model runs as compiled chunks (over threads):
    the answers of one call and of the torch path, within float32 rounding; a bad value in any chunk
    still gets the general path's error."""
    Q = model.hand.sample(300, rng)
    X = points_near_hand(rng, 6)
    r = np.full(6, 0.003)
    one = model.min_distance(Q, X, grad=True, radii=r, precision="float32")
    free = model.is_free(Q, X, 0.005, radii=r)
    saved = model.compiled_max_rows
    try:
        model.compiled_max_rows = 64  # 5 chunks
        chunked = model.min_distance(Q, X, grad=True, radii=r, precision="float32")
        assert model._compiled_chunks(Q, X, r, False, True, None, 64) is not None  # the chunked path ran
        np.testing.assert_array_equal(model.is_free(Q, X, 0.005, radii=r), free)
        per_state = model.min_distance(Q, np.broadcast_to(X, (300, 6, 3)).copy(), radii=r, precision="float32")
        bad = Q.copy()
        bad[250, 3] = np.nan
        with pytest.raises(ValueError, match="NaN"):
            model.min_distance(bad, X, radii=r)
        model.compiled_max_rows = 0  # torch
        via_torch = model.min_distance(Q, X, grad=True, radii=r, precision="float32")
    finally:
        model.compiled_max_rows = saved
    for a, b, c in zip(one, chunked, via_torch):  # float32 products round by batch size
        np.testing.assert_allclose(b, a, atol=1e-6)
        np.testing.assert_allclose(b, c, atol=1e-6)
    np.testing.assert_allclose(per_state, one[0], atol=1e-6)


def test_compiled_and_torch_paths_agree(model, rng):
    Q = model.hand.sample(50, rng)
    X = points_near_hand(rng, 10)
    np_out = model.min_distance(Q, X, grad=True, precision="float32")
    saved, model.compiled_max_rows = model.compiled_max_rows, 0
    try:
        torch_out = model.min_distance(Q, X, grad=True, precision="float32")
        torch_self = model.min_distance(Q, grad=True, precision="float32")
    finally:
        model.compiled_max_rows = saved
    for a, b in zip(np_out, torch_out):
        np.testing.assert_allclose(a, b, atol=1e-6)
    np_self = model.min_distance(Q, grad=True, precision="float32")
    np.testing.assert_allclose(np_self[0], torch_self[0], atol=1e-6)
    np.testing.assert_allclose(np_self[1], torch_self[1], atol=1e-6)


def test_a_view_excluding_groups_leaves_out_exactly_their_rows(model, rng):
    """``excluding(groups)``: min_distance / is_free over the rows that depend on another group (the
    self pairs with one kept group, the kept groups' point rows), compiled and torch, pruned or not,
    with gradients; the view is cached and leaves the model as it was."""
    import torch

    frozen = ["palm", "middle", "ring"]
    view = model.excluding(frozen)
    assert model.excluding(frozen[::-1]) is view and model.excluding([]) is model
    Q = model.hand.sample(60, rng)
    X = points_near_hand(rng, 12)
    r = rng.uniform(0.0, 0.01, 12)
    S, P = model.self_distances(Q), model.point_distances(Q, X) - r[None, :, None]
    pairs = np.array([not (a in frozen and b in frozen) for a, b in model.hand.group_pairs])
    groups = np.array([g not in frozen for g in model.hand.groups])
    want = np.minimum(S[:, pairs].min(axis=1), P[:, :, groups].min(axis=(1, 2)))
    full = model.min_distance(Q, X, radii=r, precision="float32")
    got = view.min_distance(Q, X, radii=r, precision="float32")
    assert (got >= full - 1e-7).all() and (np.abs(full - np.minimum(S.min(1), P.min((1, 2)))) < 1e-5).all()
    # pruning never goes below the kept rows' minimum (and leaves it on all but a few states)
    assert (got >= want - 1e-6).all() and np.mean(np.abs(got - want) < 1e-6) > 0.9
    Qt, Xt = torch.as_tensor(Q, dtype=torch.float32), torch.as_tensor(X, dtype=torch.float32)
    assert (view.min_distance(Qt, Xt, radii=r).numpy() >= want - 1e-6).all()
    np.testing.assert_array_equal(view.is_free(Q, X, 0.005, radii=r), got > 0.005)
    view.prune = False
    view._packed_field = None
    try:  # unpruned: exactly the kept rows, on both paths
        np.testing.assert_allclose(view.min_distance(Q, X, radii=r, precision="float32"), want, atol=1e-6)
        np.testing.assert_allclose(view.min_distance(Qt, Xt, radii=r).numpy(), want, atol=1e-6)
    finally:
        view.prune, view._packed_field = True, None
    d, g, gx = view.min_distance(Q, X, grad=True, radii=r, precision="float32")
    dt, gt_, gxt = view.min_distance(torch.as_tensor(Q), torch.as_tensor(X), grad=True, radii=r)
    np.testing.assert_allclose(g, gt_.numpy(), atol=1e-5)
    np.testing.assert_allclose(gx, gxt.numpy(), atol=1e-5)
    only_self = view.min_distance(Q, precision="float32")
    np.testing.assert_allclose(only_self, S[:, pairs].min(axis=1), atol=1e-6)
    np.testing.assert_allclose(model.min_distance(Q, X, radii=r, precision="float32"), full)  # the model unchanged
    with pytest.raises(ValueError, match="unknown groups"):
        model.excluding(["pinky"])


def test_compiled_path_answers_every_input_form_like_torch(model, rng):
    """Per-state point sets with radii, one state, pruning off: the compiled call and torch agree."""
    Q = model.hand.sample(12, rng)
    X = np.stack([points_near_hand(rng, 6) for _ in Q])  # (B, N, 3)
    r = rng.uniform(0.0, 0.01, 6)

    def both(*args, **kw):
        fast = model.min_distance(*args, **kw)
        saved, model.compiled_max_rows = model.compiled_max_rows, 0
        try:
            return fast, model.min_distance(*args, **kw)
        finally:
            model.compiled_max_rows = saved

    for fast, slow in [both(Q, X, grad=True, radii=r, precision="float32"),
                       both(Q[0], X[0], grad=True, radii=r, precision="float32")]:
        assert type(fast[0]) is type(slow[0])
        for a, b in zip(fast, slow):
            np.testing.assert_allclose(a, b, atol=1e-6)
    model.prune = False
    try:
        fast, slow = both(Q, X[0], radii=r, precision="float32")
    finally:
        model.prune = True
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    with pytest.raises(ValueError, match="outside the joint limits"):
        model.min_distance(model.hand.upper + 0.2, X[0])
    with pytest.raises(ValueError, match="radii"):
        model.min_distance(Q, X[0], radii=-r)


def test_a_hand_the_bounds_cannot_pose_loads_without_pruning(model, rng, monkeypatch, caplog):
    import ompl_handnet.bounds as bounds

    def refuse(self, geometry):
        raise ValueError("joint 'slider' is a JointModelPX; BodySpheres handles revolute joints only")

    monkeypatch.setattr(bounds.BodySpheres, "__init__", refuse)
    m = DistanceModel.load("allegro_left")
    assert not m.prune and m.spheres is None
    assert "no pruning" in caplog.text
    Q = m.hand.sample(5, rng)
    X = points_near_hand(rng, 3)
    np.testing.assert_allclose(m.min_distance(Q, X), model.min_distance(Q, X), atol=1e-6)


@pytest.mark.parametrize("kind", ["pairs", "mlp"])
def test_both_self_architectures_agree_on_every_path_and_round_trip(model, rng, tmp_path, kind):
    """A PairNet (one network per group pair) and the paper's single MLP as the self network: the
    compiled call and torch agree on values and gradients, and the weights file rebuilds it."""
    from ompl_handnet.learn.networks import DistanceNet, PairNet

    hand = model.hand
    torch.manual_seed(3)
    up, low = np.full(10, 0.05), np.full(10, 0.01)
    if kind == "pairs":
        joints = [np.r_[hand.group_joints[a], hand.group_joints[b]] for a, b in hand.group_pairs]
        net = PairNet(hand.lower, hand.upper, up, low, joints, [24, 16])
    else:
        net = DistanceNet(hand.lower, hand.upper, up, low, [24, 16])
    objects = {k.split(".", 1)[1]: v for k, v in model.networks.items() if k.startswith("object.")}
    m = DistanceModel(hand, net, objects, spheres=model.spheres)
    Q = hand.sample(40, rng)
    X = points_near_hand(rng, 8)
    for args in [(Q,), (Q, X)]:
        fast = m.min_distance(*args, grad=True, precision="float32")
        m.compiled_max_rows = 0
        try:
            slow = m.min_distance(*args, grad=True, precision="float32")
        finally:
            del m.compiled_max_rows
        for a, b in zip(fast, slow):
            if a is not None:
                np.testing.assert_allclose(a, b, atol=1e-6)
    # the gradient of the self distance is nonzero only on the joints of the pair that attains it
    d_pairs = m.self_distances(Q)
    _, gq, _ = m.min_distance(Q, grad=True)
    if kind == "pairs":
        for b, p in enumerate(d_pairs.argmin(1)):
            a, c = hand.group_pairs[p]
            outside = np.setdiff1d(np.arange(16), np.r_[hand.group_joints[a], hand.group_joints[c]])
            assert np.all(gq[b, outside] == 0)
    back = DistanceModel.load(m.save(tmp_path / "w.safetensors"))
    assert (tmp_path / "w.safetensors").stat().st_mode & 0o777 == 0o644  # readable by all, as shipped
    assert type(back.networks["self"]) is type(net)
    np.testing.assert_array_equal(back.self_distances(Q), d_pairs)
