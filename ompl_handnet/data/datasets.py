"""Datasets of exact signed distances, generated in parallel tasks, resumable, with metadata.

Two kinds:

- ``self``: configurations ``q`` uniform within the joint limits, labelled by
  :meth:`GroundTruth.self_distances` (``(n, 10)`` m), balanced so that a fraction ``balance`` (the
  paper: one half) is collision-free (every group pair > 0).
- ``object``: for one hand-object model (``palm``, ``thumb``, ``index``; see ``object_models`` in
  the hand description): the group's joints at random, a point drawn uniformly in the cuboid hull of
  one of its bodies scaled 1.1, 2 or 5 times (the paper), and the signed distance from the point to
  each of the group's bodies. Inputs are ``[q_group, x]`` with ``x`` in the group's base frame.

A dataset is a folder of shards (``shard_00000.npz`` ...) and a ``metadata.json`` (hand, geometry
hash, sampling settings, seed, package version). Shard k is drawn from seed ``(seed, k)``, so an
interrupted generation resumes where it stopped and gives the same data. Loading checks the geometry
hash against the current hand: data labelled on other geometry is refused.

Shards (and the metadata) are written atomically (temporary file, fsync, rename, folder fsync). On
resume every existing shard is verified (it opens as npz, its arrays have the expected dtype and
shape) and a bad one is generated again; :func:`load` verifies them too and names a bad shard in a
``ValueError`` that says how to regenerate it. One task per shard runs on an executor
(:mod:`~ompl_handnet.executor`: this machine's worker processes by default, or a Ray cluster); the
shards are written by this process as they arrive. Local workers ignore Ctrl-C (the parent handles
it: the pool is killed, no waiting for running shards) and die with the parent, even a SIGKILLed one.
"""
from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..geometry import HandGeometry
from ..hand import Hand
from ..resources import cache_dir

__all__ = ["DatasetSpec", "Dataset", "dataset_path", "generate", "load"]

_FORMAT = 1

log = logging.getLogger("ompl_handnet")


@dataclass(frozen=True)
class DatasetSpec:
    """What to generate.

    Parameters
    ----------
    kind : "self" or "object"
    n : number of samples
    seed : base seed
    hand : hand name or path
    model : for ``object``: the hand-object model (a key of the hand's ``object_models``)
    balance : for ``self``: fraction of collision-free samples (None: no balancing)
    scales : for ``object``: cuboid hull scale factors, each drawn with equal probability
    shard_size : samples per shard (the unit of work and of resumption)
    """

    kind: str
    n: int
    seed: int = 0
    hand: str = "allegro_left"
    model: str | None = None
    balance: float | None = 0.5
    scales: tuple[float, ...] = (1.1, 2.0, 5.0)
    shard_size: int = 50_000

    def __post_init__(self):
        if self.kind not in ("self", "object"):
            raise ValueError(f"dataset kind must be 'self' or 'object', got {self.kind!r}")
        if self.n <= 0 or self.shard_size <= 0:
            raise ValueError("n and shard_size must be positive")
        if self.kind == "object" and not self.model:
            raise ValueError("an object dataset needs a model (e.g. 'index')")
        if self.balance is not None and not 0 < self.balance < 1:
            raise ValueError("balance must be in (0, 1) or None")

    @property
    def name(self) -> str:
        kind = self.kind if self.kind == "self" else f"object-{self.model}"
        return f"{kind}-n{self.n}-s{self.seed}"


@dataclass
class Dataset:
    """A loaded dataset: ``inputs`` ``(n, d_in)``, ``targets`` ``(n, d_out)`` (m), and its metadata."""

    inputs: np.ndarray
    targets: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.inputs)


def dataset_path(spec: DatasetSpec, root: str | os.PathLike | None = None) -> Path:
    """Folder of a dataset: ``<root or cache>/datasets/<hand>/<name>``."""
    hand = Path(spec.hand).stem if spec.hand.endswith(".toml") else spec.hand
    base = Path(root) if root is not None else cache_dir("datasets")
    return base / hand / spec.name


def _metadata(spec: DatasetSpec, hand: Hand, geometry: HandGeometry) -> dict:
    meta = {
        "format": _FORMAT,
        "spec": asdict(spec),
        "hand": hand.name,
        "geometry_hash": geometry.hash,
        "package_version": __version__,
        "joint_names": hand.joint_names,
    }
    if spec.kind == "self":
        meta["inputs"] = hand.joint_names
        meta["targets"] = [f"{a}-{b}" for a, b in hand.group_pairs]
    else:
        g = hand.spec.object_models[spec.model][0]
        meta["group"] = g
        meta["inputs"] = [hand.joint_names[i] for i in hand.group_joints[g]] + ["x", "y", "z"]
        meta["targets"] = [b.name for b in geometry.bodies if b.group == g]
        meta["frame"] = f"{g} base frame"
    return meta


# ------------------------------------------------------------------------------ sampling (one shard)
def _self_shard(kernel, hand: Hand, rng: np.random.Generator, n: int, balance: float | None):
    if balance is None:
        q = hand.sample(n, rng)
        return q, kernel.self_distances(q)
    want = {True: int(round(n * balance)), False: n - int(round(n * balance))}
    got = {True: [], False: []}
    count = {True: 0, False: 0}
    batch = min(4096, max(256, 4 * n))  # 4,096 for every shard of >= 1,024 samples (the shipped data)
    while count[True] < want[True] or count[False] < want[False]:
        q = hand.sample(batch, rng)
        d = kernel.self_distances(q)
        free = d.min(axis=1) > 0
        for cls in (True, False):
            sel = free == cls
            if count[cls] < want[cls] and sel.any():
                got[cls].append((q[sel], d[sel]))
                count[cls] += int(sel.sum())
    parts = [(np.concatenate([a for a, _ in got[c]])[: want[c]], np.concatenate([b for _, b in got[c]])[: want[c]])
             for c in (True, False)]
    q = np.concatenate([p[0] for p in parts])
    d = np.concatenate([p[1] for p in parts])
    perm = rng.permutation(len(q))
    return q[perm], d[perm]


def _object_shard(kernel, hand: Hand, rng: np.random.Generator, n: int, model: str, scales):
    g = hand.spec.object_models[model][0]
    geo = kernel.g
    bodies = np.flatnonzero(geo.body_group == hand.groups.index(g))
    joints = hand.group_joints[g]
    q = np.tile((hand.lower + hand.upper) / 2, (n, 1))
    q[:, joints] = rng.uniform(hand.lower[joints], hand.upper[joints], size=(n, len(joints)))
    which = bodies[rng.integers(len(bodies), size=n)]
    scale = np.asarray(scales)[rng.integers(len(scales), size=n)]
    lo = np.stack([geo.bodies[b].vertices.min(0) for b in range(len(geo.bodies))])
    hi = np.stack([geo.bodies[b].vertices.max(0) for b in range(len(geo.bodies))])
    c, half = (lo + hi) / 2, (hi - lo) / 2
    local = c[which] + (rng.uniform(-1, 1, size=(n, 3)) * half[which]) * scale[:, None]
    T = geo.body_poses(q)[np.arange(n), which]  # pose of the chosen body
    x_world = np.einsum("nij,nj->ni", T[:, :3, :3], local) + T[:, :3, 3]
    d = kernel.body_point_distances(q, x_world[:, None, :], bodies)[:, 0]
    base = hand.group_base[g]
    x_base = (x_world - base[:3, 3]) @ base[:3, :3]  # R^T (x - p)
    return np.concatenate([q[:, joints], x_base], axis=1), d


def _make_shard(spec: DatasetSpec, spec_path: str, k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    from ..groundtruth import process_kernel

    kernel = process_kernel(spec_path)
    hand = kernel.g.hand
    rng = np.random.default_rng([spec.seed, k])
    if spec.kind == "self":
        return _self_shard(kernel, hand, rng, n, spec.balance)
    return _object_shard(kernel, hand, rng, n, spec.model, spec.scales)


def _shard_file(folder: Path, k: int) -> Path:
    return folder / f"shard_{k:05d}.npz"


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not possible everywhere (Windows)
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_shard(folder: Path, k: int, inputs: np.ndarray, targets: np.ndarray) -> None:
    """Write shard ``k`` atomically: a temporary file, flushed and fsynced, renamed over the shard,
    the folder fsynced. A crash or kill leaves the old shard or none, never a part of one."""
    tmp = folder / f".shard_{k:05d}.{os.getpid()}.tmp.npz"
    try:
        with open(tmp, "wb") as f:
            np.savez(f, inputs=inputs.astype(np.float32), targets=targets.astype(np.float32))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, _shard_file(folder, k))
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(folder)


class _BadShard(Exception):
    pass


def _read_shard(path: Path, n: int, d_in: int, d_out: int) -> tuple[np.ndarray, np.ndarray]:
    """``(inputs, targets)`` of the shard file at ``path``, checked: it opens as npz and holds float32
    ``inputs`` ``(n, d_in)`` and ``targets`` ``(n, d_out)``, all readable (zip CRCs checked). Raises
    :class:`_BadShard` saying what is wrong."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            if names != {"inputs", "targets"}:
                raise _BadShard(f"holds arrays {sorted(names)}, not ['inputs', 'targets']")
            out = []
            for key, cols in (("inputs", d_in), ("targets", d_out)):
                a = z[key]  # reads the array: a truncated or corrupt member fails here
                if a.dtype != np.float32 or a.shape != (n, cols):
                    raise _BadShard(f"has {key} {a.dtype} {a.shape}, expected float32 {(n, cols)}")
                out.append(a)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise _BadShard(f"cannot be read ({type(e).__name__}: {e})") from None
    return out[0], out[1]


def _shard_problem(path: Path, n: int, d_in: int, d_out: int) -> str | None:
    """Why the shard file at ``path`` is not a whole shard of ``n`` rows (``None``: it is)."""
    try:
        _read_shard(path, n, d_in, d_out)
    except _BadShard as e:
        return str(e)
    return None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _shard_sizes(spec: DatasetSpec) -> list[int]:
    return [min(spec.shard_size, spec.n - s) for s in range(0, spec.n, spec.shard_size)]


def _regenerate_hint(spec: DatasetSpec, folder: Path) -> str:
    """How to regenerate a dataset's bad or missing shards (generate again: they are deterministic)."""
    default_scales = DatasetSpec.__dataclass_fields__["scales"].default
    if tuple(spec.scales) != tuple(default_scales):
        return f"run ompl_handnet.data.generate({spec!r}, root={str(folder.parent.parent)!r}) again"
    cmd = [f"ompl-handnet dataset {spec.kind} --n {spec.n} --seed {spec.seed}"]
    if spec.model:
        cmd.append(f"--model {spec.model}")
    cmd.append(f"--hand {spec.hand} --balance {0 if spec.balance is None else spec.balance} "
               f"--shard-size {spec.shard_size} --root {folder.parent.parent}")
    return f"run `{' '.join(cmd)}` (or generate() with the same settings) again: it replaces bad shards"


def generate(
    spec: DatasetSpec,
    root: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: bool = True,
    executor=None,
) -> Path:
    """Generate (or finish generating) a dataset; returns its folder.

    Shards already on disk are kept. A folder holding a dataset of other settings or geometry is
    refused rather than mixed. One task per shard runs on ``executor`` (an
    :class:`~ompl_handnet.executor.Executor`; default: ``workers`` local processes); the shards do
    not depend on where they were computed (shard k is drawn from seed ``(seed, k)``).
    """
    hand = Hand.load(spec.hand)
    geometry = HandGeometry(hand)
    if spec.kind == "object" and spec.model not in hand.spec.object_models:
        raise ValueError(f"hand {hand.name!r} has no object model {spec.model!r}; it has {list(hand.spec.object_models)}")
    folder = dataset_path(spec, root)
    folder.mkdir(parents=True, exist_ok=True)
    meta = _metadata(spec, hand, geometry)
    meta_file = folder / "metadata.json"
    if meta_file.exists():
        old = json.loads(meta_file.read_text())
        same_spec = old.get("spec") == json.loads(json.dumps(meta["spec"]))  # tuples come back as lists
        if not same_spec or old.get("geometry_hash") != meta["geometry_hash"]:
            raise ValueError(f"{folder} holds a dataset with other settings or geometry; remove it or choose another root")
    else:
        meta["created"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        _write_atomic(meta_file, json.dumps(meta, indent=1))
    sizes = _shard_sizes(spec)
    for stale in folder.glob(".shard_*.tmp.npz"):  # left by a killed writer
        stale.unlink(missing_ok=True)
    d_in, d_out = len(meta["inputs"]), len(meta["targets"])
    todo = []
    for k in range(len(sizes)):
        f = _shard_file(folder, k)
        if not f.exists():
            todo.append(k)
        elif (why := _shard_problem(f, sizes[k], d_in, d_out)) is not None:
            log.warning("shard %s %s: regenerating it", f, why)
            todo.append(k)
    from ..executor import make_executor

    executor = executor or make_executor("local", workers)
    spec_path = str(hand.spec.source)
    tasks = [(spec, spec_path, k, sizes[k]) for k in todo]
    # shards are written here, as they arrive (from any worker or machine): one file each, atomically
    for i, (inputs, targets) in executor.map_unordered(
            _make_shard, tasks, desc=f"dataset {spec.name}", progress=progress, units=[sizes[k] for k in todo],
            unit="sample", initial=spec.n - sum(sizes[k] for k in todo)):
        _write_shard(folder, todo[i], inputs, targets)
    return folder


def load(path: str | os.PathLike, hand: Hand | str | None = None, check: bool = True) -> Dataset:
    """Load a dataset folder. With ``check``, refuse it unless it is complete and labelled on the
    current geometry of ``hand`` (default: the hand named in its metadata)."""
    folder = Path(path)
    meta_file = folder / "metadata.json"
    if not meta_file.exists():
        raise ValueError(f"{folder} is not a dataset (no metadata.json)")
    meta = json.loads(meta_file.read_text())
    spec = DatasetSpec(**{**meta["spec"], "scales": tuple(meta["spec"]["scales"])})
    shards = sorted(folder.glob("shard_*.npz"))
    n_shards = -(-spec.n // spec.shard_size)
    if check:
        h = hand if isinstance(hand, Hand) else Hand.load(hand or meta["spec"]["hand"])
        current = HandGeometry(h).hash
        if meta["geometry_hash"] != current:
            raise ValueError(
                f"dataset {folder} was labelled on other geometry (hash {meta['geometry_hash'][:12]}, "
                f"current {h.name} {current[:12]}): regenerate it"
            )
        if len(shards) != n_shards:
            raise ValueError(f"dataset {folder} is incomplete ({len(shards)} of {n_shards} shards): run generate again")
    sizes = _shard_sizes(spec)
    d_in, d_out = len(meta["inputs"]), len(meta["targets"])
    inputs, targets = [], []
    for s in shards:
        try:
            k = int(s.stem.split("_")[1])
        except (IndexError, ValueError):
            raise ValueError(f"dataset {folder}: unexpected shard file {s.name}; remove it") from None
        try:
            if k >= len(sizes):
                raise _BadShard(f"is not one of its {len(sizes)} shards")
            a, b = _read_shard(s, sizes[k], d_in, d_out)
        except _BadShard as e:
            raise ValueError(f"dataset shard {s} {e}: {_regenerate_hint(spec, folder)}") from None
        inputs.append(a)
        targets.append(b)
    return Dataset(inputs=np.concatenate(inputs), targets=np.concatenate(targets), metadata=meta)
