"""Render docs/images/planner_2d.png: the paper's 2-D figure — distance isolines, DS streamlines,
the DSRRTstar tree and path on the middle finger's joint_5.0 / joint_6.0 problem.

    python docs/scripts/planner_figure.py
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ompl import geometric as og

from ompl_handnet import Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning import BatchMotionValidator, HandValidityChecker, make_space
from ompl_handnet.planning.ds import ds_velocity
from ompl_handnet.planning.problems import middle_finger_2d


def main() -> None:
    hand, model, P = Hand.load("allegro_left"), DistanceModel.load("allegro_left"), middle_finger_2d()
    space = make_space(hand, joints=P.joints, fixed=P.start, resolution=0.03)
    ss = og.SimpleSetup(space.space)
    si = ss.getSpaceInformation()
    chk = HandValidityChecker(si, model, P.scene, P.d_safe, space=space)
    ss.setStateValidityChecker(chk)
    si.setMotionValidator(BatchMotionValidator(si, chk))
    s0, s1 = space.from_full(P.start), space.from_full(P.goal)
    ss.setStartAndGoalStates(space.new_state(si, s0), space.new_state(si, s1), 1e-3)
    planner = og.DSRRTstar(si, seed=0)
    ss.setPlanner(planner)
    status = ss.solve(10.0)
    print(status.asString(), planner.counters)
    path = og.PathGeometric(ss.getSolutionPath())
    W = np.array([space.read(path.getState(i)) for i in range(path.getStateCount())])

    n = 120
    a = np.linspace(space.lower[0], space.upper[0], n)
    b = np.linspace(space.lower[1], space.upper[1], n)
    A, B = np.meshgrid(a, b)
    S = np.c_[A.ravel(), B.ravel()]
    D = chk.distances(S).reshape(n, n) * 1e3
    m = 25
    a2, b2 = np.linspace(a[0], a[-1], m), np.linspace(b[0], b[-1], m)
    A2, B2 = np.meshgrid(a2, b2)
    V = ds_velocity(np.c_[A2.ravel(), B2.ravel()], s1, chk, A=10.0, max_speed=4.0)

    fig, ax = plt.subplots(figsize=(7.5, 6))
    cs = ax.contourf(A, B, D, levels=30, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="learned d_min (mm)")
    ax.contour(A, B, D, levels=[P.d_safe * 1e3], colors="k", linewidths=2)
    ax.streamplot(a2, b2, V[:, 0].reshape(m, m), V[:, 1].reshape(m, m), color="w", density=1.0, linewidth=0.6)
    nodes, parent = planner.tree.q, planner.tree.parent
    for i in range(1, len(nodes)):
        ax.plot(*nodes[[parent[i], i]].T, color="0.15", lw=0.6)
    ax.plot(W[:, 0], W[:, 1], "r-", lw=2.5, label=f"DSRRTstar path ({len(nodes)} tree nodes)")
    ax.plot(*s0, "r^", ms=12, label="start")
    ax.plot(*s1, "y*", ms=16, label="goal")
    ax.set_xlabel("joint_5.0 (rad)")
    ax.set_ylabel("joint_6.0 (rad)")
    ax.set_title("middle finger, one 8 mm sphere in the way: isolines, DS streamlines,\n"
                 f"tree and path (black: d_min = d_safe = {P.d_safe * 1e3:.0f} mm)", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    out = Path(__file__).resolve().parents[1] / "images" / "planner_2d.png"
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
