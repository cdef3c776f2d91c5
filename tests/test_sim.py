"""MuJoCo scenarios in a short form, through the command line: no hand-object contact and no
self-collision (sliding: contact only at the sliding fingertip, penetration below 1 mm)."""
import json
import subprocess
import sys

import numpy as np
import pytest


def sim(tmp_path, name, steps):
    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "sim", name, "--steps", str(steps), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / f"{name}.png").exists() and (tmp_path / f"{name}.gif").exists()
    return json.loads((tmp_path / f"{name}.json").read_text())


@pytest.mark.parametrize("name,steps", [("reactive", 260), ("regrasp", 200), ("rope", 30)])
def test_scenario_short_form(tmp_path, name, steps):
    s = sim(tmp_path, name, steps)
    assert s["steps"] == steps
    assert s["steps_with_object_contact"] == 0 and s["steps_with_self_contact"] == 0
    assert s["min_distance_mm"] > 0 and s["min_self_distance_mm"] > 0  # exact (coal) over the run
    assert s["controller_ms_median"] < 1000


def test_sliding_short_form(tmp_path):
    s = sim(tmp_path, "sliding", 200)
    assert set(s["objects"]) == {"banana", "fork", "bottle"}
    for obj, r in s["objects"].items():
        assert r["steps_with_self_contact"] == 0, obj
        assert set(r["contact_bodies"]) <= {"link_3.0_tip"}, (obj, r["contact_bodies"])
        assert r["max_penetration_mm"] < 1.0 and r["steps_with_object_contact"] > 0, (obj, r)
        assert r["learned_max_abs_distance_on_path_mm"] < 1.0


def test_reactive_velocity_pushes_away(hand):
    """Close to the obstacle the controller moves along +∂d/∂q (the distance grows)."""
    from ompl import base as ob

    from ompl_handnet.learn.model import DistanceModel
    from ompl_handnet.planning import HandValidityChecker, Scene, make_space
    from ompl_handnet.planning.ds import reactive_velocity

    space = make_space(hand)
    q = np.array([0.0] * 12 + [0.5, 0.0, 0.0, 0.0])
    chk = HandValidityChecker(ob.SpaceInformation(space.space), DistanceModel.load("allegro_left"), Scene.glue_stick([0.0, -0.06, 0.165], [0, 0, 1]),
                              0.005, space=space)
    d0 = chk.distances(q[None])[0]
    assert d0 < 0.015
    v = reactive_velocity(q[None], q, chk)[0]
    assert np.linalg.norm(v) > 0
    assert chk.distances((q + 0.005 * v)[None])[0] > d0
