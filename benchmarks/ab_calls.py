"""Before/after of the public per-state calls, both versions in one process, alternated round by round.

This machine's speed moves by up to 2x between runs minutes apart, so two separate runs of
``model_calls.py`` cannot show a 20 % change. Here a checkout of the old version (``--base``, e.g.
``git worktree add ../base <commit>``) and this working tree are imported side by side (their
``ompl_handnet`` modules swapped in ``sys.modules`` between rounds), and each round times every call
in both. Reported: each version's median time and the median over rounds of the per-round ratio.

Calls (16d_static's open hand -> fist problem; states uniform in the limits, or near the straight
segment with N(0, 0.1 rad)): ``DistanceModel.min_distance`` on one state (self only; 4 spheres; 48
surface points, with and without gradient), per state at a batch of 64, and through OMPL: ``isValid``
on uniform states (``si.isValid``, one at a time), the batched motion validator's states on random
0.1-0.3 rad edges, and the reactive control step with the glue stick (``reactive_speed.py``).

    git worktree add ../base HEAD~1
    python benchmarks/ab_calls.py --base ../base [--rounds 9] [--paths 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _purge() -> dict:
    return {k: sys.modules.pop(k) for k in list(sys.modules) if k == "ompl_handnet" or k.startswith("ompl_handnet.")}


def load_versions(base: Path) -> dict:
    """``{"base": modules, "new": modules}``: each checkout's ompl_handnet modules, imported apart."""
    editable = [f for f in sys.meta_path if "editable" in repr(f).lower() or "editable" in type(f).__module__.lower()]
    out = {}
    for name, path, finders in (("base", base, []), ("new", ROOT, editable)):
        for f in editable:
            if f in sys.meta_path:
                sys.meta_path.remove(f)
        sys.meta_path.extend(finders)
        sys.path.insert(0, str(path))
        import ompl_handnet  # noqa: F401
        import ompl_handnet.learn.model  # noqa: F401
        import ompl_handnet.planning  # noqa: F401
        import ompl_handnet.planning.api  # noqa: F401
        import ompl_handnet.planning.ds  # noqa: F401
        import ompl_handnet.planning.verify  # noqa: F401
        import ompl_handnet.planning.problems  # noqa: F401
        import ompl_handnet.planning.scenefile  # noqa: F401

        sys.path.remove(str(path))
        mods = _purge()
        where = Path(mods["ompl_handnet"].__file__).resolve()
        if path.resolve() not in where.parents:
            raise SystemExit(f"{name}: imported {where}, not from {path}")
        out[name] = mods
    return out


def use(mods: dict) -> None:
    _purge()
    sys.modules.update(mods)


def certify_paths(M: dict, n: int) -> list:
    """``n`` 16d_static paths as ``plan()`` returns them (RRTConnect, seeds 0..; unverified)."""
    problem = M["ompl_handnet.planning.problems"].open_hand_to_fist()
    paths, seed = [], 0
    while len(paths) < n and seed < 4 * n:
        r = M["ompl_handnet.planning.api"].plan(problem.start, problem.goal, problem.scene, planner="RRTConnect",
                                                time_limit=2.0, d_safe=problem.d_safe, seed=seed, verify=False)
        if r.solved:
            paths.append(r.path)
        seed += 1
    return paths


def calls(M: dict, paths: list) -> dict:
    """name -> fn() returning the number of states it timed, for one version's modules (``paths``:
    16-D paths to certify with ``verify_path``, timed per path)."""
    from ompl import base as ob
    from verify_speed import surface_points  # benchmarks/verify_speed.py

    pl, probs = M["ompl_handnet.planning"], M["ompl_handnet.planning.problems"]
    hand = M["ompl_handnet"].Hand.load("allegro_left")
    model = M["ompl_handnet.learn.model"].DistanceModel.load("allegro_left")
    problem = probs.open_hand_to_fist()
    X4, r4 = problem.scene.points, problem.scene.radii
    sc48 = surface_points(problem.scene)
    X48, r48 = sc48.points, sc48.radii
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, (200, 1))
    near = np.clip(problem.start + t * (problem.goal - problem.start) + rng.normal(0, 0.1, (200, hand.dof)),
                   hand.lower, hand.upper)
    batch = near[:64].copy()
    space = pl.make_space(hand)
    si = ob.SpaceInformation(space.space)
    chk = pl.HandValidityChecker(si, model, problem.scene, problem.d_safe, space=space)
    si.setStateValidityChecker(chk)
    mv = pl.BatchMotionValidator(si, chk)
    si.setMotionValidator(mv)
    si.setup()
    U = hand.sample(500, np.random.default_rng(1))
    states = [si.allocState() for _ in U]
    for st, q in zip(states, U):
        space.write(st, q)
    A = hand.sample(100, np.random.default_rng(2))
    d = np.random.default_rng(3).normal(size=A.shape)
    B = np.clip(A + d / np.linalg.norm(d, axis=1, keepdims=True) * np.random.default_rng(4).uniform(0.1, 0.3, (100, 1)),
                hand.lower, hand.upper)
    a, b = si.allocState(), si.allocState()

    def motions():
        mv.states = 0
        for x, y in zip(A, B):
            space.write(a, x)
            space.write(b, y)
            mv.checkMotion(a, b)
        return mv.states

    def each(fn):
        def run():
            for q in near:
                fn(q)
            return len(near)
        return run

    def batched(fn):
        def run():
            fn(batch)
            return len(batch)
        return run

    glue = pl.HandValidityChecker(si, model, pl.Scene.glue_stick([0.0, -0.06, 0.165], [0, 0, 1]), 0.005, space=space)
    home = problem.start
    jitter = np.clip(home + np.random.default_rng(5).normal(0, 0.05, (200, hand.dof)), hand.lower, hand.upper)
    reactive = M["ompl_handnet.planning.ds"].reactive_velocity

    def glue_steps():  # benchmarks/reactive_speed.py's glue-stick control step
        for q in jitter:
            reactive(q[None], home, glue)
        return len(jitter)

    def valid_calls():
        for st in states:
            si.isValid(st)
        return len(states)

    out = {
        "one state, self only": each(lambda q: model.min_distance(q)),
        "one state, 4 spheres": each(lambda q: model.min_distance(q, X4, radii=r4)),
        "one state, 48 points": each(lambda q: model.min_distance(q, X48, radii=r48)),
        "one state, 48 points, gradient": each(lambda q: model.min_distance(q, X48, grad=True, radii=r48)),
        "batch 64, 48 points (per state)": batched(lambda Q: model.min_distance(Q, X48, radii=r48)),
        "batch 64, 48 points, gradient (per state)": batched(lambda Q: model.min_distance(Q, X48, grad=True, radii=r48)),
        "OMPL si.isValid, uniform, 4 spheres": valid_calls,
        "motion validator, 4 spheres (per state)": motions,
        "reactive control step, glue stick (100 spheres)": glue_steps,
    }
    if paths:
        gt = M["ompl_handnet"].GroundTruth(hand, workers=0, progress=False)
        verify = M["ompl_handnet.planning.verify"].verify_path

        def certify():  # the exact certificate of plan()'s paths (benchmarks/verify_speed.py), per path
            for P in paths:
                verify(P, gt, problem.scene, method="certify")
            return len(paths)

        out["verify_path certify, 4 spheres (per path)"] = certify
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="a checkout of the version to compare against")
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--paths", type=int, default=3, help="16d_static paths to certify (0: skip verify_path)")
    a = ap.parse_args()
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)  # plan()'s solves
    sys.path.insert(0, str(ROOT / "benchmarks"))
    versions = load_versions(a.base)
    use(versions["new"])
    paths = certify_paths(versions["new"], a.paths) if a.paths else []  # the same paths for both
    fns = {}
    for name, mods in versions.items():
        use(mods)
        fns[name] = calls(mods, paths)
        for fn in fns[name].values():  # warm: compile or load the kernels
            fn()
    times: dict = {}
    for _ in range(a.rounds):
        for name, mods in versions.items():
            use(mods)
            next(iter(fns[name].values()))()  # untimed: the first query after a swap pays ~0.1 s of imports
            for call, fn in fns[name].items():
                t0 = time.perf_counter()
                n = fn()
                times.setdefault(call, {}).setdefault(name, []).append((time.perf_counter() - t0) / n)
    print(f"# ab_calls: base {a.base} vs this tree, {a.rounds} alternated rounds in one process\n")
    print("| call | base (µs) | new (µs) | new / base (median of rounds) |")
    print("|---|---|---|---|")
    for call, t in times.items():
        ratio = np.median(np.array(t["new"]) / np.array(t["base"]))
        print(f"| {call} | {np.median(t['base']) * 1e6:.1f} | {np.median(t['new']) * 1e6:.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
