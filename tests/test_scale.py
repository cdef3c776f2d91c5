"""The Ray backend of the long jobs (docs/scale.md) against the local one, on a local Ray instance:
the same dataset bit for bit, the same benchmark database (timings aside), the same search results;
a failing task retried; an interrupted sweep resumed; the missing extra named."""
from __future__ import annotations

import re
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest

from ompl_handnet.executor import LocalExecutor, make_executor

ray = pytest.importorskip("ray", reason="the ray extra: pip install -e '.[ray]'")

SWEEP = """
[problem]
name = sweep
suite = finger2/train
resolution = 0.03

[benchmark]
time_limit = 5.0
mem_limit = 8192
run_count = 2
seed = 3

[planner]
RRTConnect =
DynamicPRMstar =
"""


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance of 2 CPUs for the module; the test module's helpers travel by value."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield make_executor("ray")  # uses the running instance, does not own it
    ray.shutdown()


class FlakyOnce:
    """A task that fails the first time it runs anywhere (a marker file says it did), then works."""

    def __init__(self, fn, marker: Path):
        self.fn, self.marker = fn, str(marker)
        self.__name__ = f"flaky {fn.__name__}"

    def __call__(self, *args, **kw):
        import os

        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL)
        except FileExistsError:
            return self.fn(*args, **kw)
        os.close(fd)
        raise RuntimeError("this worker was lost (the first try fails)")


class StopAfter(LocalExecutor):
    """The local backend, interrupted (Ctrl-C) after ``n`` finished tasks."""

    def __init__(self, n: int):
        super().__init__(workers=1)
        self.n = n

    def map_unordered(self, fn, tasks, **kw):
        for k, item in enumerate(super().map_unordered(fn, tasks, **kw)):
            yield item
            if k + 1 >= self.n:
                raise KeyboardInterrupt


class Counting:
    """Wraps an executor; counts the tasks handed to it."""

    def __init__(self, ex):
        self.ex, self.tasks = ex, 0
        self.parallelism = ex.parallelism

    def map_unordered(self, fn, tasks, **kw):
        self.tasks += len(tasks)
        return self.ex.map_unordered(fn, tasks, **kw)


def _rows(db: Path) -> dict:
    """A benchmark database without its timing columns and process-specific text."""
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    timing = ("time", "memory", "totaltime", "date", "hostname", "cpuinfo")
    runs = [{k: v for k, v in dict(r).items() if not any(t in k for t in timing)}
            for r in con.execute("SELECT p.name AS planner, p.settings, e.name AS experiment, r.* FROM runs r "
                                 "JOIN plannerConfigs p ON p.id = r.plannerid JOIN experiments e ON e.id = r.experimentid "
                                 "ORDER BY r.id")]

    def setup(text):  # sampling rates, addresses and space counters belong to the process
        text = re.sub(r"samples drawn per second:.*", "", text)
        text = re.sub(r"memory address = 0x[0-9a-f]+", "", text)
        return re.sub(r"RealVectorSpace\d+", "RealVectorSpace", text)

    exps = [{k: (setup(v) if k == "setup" else v) for k, v in dict(e).items() if k not in timing}
            for e in con.execute("SELECT * FROM experiments ORDER BY id")]
    return {"runs": runs, "experiments": exps}


def _assert_same(got: dict, want: dict) -> None:
    """Equal databases: every value equal, real numbers to 1e-5 relative. The learned model computes
    in float32, and another process may round its last bits otherwise (the SIMD path of a product
    depends on memory alignment): DynamicPRMstar's gradient steps then move a node by ~1e-9 rad, and
    OMPL's 6 significant digits of a clearance may round the other way (0.00727613 vs 0.00727614)."""
    assert got.keys() == want.keys() and all(len(got[k]) == len(want[k]) for k in got)
    for table in got:
        for a, b in zip(got[table], want[table]):
            assert a.keys() == b.keys()
            for k in a:
                if isinstance(a[k], float) and isinstance(b[k], float):
                    assert a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-9), (table, k, a, b)
                else:
                    assert a[k] == b[k], (table, k, a[k], b[k])


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The 2-problem x 2-planner x 2-run sweep on the local backend (the reference)."""
    from ompl_handnet.benchmark import run_benchmark

    d = tmp_path_factory.mktemp("sweep")
    cfg = d / "sweep.cfg"
    cfg.write_text(SWEEP)
    r = run_benchmark(cfg, out=d / "local", quiet=True, problems=2)
    return cfg, _rows(r["db"])


def test_dataset_on_ray_equals_local_bit_for_bit(tmp_path, cluster):
    """Unbalanced self data (a balanced shard draws 4,096 configurations at a time: seconds each)."""
    from ompl_handnet.data import DatasetSpec, generate, load

    for spec in (DatasetSpec(kind="self", n=240, seed=5, shard_size=80, balance=None),
                 DatasetSpec(kind="object", n=120, seed=5, model="index", shard_size=40)):
        a = load(generate(spec, root=tmp_path / "local", workers=0, progress=False))
        b = load(generate(spec, root=tmp_path / "ray", progress=False, executor=cluster))
        assert a.inputs.dtype == b.inputs.dtype and a.targets.dtype == b.targets.dtype
        assert np.array_equal(a.inputs, b.inputs) and np.array_equal(a.targets, b.targets), spec


def test_sweep_on_ray_equals_local(tmp_path, sweep, cluster):
    """One task per (problem, planner, run) on Ray; one per (problem, run) with both planners locally."""
    from ompl_handnet.benchmark import run_benchmark

    cfg, local = sweep
    ex = Counting(cluster)
    r = run_benchmark(cfg, out=tmp_path, quiet=True, problems=2, executor=ex, split="planner")
    assert ex.tasks == 2 * 2 * 2
    got = _rows(r["db"])
    assert len(got["runs"]) == 2 * 2 * 2 and len(got["experiments"]) == 2
    _assert_same(got, local)
    assert not list(tmp_path.glob(".partial-*")) and not list(tmp_path.glob(".merge-*"))


def test_interrupted_sweep_resumes_on_ray(tmp_path, sweep, cluster):
    from ompl_handnet.benchmark import run_benchmark

    cfg, local = sweep
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(cfg, out=tmp_path, quiet=True, problems=2, executor=StopAfter(1))
    kept = sorted(f.name for f in (tmp_path / ".partial-sweep").glob("p*.json"))
    assert len(kept) == 1 and not list(tmp_path.glob("*.db"))
    ex = Counting(cluster)
    r = run_benchmark(cfg, out=tmp_path, quiet=True, problems=2, executor=ex)
    assert ex.tasks == 2 * 2 - 1  # (problem, run) tasks: the finished one skipped
    _assert_same(_rows(r["db"]), local)
    assert not (tmp_path / ".partial-sweep").exists()


def test_changed_benchmark_does_not_resume(tmp_path, sweep):
    import json

    from ompl_handnet.benchmark import run_benchmark

    cfg, _ = sweep
    part = tmp_path / ".partial-sweep"
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(cfg, out=tmp_path, quiet=True, problems=2, executor=StopAfter(1))
    assert json.loads((part / "manifest.json").read_text())["runs"] == 2
    with pytest.raises(KeyboardInterrupt):  # other overrides (1 run): the kept task is not reused
        run_benchmark(cfg, out=tmp_path, quiet=True, problems=2, runs=1, executor=StopAfter(1))
    assert json.loads((part / "manifest.json").read_text())["runs"] == 1
    assert len(list(part.glob("p*.json"))) == 1


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_failed_task_is_retried(tmp_path, cluster, backend):
    from ompl_handnet.data.datasets import DatasetSpec, _make_shard
    from ompl_handnet.hand import Hand

    spec = DatasetSpec(kind="self", n=40, seed=2, shard_size=20, balance=None)
    source = str(Hand.load("allegro_left").spec.source)
    tasks = [(spec, source, k, 20) for k in range(2)]
    want = [_make_shard(*t) for t in tasks]
    ex = cluster if backend == "ray" else LocalExecutor(workers=2)
    got = dict(ex.map_unordered(FlakyOnce(_make_shard, tmp_path / "failed"), tasks, progress=False))
    assert (tmp_path / "failed").exists()  # one try did fail
    for k in range(2):
        assert all(np.array_equal(a, b) for a, b in zip(got[k], want[k]))


def test_search_on_ray_equals_local(tmp_path, cluster):
    from ompl_handnet.data import DatasetSpec, generate, load
    from ompl_handnet.hand import Hand
    from ompl_handnet.learn.search import search_widths

    data = load(generate(DatasetSpec(kind="self", n=400, seed=7, shard_size=400, balance=None), root=tmp_path, workers=0,
                         progress=False))
    hand = Hand.load("allegro_left")
    kw = dict(n=400, folds=2, epochs=1, widths=[[16, 8]], progress=False)
    a = search_widths(data, hand, tmp_path, executor=LocalExecutor(workers=2), **kw)
    b = search_widths(data, hand, tmp_path, executor=cluster, **kw)
    assert a == b and len(a) == 1 and len(a["[16, 8]"]["folds"]) == 2


def test_missing_ray_extra_is_named(monkeypatch, run_cli):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ImportError, match=r"ompl_handnet\[ray\]"):
        make_executor("ray")
    code, err = run_cli("dataset", "self", "--n", "10", "--backend", "ray")
    assert code == 2 and "pip install 'ompl_handnet[ray]'" in err
    with pytest.raises(ValueError, match="unknown backend"):
        make_executor("slurm")
    with pytest.raises(ValueError, match="--address is for the ray backend"):
        make_executor("local", address="10.0.0.1:6379")
