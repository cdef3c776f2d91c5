"""Planner settings declared once (frozen dataclasses), and the tree and roadmap containers."""
import dataclasses

import numpy as np
import pytest

import ompl_handnet.planning as planning
from ompl_handnet.cli import main
from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.planners import PYTHON_PLANNERS, is_online
from ompl_handnet.planning.planners.roadmap import Roadmap
from ompl_handnet.planning.planners.tree import Tree
from ompl_handnet.planning.problems import middle_finger_2d


@pytest.mark.parametrize("name", list(PYTHON_PLANNERS))
def test_each_parameter_is_declared_once_with_a_doc_and_checked(name):
    S = PYTHON_PLANNERS[name].Settings
    s = S()
    assert dataclasses.is_dataclass(s) and S.from_params({}) == s
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 3
    for k, default, rng, doc in S.describe():
        assert doc and getattr(s, k) == default
    with pytest.raises(ValueError, match=f"{name} has no parameters"):
        S.from_params({"nodes": 3}, name)
    with pytest.raises(ValueError, match=f"{name} parameter 'seed' must be >= 0"):
        S.from_params({"seed": -1}, name)
    assert s.replace(seed=4).seed == 4 and s.seed is None


# the parameters both paper planners have (OnlineSettings, and each its own escape_edges)
_BOTH_PAPER_PLANNERS_BAD = (
    ({"online_speed": float("nan")}, "online_speed' must be finite"),
    ({"online_speed": [6.0]}, "online_speed' must be a number"),
    ({"online_speed": 0.0}, "online_speed' must be > 0"),
    ({"online_sped": 6.0}, "has no parameters"),
    ({"escape_edges": float("nan")}, "escape_edges' must be"),
    ({"escape_edges": [4]}, "escape_edges' must be"),
    ({"escape_edges": 2.5}, "escape_edges' must be an integer"),
    ({"escape_edges": -1}, "escape_edges' must be >= 0"),
    ({"escape_edge": 4}, "has no parameters"),
)


def test_ranges_are_checked():
    S = PYTHON_PLANNERS["DSRRTstar"].Settings
    for bad, match in (({"goal_bias": 1.5}, "goal_bias' must be <= 1"), ({"dq_u": 0.0}, "dq_u' must be > 0"),
                       ({"i_max": 0}, "i_max' must be >= 1"), ({"safety_filter": 1}, "true or false"),
                       ({"ds_margin": float("nan")}, "ds_margin' must be finite"),
                       ({"ds_nodes": 2.5}, "ds_nodes' must be an integer"), ({"ds_stall": -1}, "ds_stall' must be >= 0"),
                       ({"ds_node": 16}, "has no parameters"),
                       ({"wait_time": float("nan")}, "wait_time' must be finite"),
                       ({"wait_time": [0.1, 0.2]}, "wait_time' must be a number"),
                       ({"wait_tme": 0.1}, "has no parameters"), ({"eager_rows": -1}, "eager_rows' must be >= 0"),
                       ({"approach": -0.1}, "approach' must be >= 0"), ({"approach": float("inf")}, "approach' must be finite"),
                       ({"approach": float("nan")}, "approach' must be finite"),
                       ({"approach": [0.1, 0.2]}, "approach' must be a number"), ({"aproach": 0.5}, "has no parameters"),
                       ({"bidirectional_dim": -1}, "bidirectional_dim' must be >= 0"),
                       ({"bidirectional_dim": 2.5}, "bidirectional_dim' must be an integer"),
                       ({"bidirectional_dim": float("nan")}, "bidirectional_dim' must be"),
                       ({"bidirectional_dims": 8}, "has no parameters"),
                       ({"connect_edges": 0}, "connect_edges' must be >= 1"),
                       ({"reattach_radius": float("nan")}, "reattach_radius' must be finite"),
                       ({"reattach_radius": [1.0]}, "reattach_radius' must be a number"),
                       ({"reattach_radius": 0.0}, "reattach_radius' must be > 0"),
                       ({"reatach_radius": 1.0}, "has no parameters"),
                       ({"lazy_points": float("nan")}, "lazy_points' must be"),
                       ({"lazy_points": 1.5}, "lazy_points' must be an integer"),
                       ({"lazy_points": -1}, "lazy_points' must be >= 0"),
                       ({"lazy_point": 1}, "has no parameters"),
                       ({"shortcut_time": float("nan")}, "shortcut_time' must be finite"),
                       ({"shortcut_time": [0.004]}, "shortcut_time' must be a number"),
                       ({"shortcut_time": -0.001}, "shortcut_time' must be >= 0"),
                       ({"shortcut_tme": 0.004}, "has no parameters"), *_BOTH_PAPER_PLANNERS_BAD):
        with pytest.raises(ValueError, match=match):
            S.from_params(bad, "DSRRTstar")
    assert S.from_params({"dq_u": 1, "batch": 16.0}).dq_u == 1.0  # int for a float, integral float for an int
    P = PYTHON_PLANNERS["DynamicPRMstar"].Settings
    for bad, match in (({"online_samples": float("nan")}, "online_samples' must be"),
                       ({"online_samples": [200]}, "online_samples' must be"),
                       ({"online_samples": -1}, "online_samples' must be >= 0"),
                       ({"online_sample": 200}, "has no parameters"), ({"n_samples": 0}, "n_samples' must be >= 1"),
                       *_BOTH_PAPER_PLANNERS_BAD,
                       ({"plan_hysteresis": float("nan")}, "plan_hysteresis' must be finite"),
                       ({"plan_hysteresis": [0.25]}, "plan_hysteresis' must be a number"),
                       ({"plan_hysteresis": -0.1}, "plan_hysteresis' must be >= 0"),
                       ({"plan_hysteris": 0.25}, "has no parameters")):
        with pytest.raises(ValueError, match=match):
            P.from_params(bad, "DynamicPRMstar")


def test_parameters_read_and_write_as_attributes(hand):
    problem = middle_finger_2d()
    ss, space, chk = planning.make_setup(hand, problem.start, problem.goal, problem.scene, problem.d_safe,
                                         problem.joints, DistanceModel.load("allegro_left"), 0.03)
    p = planning.make_planner("DSRRTstar", ss.getSpaceInformation(), dq_u=0.4)
    assert p.dq_u == 0.4 == p.settings.dq_u
    p.replan_time = 1  # checked into the settings
    assert p.settings.replan_time == 1.0 and isinstance(p.settings.replan_time, float)
    with pytest.raises(ValueError, match="DSRRTstar parameter 'goal_bias'"):
        p.goal_bias = 2.0
    with pytest.raises(AttributeError):
        p.no_such_parameter
    # P-RRT* extends by a fixed step: it has no variable-step parameters to be silently overwritten
    with pytest.raises(ValueError, match="PRRTstar has no parameters \\['dq_l'\\]"):
        planning.make_planner("PRRTstar", ss.getSpaceInformation(), dq_l=0.2)


def test_the_online_protocol_by_class():
    assert is_online("DSRRTstar") and is_online("DynamicPRMstar")
    assert not any(is_online(n) for n in ("VariableStepRRTstar", "PRRTstar", "ILQR", "RRTConnect"))


def test_planners_command_lists_the_parameters(capsys):
    assert main(["planners", "DynamicPRMstar"]) == 0
    out = capsys.readouterr().out
    assert "online: update, step" in out and "coarse_points" in out and "(0, 1]" in out
    assert main(["planners", "NoSuch"]) == 2


def test_hang_adopts_a_detached_subtree_through_any_of_its_nodes():
    """Tree.hang: the detached subtree 3-4-5 hangs from node 2 by its node 5; the edges on 5's path to
    the subtree's old root reverse and keep their clearances; a connected node cannot be hung."""
    t = Tree(1)
    t.reset(np.zeros(1), 0.01, np.zeros(1))
    t.add(np.array([[1.0], [2.0], [5.0], [4.0], [3.0]]), np.array([0, 1, -1, 3, 4]), np.zeros(5),
          np.full(5, 0.02), np.zeros((5, 1)), np.array([0.011, 0.012, np.inf, 0.034, 0.045]))
    t.hang(5, 2, 0.025)
    t.recompute_costs()
    assert list(t.parent) == [-1, 0, 1, 4, 5, 2] and t.path_indices(3) == [0, 1, 2, 5, 4, 3]
    np.testing.assert_allclose(t.edge_d[[3, 4, 5]], [0.034, 0.045, 0.025])  # edge 3-4, 4-5, 5-2
    np.testing.assert_allclose(t.cost, [0, 1, 2, 5, 4, 3])
    with pytest.raises(ValueError, match="connected to the root"):
        t.hang(4, 1, 0.02)


def test_tree_grows_by_doubling_and_keeps_its_structure():
    t = Tree(2, capacity=2)
    t.reset(np.zeros(2), 0.01, np.ones(2))
    idx = t.add(np.array([[1.0, 0.0], [1.0, 1.0], [2.0, 1.0]]), np.array([0, 1, 2]), np.array([1.0, 2.0, 3.0]),
                np.full(3, 0.02), np.zeros((3, 2)), np.full(3, 0.01))
    assert list(idx) == [1, 2, 3] and len(t) == 4 and t.q.shape == (4, 2)
    assert t.path_indices(3) == [0, 1, 2, 3] and t.is_ancestor(1, 3) and not t.is_ancestor(3, 1)
    t.cost[1:] += 5.0  # views write through
    t.recompute_costs()
    np.testing.assert_allclose(t.cost, [0, 1, 2, 3])
    t.propagate(2, 0.5)
    np.testing.assert_allclose(t.cost, [0, 1, 2.5, 3.5])
    t.reroot(1)
    assert t.root == 1 and t.parent[0] == 1 and t.parent[1] == -1
    np.testing.assert_allclose(t.cost, [1, 0, 1, 2])
    t.cut(np.array([2]))
    t.recompute_costs()
    assert np.isinf(t.cost[[2, 3]]).all() and t.edge_d[2] == np.inf


def test_roadmap_edges_keep_what_was_learned():
    r = Roadmap(2, capacity=1)
    r.add_nodes(np.eye(2)[[0, 1, 0]] * [1, 2], np.array([0.01, 0.02, 0.03]))
    assert len(r) == 3
    r.set_edges(np.array([0, 1]), np.array([1, 2]))
    r.edge_d[:] = [0.004, 0.02]
    r.coarse[1] = True
    r.set_edges(np.array([1, 2, 0]), np.array([0, 1, 2]))  # (1, 0) is (0, 1): kept; (0, 2) new
    i, j = r.ends
    assert list(zip(i, j)) == [(0, 1), (0, 2), (1, 2)]
    np.testing.assert_array_equal(r.edge_d[[0, 2]], [0.004, 0.02])
    assert np.isnan(r.edge_d[1]) and list(r.coarse) == [False, False, True]
    r.drop_edges_of(np.array([2]))
    assert list(r.keys) == [1]  # only (0, 1)
