"""The one-command demo: plan open hand -> fist with DSRRTstar, verify, execute in MuJoCo, draw it.

``ompl-handnet demo [--out DIR]`` (and ``make demo``) call :func:`run_demo`.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

__all__ = ["run_demo"]


def run_demo(out: str | os.PathLike = "demo_out", seed: int = 1, time_limit: float = 30.0, hand_name: str = "allegro_left",
             view: str = "oblique", frames: int = 6, gif_frames: int = 40, quiet: bool = False) -> dict:
    """Plan the 16-D open hand -> fist problem (four obstacle spheres, self-collision) with DSRRTstar on
    the shipped model, verify the path on the exact geometry, execute it in MuJoCo at 200 Hz, and write
    ``demo.png`` (a strip of frames), ``demo.gif`` and ``demo.json`` (the summary) to ``out``.
    ``hand_name``: ``allegro_left`` (the scene's hand) or a hand that mirrors it (``allegro_right``: the
    scene mirrored, :func:`~ompl_handnet.mirror.problem_for`). Returns the summary."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import imageio.v2 as imageio

    from ..hand import Hand
    from ..mirror import problem_for
    from ..planning import plan
    from ..planning.problems import open_hand_to_fist
    from .render import frame_strip, render
    from .simulate import HandSim, exact_min_distances

    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    hand = Hand.load(hand_name)
    problem = problem_for(open_hand_to_fist(), hand)
    t0 = time.perf_counter()
    r = plan(problem.start, problem.goal, problem.scene, planner="DSRRTstar", time_limit=time_limit,
             d_safe=problem.d_safe, seed=seed, hand=hand)
    say(f"planned with {r.planner} in {r.time:.2f} s: {r.status}; {len(r.path)} waypoints, {r.length:.2f} rad; "
        f"verified collision-free on the exact geometry: {r.exact_valid} (min {1e3 * r.min_exact_distance:.2f} mm)")
    if not r.solved:
        raise RuntimeError(f"DSRRTstar found no path in {time_limit} s (status {r.status})")
    sim = HandSim(hand, problem.scene)
    res = sim.execute(r.path, speed=1.0)
    d_obj, d_self = exact_min_distances(hand, res.q, problem.scene, every=5)
    res.min_distance, res.min_self_distance = d_obj, d_self
    summary = {"problem": problem.name, "hand": hand.name, "planner": r.planner, "plan_time_s": r.time, "path_length_rad": r.length,
               "waypoints": int(len(r.path)), "exact_valid": bool(r.exact_valid),
               "plan_min_exact_distance_mm": 1e3 * r.min_exact_distance,
               "tracking_error_final_rad": float(np.abs(res.q[-1] - problem.goal).max()),
               "simulation": res.summary(sim.rate)}
    say(f"executed in MuJoCo: {summary['simulation']['steps']} control steps at {sim.rate:.0f} Hz, "
        f"min exact distance to the obstacles {1e3 * d_obj:.2f} mm, between fingers {1e3 * d_self:.2f} mm, "
        f"{summary['simulation']['steps_with_object_contact']} steps with hand-object contact, "
        f"{summary['simulation']['steps_with_self_contact']} with self-contact")
    pick = np.linspace(0, len(res.q) - 1, frames).round().astype(int)
    imgs = render(hand, res.q[pick], view=view, width=320, height=320, model=sim.model)
    strip = frame_strip(imgs, [f"t = {res.t[k]:.2f} s" for k in pick])
    imageio.imwrite(out / "demo.png", strip)
    gpick = np.linspace(0, len(res.q) - 1, gif_frames).round().astype(int)
    gif = render(hand, res.q[gpick], view=view, width=320, height=320, model=sim.model)
    imageio.mimsave(out / "demo.gif", list(gif), duration=0.08, loop=0)
    summary["wall_time_s"] = time.perf_counter() - t0
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    say(f"wrote {out / 'demo.png'}, {out / 'demo.gif'}, {out / 'demo.json'} ({summary['wall_time_s']:.1f} s in all)")
    return summary
