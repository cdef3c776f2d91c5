"""Datasets: balance, labels against GroundTruth, resumption, metadata checks, finger reuse."""
import json

import numpy as np
import pytest

from ompl_handnet.data import DatasetSpec, generate, load
from ompl_handnet.hand import Hand


@pytest.fixture(scope="module")
def self_ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    spec = DatasetSpec("self", 600, seed=3, shard_size=200)
    return root, spec, generate(spec, root=root, workers=0, progress=False)


def test_self_dataset_is_balanced_and_labelled(self_ds, gt):
    root, spec, folder = self_ds
    d = load(folder)
    assert d.inputs.shape == (600, 16) and d.targets.shape == (600, 10)
    assert (d.targets.min(axis=1) > 0).mean() == pytest.approx(0.5, abs=0.01)
    assert gt.hand.within_limits(d.inputs).all()
    np.testing.assert_allclose(gt.self_distances(d.inputs[:50].astype(np.float64)), d.targets[:50], atol=1e-6)
    meta = d.metadata
    assert meta["hand"] == "allegro_left" and meta["spec"]["seed"] == 3 and meta["package_version"]
    assert meta["targets"][0] == "palm-thumb" and len(meta["geometry_hash"]) == 64


def test_resume_gives_the_same_data(self_ds):
    root, spec, folder = self_ds
    before = load(folder)
    (folder / "shard_00001.npz").unlink()
    with pytest.raises(ValueError, match="incomplete"):
        load(folder)
    generate(spec, root=root, workers=0, progress=False)
    after = load(folder)
    np.testing.assert_array_equal(before.inputs, after.inputs)
    np.testing.assert_array_equal(before.targets, after.targets)


def test_other_geometry_is_refused(self_ds, tmp_path):
    root, spec, folder = self_ds
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    meta = json.loads((copy / "metadata.json").read_text())
    meta["geometry_hash"] = "0" * 64
    (copy / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="other geometry"):
        load(copy)
    with pytest.raises(ValueError, match="not a dataset"):
        load(tmp_path)


def test_mixing_settings_in_one_folder_is_refused(self_ds):
    root, spec, folder = self_ds
    meta = json.loads((folder / "metadata.json").read_text())
    meta["spec"]["balance"] = 0.3
    (folder / "metadata.json").write_text(json.dumps(meta))
    try:
        with pytest.raises(ValueError, match="other settings"):
            generate(spec, root=root, workers=0, progress=False)
    finally:
        meta["spec"]["balance"] = 0.5
        (folder / "metadata.json").write_text(json.dumps(meta))


@pytest.mark.parametrize("model", ["index", "thumb", "palm"])
def test_object_dataset_labels(model, tmp_path, gt):
    spec = DatasetSpec("object", 300, seed=1, model=model, shard_size=300)
    d = load(generate(spec, root=tmp_path, workers=0, progress=False))
    hand = gt.hand
    g = hand.spec.object_models[model][0]
    nj = len(hand.group_joints[g])
    assert d.inputs.shape == (300, nj + 3)
    assert d.targets.shape[1] == int((gt.geometry.body_group == hand.groups.index(g)).sum())
    # back to the hand frame: the group minimum must equal GroundTruth's point distance to the group
    q = np.tile((hand.lower + hand.upper) / 2, (300, 1))
    q[:, hand.group_joints[g]] = d.inputs[:, :nj]
    T = hand.group_base[g]
    x = d.inputs[:, nj:].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    ref = gt.point_distances(q, x[:, None, :])[:, 0, hand.groups.index(g)]
    np.testing.assert_allclose(d.targets.min(axis=1), ref, atol=2e-6)
    assert (d.targets < 0).any() and (d.targets > 0.02).any()  # points inside and far away


def test_bad_specs():
    with pytest.raises(ValueError, match="kind"):
        DatasetSpec("grasp", 10)
    with pytest.raises(ValueError, match="needs a model"):
        DatasetSpec("object", 10)
    with pytest.raises(ValueError, match="no object model"):
        generate(DatasetSpec("object", 10, model="pinky"), root="/nonexistent-not-used", workers=0, progress=False)


def test_index_middle_ring_identical_in_their_base_frames(gt, rng):
    """Why middle and ring may reuse the index model: same distances in their own base frames."""
    hand = gt.hand
    qf = rng.uniform(hand.lower[:4], hand.upper[:4], size=(40, 4))
    xb = rng.uniform([-0.05, -0.05, -0.02], [0.05, 0.05, 0.15], size=(40, 3))
    out = []
    for g in ("index", "middle", "ring"):
        q = np.tile((hand.lower + hand.upper) / 2, (40, 1))
        q[:, hand.group_joints[g]] = qf
        T = hand.group_base[g]
        x = xb @ T[:3, :3].T + T[:3, 3]
        out.append(gt.point_distances(q, x[:, None])[:, 0, hand.groups.index(g)])
    np.testing.assert_allclose(out[1], out[0], atol=1e-7)
    np.testing.assert_allclose(out[2], out[0], atol=1e-7)


def test_invalid_model_reuse_is_refused(hand, tmp_path):
    text = hand.spec.source.read_text().replace('index = ["index", "middle", "ring"]', 'index = ["index", "middle", "thumb"]')
    text = text.replace('thumb = ["thumb"]\n', "")
    f = tmp_path / "hand.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match="index -> thumb is not valid"):
        Hand.load(f)
