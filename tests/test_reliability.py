"""Misuse of the public API: every planner agrees on an invalid start or goal, states never come from
another space, bad weights files and parameters are refused with the input named."""
import json

import numpy as np
import pytest
from ompl import base as ob

import ompl_handnet.planning as planning
from ompl_handnet import plan
from ompl_handnet.learn.model import DistanceModel, shipped_weights
from ompl_handnet.planning import BatchMotionValidator, HandValidityChecker, make_space, verify_path
from ompl_handnet.planning.problems import middle_finger_2d, open_hand_to_fist

ALL = planning.planner_names()


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


_REFUSE = """
import json, sys
import numpy as np
from ompl import util as ou
import ompl_handnet.planning as planning
from ompl_handnet import Hand
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.problems import middle_finger_2d, open_hand_to_fist
ou.setLogLevel(ou.LogLevel.LOG_NONE)
hand, model = Hand.load(), DistanceModel.load()
p = {"2d": middle_finger_2d, "16d": open_hand_to_fist}[sys.argv[1]]()
which = sys.argv[2]
q = (p.goal if which == "goal" else p.start).copy()
j = int(p.joints[0]) if p.joints is not None else 5
q[j] = hand.upper[j] + 0.3
start, goal = (p.start, q) if which == "goal" else (q, p.goal)
out = {}
for name in planning.planner_names():  # make_setup takes any finite start and goal: the planner must refuse them
    ss, space, _ = planning.make_setup(hand, start, goal, p.scene, p.d_safe, p.joints, model, 0.03)
    si = ss.getSpaceInformation()
    ss.setPlanner(planning.make_planner(name, si, **({"seed": 1} if name in planning.planners.PYTHON_PLANNERS else {})))
    status = ss.solve(0.3)
    out[name] = [status.asString(), bool(ss.haveExactSolutionPath())]
print(json.dumps(out))
"""


@pytest.mark.parametrize("which", ["goal", "start"])
@pytest.mark.parametrize("problem", ["2d", "16d"])
def test_every_planner_refuses_a_start_or_goal_outside_the_limits(problem, which):
    """In a fresh process (OMPL objects of other tests cannot interfere): every planner refuses."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _REFUSE, problem, which], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(out) == set(ALL)
    for name, (status, exact) in out.items():
        assert not exact, name
        if name != "RRTstar":  # OMPL's RRTstar reports an approximate solution instead
            assert status == f"Invalid {which}", (name, status)
    p = middle_finger_2d() if problem == "2d" else open_hand_to_fist()
    q = (p.goal if which == "goal" else p.start).copy()
    j = int(p.joints[0]) if p.joints is not None else 5
    q[j] = p.start[j] * 0 + 10.0
    start, goal = (p.start, q) if which == "goal" else (q, p.goal)
    with pytest.raises(ValueError, match=f"{which} is outside the joint limits"):
        plan(start, goal, p.scene, planner="DSRRTstar", time_limit=0.3, joints=p.joints, d_safe=p.d_safe)


def test_verified_means_inside_the_limits(hand, gt):
    q = np.clip(np.zeros(16), hand.lower, hand.upper)
    q2 = q.copy()
    q2[5] = hand.upper[5] + 0.2
    check = verify_path(np.stack([q, q2]), gt)
    assert check.collision_free and not check.within_limits and not check.valid and not check


def test_states_and_validators_of_another_space(hand, model):
    s16, s2 = make_space(hand), make_space(hand, joints=[5, 6])
    si16, si2 = ob.SpaceInformation(s16.space), ob.SpaceInformation(s2.space)
    chk = HandValidityChecker(si16, model, space=s16)
    with pytest.raises(ValueError, match="another state space"):
        BatchMotionValidator(si2, chk)
    with pytest.raises(ValueError, match="another state space"):
        HandValidityChecker(si2, model, space=s16)
    with pytest.raises(ValueError, match="another state space"):
        s16.read(si2.allocState(), si2)
    st = si16.allocState()
    s16.write(st, np.clip(np.zeros(16), hand.lower, hand.upper))
    np.testing.assert_array_equal(s16.read(st, si16), np.clip(np.zeros(16), hand.lower, hand.upper))


@pytest.mark.parametrize("value, match", [(-0.001, ">= 0"), (float("nan"), "finite"), ("x", "number")])
def test_bad_margins(hand, model, value, match):
    s = make_space(hand)
    with pytest.raises(ValueError, match=match):
        HandValidityChecker(ob.SpaceInformation(s.space), model, d_safe=value, space=s)


@pytest.mark.parametrize("kwargs, match", [
    (dict(time_limit=float("nan")), "time_limit"), (dict(time_limit=0), "time_limit"), (dict(seed=-1), "seed"),
    (dict(d_safe=-0.01), "d_safe"), (dict(resolution=0), "resolution"), (dict(joints=["nope"]), "unknown joint 'nope'"),
    (dict(joints=[5.7]), "integer"), (dict(dq_u="abc"), "dq_u"), (dict(i_max=-3), "i_max"), (dict(nope=1), "nope"),
    (dict(seed=1.5), "seed"), (dict(simplify=0), "simplify must be > 0"), (dict(simplify="yes"), "simplify"),
    (dict(simplify=float("nan")), "simplify must be finite"), (dict(simplify=[1.0, 2.0]), "simplify must be a number"),
])
def test_plan_refuses_bad_arguments(kwargs, match):
    p = open_hand_to_fist()
    with pytest.raises(ValueError, match=match):
        plan(p.start, p.goal, p.scene, planner="DSRRTstar", **kwargs)


def test_single_joint_name_is_one_joint(hand):
    assert make_space(hand, joints="joint_5.0").joints.tolist() == [5]


def _rewrite(src, dst, tensors=None, meta=None):
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(src), framework="pt") as f:
        header = f.metadata()
        t = {k: f.get_tensor(k) for k in f.keys()}
    if tensors:
        tensors(t)
    m = header["ompl_handnet"] if meta is None else meta(json.loads(header["ompl_handnet"]))
    save_file(t, str(dst), metadata={"ompl_handnet": m})
    return dst


def test_bad_weights_files_name_the_file(tmp_path):
    src = shipped_weights("allegro_left")

    def nan(t):
        k = next(iter(t))
        t[k] = t[k].clone()
        t[k].view(-1)[0] = float("nan")

    cases = {
        "nan": (dict(tensors=nan), "NaN"),
        "nohand": (dict(meta=lambda m: json.dumps({k: v for k, v in m.items() if k != "hand"})), "lacks"),
        "json": (dict(meta=lambda m: "{not json"), "not valid JSON"),
        "missing": (dict(tensors=lambda t: t.pop(next(k for k in t if k.startswith("self.")))), "does not match"),
        "arch": (dict(meta=lambda m: json.dumps({**m, "nets": {"self": {"d_in": 16}}})), "nets"),
    }
    for name, (kw, match) in cases.items():
        f = _rewrite(src, tmp_path / f"{name}.safetensors", **kw)
        with pytest.raises(ValueError, match=match) as e:
            DistanceModel.load(f)
        assert str(f) in str(e.value), name
    (tmp_path / "junk.safetensors").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ValueError, match="junk.safetensors"):
        DistanceModel.load(tmp_path / "junk.safetensors")


def test_planner_parameters_are_checked(hand, model):
    p = open_hand_to_fist()
    ss, _, _ = planning.make_setup(hand, p.start, p.goal, p.scene, p.d_safe, None, model, 0.03)
    si = ss.getSpaceInformation()
    for bad, match in ((dict(dq_u="abc"), "dq_u"), (dict(batch=2.5), "batch"), (dict(seed=-2), "seed"),
                       (dict(alpha2=float("inf")), "alpha2"), (dict(i_max=True), "i_max")):
        with pytest.raises(ValueError, match=match):
            planning.make_planner("DSRRTstar", si, **bad)
    planner = planning.make_planner("DSRRTstar", si, batch=16.0, dq_u=1)  # integral float for an int, int for a float
    assert planner.batch == 16 and isinstance(planner.batch, int) and planner.dq_u == 1.0
