"""Dataset shards: atomic writes, bad shards regenerated on resume, named on load."""
import json
import shutil

import numpy as np
import pytest

from ompl_handnet.data import DatasetSpec, generate, load


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    spec = DatasetSpec("self", 300, seed=11, shard_size=100)
    folder = generate(spec, root=root, workers=0, progress=False)
    return root, spec, folder, load(folder)


def _copy(small, tmp_path):
    root, spec, folder, data = small
    new_root = tmp_path / "root"
    dest = new_root / folder.relative_to(root)
    shutil.copytree(folder, dest)
    return new_root, spec, dest, data


def test_written_shards_are_whole_and_leave_no_temporary_files(small):
    root, spec, folder, data = small
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.json", "shard_00000.npz", "shard_00001.npz",
                                                       "shard_00002.npz"]
    assert data.inputs.shape == (300, 16) and data.inputs.dtype == np.float32
    json.loads((folder / "metadata.json").read_text())


@pytest.mark.parametrize("damage", ["truncate", "empty", "short", "stale-tmp"])
def test_resume_regenerates_a_bad_shard_bit_for_bit(small, tmp_path, damage):
    root, spec, folder, data = _copy(small, tmp_path)
    shard = folder / "shard_00001.npz"
    original = shard.read_bytes()
    if damage == "truncate":
        shard.write_bytes(original[: len(original) // 2])
    elif damage == "empty":
        shard.write_bytes(b"")
    elif damage == "short":  # a whole npz of the wrong length
        np.savez(shard, inputs=data.inputs[:10], targets=data.targets[:10])
    else:  # a killed writer's temporary file beside a good shard
        (folder / ".shard_00001.123.tmp.npz").write_bytes(original[:100])
    generate(spec, root=root, workers=0, progress=False)
    after = load(folder)
    np.testing.assert_array_equal(after.inputs, data.inputs)
    np.testing.assert_array_equal(after.targets, data.targets)
    assert after.inputs.dtype == np.float32 and after.targets.dtype == np.float32
    with np.load(shard) as z:
        np.testing.assert_array_equal(z["inputs"], data.inputs[100:200])
    assert not list(folder.glob(".shard_*"))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong-columns"])
def test_load_names_a_bad_shard_and_how_to_regenerate_it(small, tmp_path, damage):
    root, spec, folder, data = _copy(small, tmp_path)
    shard = folder / "shard_00002.npz"
    if damage == "truncate":
        shard.write_bytes(shard.read_bytes()[:-200])
    elif damage == "garbage":
        shard.write_bytes(b"not a zip file at all" * 10)
    else:
        np.savez(shard, inputs=data.inputs[200:, :8], targets=data.targets[200:])
    for check in (True, False):
        with pytest.raises(ValueError) as e:
            load(folder, check=check)
        msg = str(e.value)
        assert str(shard) in msg and "ompl-handnet dataset self --n 300 --seed 11" in msg, msg
        assert "--shard-size 100" in msg and f"--root {root}" in msg, msg
    # following the advice repairs it
    generate(spec, root=root, workers=0, progress=False)
    np.testing.assert_array_equal(load(folder).targets, data.targets)


def test_resume_with_workers_regenerates_bad_shards(small, tmp_path):
    root, spec, folder, data = _copy(small, tmp_path)
    for k in (0, 2):
        f = folder / f"shard_{k:05d}.npz"
        f.write_bytes(f.read_bytes()[:50])
    generate(spec, root=root, workers=2, progress=False)
    after = load(folder)
    np.testing.assert_array_equal(after.inputs, data.inputs)
    np.testing.assert_array_equal(after.targets, data.targets)
