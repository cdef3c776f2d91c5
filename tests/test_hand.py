"""The robot description: canonical joint order, limits, mapping by name, FK agreement."""
import numpy as np
import pytest
import torch

from ompl_handnet.hand import Hand
from ompl_handnet.sim import joint_qpos_index, load_model

CANONICAL = [f"joint_{i}.0" for i in range(16)]


def test_canonical_joint_order_and_limits(hand):
    assert hand.joint_names == CANONICAL
    assert hand.groups == ["palm", "thumb", "index", "middle", "ring"]
    assert len(hand.group_pairs) == 10 and hand.group_pairs[0] == ("palm", "thumb")
    assert hand.joint_groups == ["index"] * 4 + ["middle"] * 4 + ["ring"] * 4 + ["thumb"] * 4
    np.testing.assert_allclose(hand.lower[:4], [-0.47, -0.196, -0.174, -0.227])
    np.testing.assert_allclose(hand.upper[12:], [1.396, 1.163, 1.644, 1.719])
    np.testing.assert_allclose(hand.lower[4:8], hand.lower[:4])


def test_pinocchio_mapping_by_name(hand):
    # Pinocchio orders the Allegro's joints index, thumb, middle, ring: map by name only
    pin_names = [hand.model.names[j] for j in range(1, hand.model.njoints)]
    assert pin_names != CANONICAL
    for i, name in enumerate(hand.joint_names):
        j = hand.model.getJointId(name)
        assert hand.pin_q_index[i] == hand.model.idx_qs[j]
    q = np.arange(16) * 0.01
    qp = hand.to_pinocchio(q)[0]
    for i, name in enumerate(hand.joint_names):
        assert qp[hand.model.idx_qs[hand.model.getJointId(name)]] == q[i]


def _moved_links(poses_a, poses_b, links):
    d = np.linalg.norm(poses_a[..., :3, 3] - poses_b[..., :3, 3], axis=-1) + np.abs(poses_a - poses_b).max(axis=(-1, -2))
    return {l for l, v in zip(links, d) if v > 1e-9}


@pytest.mark.parametrize("joint", [0, 5, 10, 13])
def test_each_library_moves_the_named_joint(hand, joint):
    """Moving canonical joint k moves the same links in Pinocchio, pytorch-kinematics and MuJoCo."""
    import mujoco

    q0 = (hand.lower + hand.upper) / 2
    q1 = q0.copy()
    q1[joint] += 0.3
    links = hand.link_names
    group = hand.joint_groups[joint]
    pin_moved = _moved_links(hand.fk(q0), hand.fk(q1), links)
    assert pin_moved and all(hand.link_group[l] == group for l in pin_moved)

    tq = torch.as_tensor(np.stack([q0, q1]))
    T = hand.torch_fk(tq).numpy()
    assert _moved_links(T[0], T[1], links) == pin_moved

    m = load_model(hand)
    d = mujoco.MjData(m)
    idx = joint_qpos_index(m, hand)
    assert list(idx) != list(range(16))  # MuJoCo uses the file order, not ours
    poses = []
    for q in (q0, q1):
        d.qpos[idx] = q
        mujoco.mj_kinematics(m, d)
        P = np.zeros((len(links), 4, 4))
        for k, l in enumerate(links):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, l)
            P[k, :3, :3] = d.xmat[b].reshape(3, 3)
            P[k, :3, 3] = d.xpos[b]
            P[k, 3, 3] = 1
        poses.append(P)
    assert _moved_links(poses[0], poses[1], links) == pin_moved
    # and MuJoCo's own URDF kinematics agree with Pinocchio's
    # (positions to 1 µm; rotations to 1e-5: mj_saveLastXML writes quaternions to ~7 digits)
    np.testing.assert_allclose(poses[1][:, :3, 3], hand.fk(q1)[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(poses[1][:, :3, :3], hand.fk(q1)[:, :3, :3], atol=1e-5)


def test_fk_pinocchio_vs_pytorch_kinematics(hand, rng):
    Q = hand.sample(256, rng)
    P = hand.fk(Q)
    T = hand.torch_fk(torch.as_tensor(Q)).numpy()
    assert P.shape == T.shape == (256, len(hand.link_names), 4, 4)
    assert np.abs(P[..., :3, 3] - T[..., :3, 3]).max() < 1e-6  # metres
    assert np.abs(P[..., :3, :3] - T[..., :3, :3]).max() < 1e-6


@pytest.mark.parametrize("name", ["allegro_left", "allegro_right"])
def test_batched_fk_equals_pinocchio_and_ignores_the_batch(name, rng):
    h = Hand.load(name)
    Q = h.sample(40, rng)
    T = h.joint_placements(Q)
    assert np.abs(T - h._pinocchio_placements(h.to_pinocchio(Q))).max() < 1e-14
    one = []
    for q in Q:  # one at a time, each computed (not answered from the batch's memo): same bits
        h.__dict__.pop("_fk_memo", None)
        one.append(h.joint_placements(q[None])[0])
    assert np.array_equal(np.stack(one), T)


def test_placements_of_a_batch_s_rows_come_from_its_memo(hand, rng):
    """The last batch's rows, in any order or repeated, are answered from it (what a certificate level
    asks three times); they equal a fresh computation, cannot be written to, and a batch with a new
    row is computed."""
    Q = hand.sample(30, rng)
    T = hand.joint_placements(Q)
    rows = [7, 3, 3, 29]
    S = hand.joint_placements(Q[rows])
    assert np.array_equal(S, T[rows])
    hand.__dict__.pop("_fk_memo", None)
    assert np.array_equal(hand.joint_placements(Q[rows]), S)
    with pytest.raises(ValueError, match="read-only"):
        S[0, 0, 0, 0] = 1.0
    hand.joint_placements(Q)
    new = np.r_[Q[:2], hand.sample(1, rng)]
    assert np.abs(hand.joint_placements(new) - hand._pinocchio_placements(hand.to_pinocchio(new))).max() < 1e-14


def test_torch_fk_is_differentiable(hand):
    q = torch.zeros(2, 16, dtype=torch.float64, requires_grad=True)
    tip = hand.torch_fk(q, ["link_3.0_tip"])[:, 0, :3, 3]
    tip.sum().backward()
    assert q.grad[:, :4].abs().sum() > 0 and q.grad[:, 4:].abs().sum() == 0


def test_within_limits(hand):
    q = (hand.lower + hand.upper) / 2
    assert hand.within_limits(q) is True
    Q = np.stack([q, q])
    Q[1, 3] = hand.upper[3] + 0.01
    np.testing.assert_array_equal(hand.within_limits(Q), [True, False])
    assert hand.within_limits(Q[1], tol=0.02)


@pytest.mark.parametrize(
    "bad, msg",
    [
        (np.zeros(15), "shape"),
        (np.zeros((3, 17)), "shape"),
        (np.full(16, np.nan), "NaN"),
        (np.r_[np.zeros(15), np.inf], "NaN or inf"),
        ("sixteen", "numeric"),
    ],
)
def test_bad_configurations(hand, bad, msg):
    with pytest.raises(ValueError, match=msg):
        hand.fk(bad)
    with pytest.raises(ValueError, match=msg):
        hand.within_limits(bad)


def test_unknown_hand():
    with pytest.raises(ValueError, match="unknown hand 'shadow_hand'.*allegro_left"):
        Hand.load("shadow_hand")


def test_malformed_description(tmp_path, hand):
    text = hand.spec.source.read_text()
    bad = tmp_path / "missing_key.toml"
    bad.write_text(text.replace('name = "allegro_left"', ""))
    with pytest.raises(ValueError, match="missing key 'name'"):
        Hand.load(bad)
    bad = tmp_path / "wrong_joint.toml"
    bad.write_text(text.replace('"joint_15.0"', '"joint_99.0"'))
    with pytest.raises(ValueError, match="joint_99.0"):
        Hand.load(bad)
    bad = tmp_path / "bad_link.toml"
    bad.write_text(text.replace('"link_3.0_tip"', '"link_3.0_top"'))
    with pytest.raises(ValueError, match="link_3.0_top"):
        Hand.load(bad)
    bad = tmp_path / "not_toml.toml"
    bad.write_text("name = [")
    with pytest.raises(ValueError, match="not valid TOML"):
        Hand.load(bad)


def test_hand_pickles_by_description(hand):
    import pickle

    h2 = pickle.loads(pickle.dumps(hand))
    assert h2.joint_names == hand.joint_names and h2.name == hand.name
