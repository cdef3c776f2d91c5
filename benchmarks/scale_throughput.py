"""Throughput of the backends (docs/scale.md): the local processes against a local Ray instance.

    python benchmarks/scale_throughput.py [--shards 8 --shard-size 1000] [--out benchmarks/results/scale_throughput.md]

Measured, in one run on this machine:

1. **Dataset generation** (``ompl-handnet dataset self``, balanced, the real job): samples per second
   with the local backend (1 and 2 worker processes; forked, they inherit this process's warm
   kernels) and the Ray backend (a local instance of 1 and 2 CPUs: first with new workers, which
   import the package and build their kernels, then again with the same workers), each into a
   fresh folder; the datasets are compared bit for bit.
2. **Per-task overhead**: the median wall time per task of a batch of no-op tasks (the executor's
   own cost: submission, pickling, scheduling, result), local pool vs Ray.
3. **Benchmark task overhead**: a 4-run benchmark of one planner in 4 tasks (``run_block`` 1) vs
   one task (``run_block`` 4), wall time minus the runs' solve times (the runs differ: the blocks
   change OMPL's random numbers): the difference per extra task (OMPL's Benchmark set-up, mostly
   its ~1,000 validity checks for the setup text).

The Ray instance's start (``ray.init``) is reported apart: a cluster is started once, not per job.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

CONFIG = """
[problem]
name = overhead
scene = 2d_static
resolution = 0.03

[benchmark]
time_limit = 2.0
mem_limit = 8192
run_count = 4
seed = 1

[planner]
RRTConnect =
"""


def noop(i: int) -> int:
    return i


def _dataset(spec, root: Path, executor) -> tuple[float, Path]:
    from ompl_handnet.data import generate

    t = time.perf_counter()
    folder = generate(spec, root=root, progress=False, executor=executor)
    return time.perf_counter() - t, folder


def _overhead(executor, n: int) -> float:
    """Median seconds per no-op task over 3 batches of ``n``."""
    times = []
    for _ in range(3):
        t = time.perf_counter()
        for _ in executor.map_unordered(noop, [(i,) for i in range(n)], progress=False):
            pass
        times.append((time.perf_counter() - t) / n)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shards", type=int, default=8)
    ap.add_argument("--shard-size", type=int, default=1000)
    ap.add_argument("--tasks", type=int, default=200, help="no-op tasks per overhead batch")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    import ray

    from ompl_handnet.benchmark import run_benchmark
    from ompl_handnet.data import DatasetSpec, load
    from ompl_handnet.executor import LocalExecutor, RayExecutor

    spec = DatasetSpec(kind="self", n=args.shards * args.shard_size, seed=11, shard_size=args.shard_size)
    rows, overhead, ref = [], {}, None
    tmp = Path(tempfile.mkdtemp(prefix="scale-"))
    try:
        for cpus in (1, 2):
            ex = LocalExecutor(workers=cpus)
            dt, folder = _dataset(spec, tmp / f"local{cpus}", ex)
            ref = load(folder) if ref is None else ref
            rows.append(("local", cpus, dt, True))
            if cpus == 2:
                overhead["local"] = _overhead(ex, args.tasks)
        for cpus in (1, 2):
            t = time.perf_counter()
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
            start = time.perf_counter() - t
            with RayExecutor() as ex:
                for warm in (False, True):  # new workers (imports, kernels), then the same workers again
                    dt, folder = _dataset(spec, tmp / f"ray{cpus}{warm}", ex)
                    d = load(folder)
                    same = bool(np.array_equal(d.inputs, ref.inputs) and np.array_equal(d.targets, ref.targets))
                    rows.append(("ray, warm workers" if warm else "ray, new workers", cpus, dt, same))
                if cpus == 2:
                    overhead["ray"] = _overhead(ex, args.tasks)
                    overhead["ray_start"] = start
            ray.shutdown()
        cfg = tmp / "overhead.cfg"
        cfg.write_text(CONFIG)
        walls, solving = {}, {}
        for block in (1, 4):
            import sqlite3

            t = time.perf_counter()
            r = run_benchmark(cfg, out=tmp / f"bench{block}", quiet=True, run_block=block)
            walls[block] = time.perf_counter() - t
            solving[block] = sqlite3.connect(r["db"]).execute("SELECT SUM(time) FROM runs").fetchone()[0]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    lines = [f"Dataset: self, balanced, {spec.n:,} samples in {args.shards} shards of {args.shard_size:,} "
             f"(one task per shard); {time.strftime('%Y-%m-%d')}, this machine.", "",
             "| backend | CPUs | wall (s) | samples/s | vs local, 1 | same data as local |", "|---|---|---|---|---|---|"]
    base = rows[0][2]
    for backend, cpus, dt, same in rows:
        lines.append(f"| {backend} | {cpus} | {dt:.1f} | {spec.n / dt:,.0f} | {base / dt:.2f}x | {'yes' if same else 'NO'} |")
    lines += ["", f"Per-task overhead (median of 3 batches of {args.tasks} no-op tasks, 2 CPUs): local pool "
              f"{overhead['local'] * 1e3:.2f} ms, Ray {overhead['ray'] * 1e3:.2f} ms per task; starting the local "
              f"Ray instance (ray.init, 2 CPUs) {overhead['ray_start']:.1f} s.", "",
              f"Benchmark task overhead (2d_static, RRTConnect, 4 runs of <= 2 s, local backend; wall minus the "
              f"runs' solve times): 4 tasks {walls[1] - solving[1]:.1f} s, 1 task {walls[4] - solving[4]:.1f} s: "
              f"{((walls[1] - solving[1]) - (walls[4] - solving[4])) / 3:.2f} s per extra task."]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text("# Backend throughput (benchmarks/scale_throughput.py)\n\n" + text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
