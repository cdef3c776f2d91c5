"""Ctrl-C and process hygiene: interrupts end OMPL solves (C++ planners included) quickly and surface as
KeyboardInterrupt in Python, the CLI exits 130 leaving nothing behind, workers die with their parent.

Everything that could abort runs in a subprocess, so an abort cannot take pytest down.
"""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and PR_SET_PDEATHSIG")

ROOT = Path(__file__).parents[1]



def _sigint(p) -> tuple[int, float]:
    """Send SIGINT to process ``p``; its exit code and the seconds it took to exit."""
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    rc = p.wait(30)
    return rc, time.monotonic() - t0


def _reap(p) -> None:
    if p.poll() is None:
        p.kill()
        p.wait()

def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a background shell may have left SIGINT ignored


def _children(pid: int) -> list[int]:
    """All descendants of ``pid`` (from /proc/<pid>/task/*/children)."""
    out = []
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out += [int(x) for x in f.read().split()]
    except (FileNotFoundError, ProcessLookupError):
        return []
    return out + [k for c in out for k in _children(c)]


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a reaper counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _wait_gone(pids, timeout: float) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


class _Output:
    """Collects a process's output in a thread; ``wait_for(text)``."""

    def __init__(self, proc):
        self.buf = bytearray()
        self.proc = proc
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        while chunk := self.proc.stdout.read1(4096):
            self.buf.extend(chunk)

    def wait_for(self, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text.encode() in self.buf:
                return True
            if self.proc.poll() is not None:
                time.sleep(0.2)
                return text.encode() in self.buf
            time.sleep(0.05)
        return False

    @property
    def text(self) -> str:
        return self.buf.decode(errors="replace")


CONFIG = """\
[problem]
name = sigint
scene = 16d_static
resolution = 0.03

[benchmark]
time_limit = 5.0
mem_limit = 8192
run_count = 2
seed = 1

[planner]
{first} =
{second} =
"""


@pytest.mark.parametrize("first,second", [("PRMstar", "RRTstar"), ("RRTstar", "PRMstar")])
def test_sigint_during_benchmark_exits_130_and_keeps_finished_runs(tmp_path, first, second):
    cfg = tmp_path / "sigint.cfg"
    cfg.write_text(CONFIG.format(first=first, second=second))
    out = tmp_path / "out"
    out.mkdir()
    earlier = out / "earlier.db"
    earlier.write_bytes(b"an earlier result\x00" * 100)
    before = earlier.read_bytes()
    p = subprocess.Popen([sys.executable, "-m", "ompl_handnet.cli", "benchmark", cfg, "--runs", "2",
                          "--time-limit", "5", "--out", out], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, preexec_fn=_default_sigint)
    o = _Output(p)
    try:
        # after the first task (run 0 of both planners; its verification may have started the ground
        # truth's workers), 1 s into the second run of the first planner: a C++ planner is solving (5 s limit)
        assert o.wait_for("2/4", 90), o.text
        time.sleep(1.0)
        assert p.poll() is None, o.text
        kids = _children(p.pid)
        rc, dt = _sigint(p)
    finally:
        _reap(p)
    print(f"{first}: SIGINT -> exit {rc} in {dt:.2f} s; children {kids}")
    assert rc == 130, o.text
    assert dt < 6.0, f"exit took {dt:.2f} s (the run's limit is 5 s)"
    assert "terminate called" not in o.text and "interrupted" in o.text, o.text
    # no database or log yet; the finished task (run 0) kept for a rerun to resume from
    assert sorted(f.name for f in out.iterdir()) == [".partial-sigint", "earlier.db"]
    kept = sorted(f.name for f in (out / ".partial-sigint").iterdir())
    assert kept == ["manifest.json", "p0000-learned-e0_1-r00000-n1.json"], kept
    assert earlier.read_bytes() == before
    assert _wait_gone(kids, 3.0) == [], "worker processes outlived the benchmark"


SOLVE_SCRIPT = r"""
import json, sys, time
from ompl import geometric as og
from ompl_handnet import interrupts
from ompl_handnet.hand import Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.api import make_setup
from ompl_handnet.planning.scenefile import load_scene


def main():
    problem = load_scene("16d_static", validate=False)
    hand = Hand.load("allegro_left")
    model = DistanceModel.load(hand.name)
    res = {}
    for name, plain in [("RRTConnect", False), ("RRTstar", False), ("PRMstar", False), ("RRTstar", True), ("PRMstar", True)]:
        ss, space, chk = make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe, problem.joints,
                                    model, 0.03, checker="learned")
        ss.setPlanner(getattr(og, name)(ss.getSpaceInformation()))
        calls, raised = [0], [None]

        def failing(real, calls=calls, raised=raised):  # Ctrl-C inside isValid/checkMotion
            def query(Q):
                calls[0] += 1
                if calls[0] == 150:
                    raised[0] = time.perf_counter()
                    raise KeyboardInterrupt
                return real(Q)
            return query

        # every query path of the checker: distances, batched decisions (checkMotion), one-state isValid
        chk._min_distance, chk._free, chk._one_free = (failing(f) for f in (chk._min_distance, chk._free,
                                                                             chk._one_free))
        t0 = time.perf_counter()
        key = name + ("/plain" if plain else "")
        try:
            if plain:  # OMPL's own timed condition: runs out its limit, the interrupt stays pending
                ss.solve(1.0)
                res[key + "/pending"] = interrupts.requested()
                chk.distances(space.from_full(problem.start)[None])  # first batched query raises it
            else:
                interrupts.solve(ss, 5.0)
            res[key] = None
        except KeyboardInterrupt:
            res[key] = time.perf_counter() - (raised[0] or t0)
        assert not interrupts.requested()
    print("RESULT", json.dumps(res))


main()
"""


def test_keyboard_interrupt_in_callbacks_ends_solves(tmp_path):
    f = tmp_path / "solve.py"
    f.write_text(SOLVE_SCRIPT)
    r = subprocess.run([sys.executable, f], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    line = next(l for l in r.stdout.splitlines() if l.startswith("RESULT "))
    res = json.loads(line[7:])
    print(res)
    for name in ("RRTConnect", "RRTstar", "PRMstar"):  # interrupts.solve(ss, 5.0)
        assert res[name] is not None and res[name] < 1.5, (name, res)
    for name in ("RRTstar", "PRMstar"):  # plain ss.solve(1.0): no abort, the interrupt surfaces afterwards
        assert res[f"{name}/plain/pending"] is True and res[f"{name}/plain"] is not None, res


POOL_SCRIPT = r"""
import os, sys, time
import numpy as np
from ompl_handnet.groundtruth import GroundTruth

gt = GroundTruth("allegro_left", workers=2, progress=False)
q = gt.hand.sample(4000, np.random.default_rng(0))
gt.self_distances(q)  # parallel: starts the pool
print("WORKERS", " ".join(str(p.pid) for p in gt._pool._processes.values()), flush=True)
time.sleep(600)
"""


def test_ground_truth_workers_die_with_a_killed_parent(tmp_path):
    f = tmp_path / "pool.py"
    f.write_text(POOL_SCRIPT)
    p = subprocess.Popen([sys.executable, f], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         preexec_fn=_default_sigint)
    o = _Output(p)
    try:
        assert o.wait_for("WORKERS", 60) and o.wait_for("\n", 1), o.text
        line = next(l for l in o.text.splitlines() if l.startswith("WORKERS"))
        workers = [int(x) for x in line.split()[1:]]
        assert len(workers) == 2 and all(_alive(w) for w in workers)
        os.kill(workers[0], signal.SIGINT)  # workers leave Ctrl-C to the parent
        time.sleep(0.5)
        assert _alive(workers[0])
        p.kill()  # SIGKILL: no Python cleanup in the parent
        p.wait(10)
        assert _wait_gone(workers, 5.0) == []
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


DATASET_SCRIPT = r"""
import sys
from ompl_handnet.data import DatasetSpec, generate
generate(DatasetSpec("self", 400_000, seed=5, shard_size=100_000), root=sys.argv[1], workers=2, progress=False)
"""


def test_dataset_workers_die_with_a_killed_parent(tmp_path):
    f = tmp_path / "ds.py"
    f.write_text(DATASET_SCRIPT)
    p = subprocess.Popen([sys.executable, f, tmp_path / "root"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, preexec_fn=_default_sigint)
    o = _Output(p)
    try:
        end = time.monotonic() + 60
        while len(kids := _children(p.pid)) < 2 and time.monotonic() < end and p.poll() is None:
            time.sleep(0.1)
        assert len(kids) >= 2, o.text
        time.sleep(0.5)
        p.kill()
        p.wait(10)
        assert _wait_gone(kids, 5.0) == []
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_sigint_during_dataset_generation_kills_the_pool(tmp_path):
    root = tmp_path / "root"
    p = subprocess.Popen([sys.executable, "-m", "ompl_handnet.cli", "dataset", "self", "--n", "400000", "--shard-size",
                          "100000", "--workers", "2", "--root", root, "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, preexec_fn=_default_sigint)
    o = _Output(p)
    try:
        end = time.monotonic() + 60
        while len(kids := _children(p.pid)) < 2 and time.monotonic() < end and p.poll() is None:
            time.sleep(0.1)
        assert len(kids) >= 2, o.text
        time.sleep(0.5)  # the workers are computing 100,000-sample shards
        rc, dt = _sigint(p)
    finally:
        _reap(p)
    assert rc == 130 and dt < 5.0, (rc, dt, o.text)
    assert _wait_gone(kids, 3.0) == []
    assert not list(root.rglob(".shard_*")), list(root.rglob("*"))  # no half-written shard
