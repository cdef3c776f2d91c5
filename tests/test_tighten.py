"""Path tightening (planning.tighten): on an analytic distance, then through the paper planners."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ompl_handnet.planning.tighten import resample, tighten_path
from ompl_handnet.planning.verify import path_length


class Disc:
    """A 2-D checker with one disc obstacle: d(q) = |q - c| - r (exact), its gradient, and an edge check
    that samples every segment finely (``checker`` and ``edges_valid`` of :func:`tighten_path`)."""

    def __init__(self, c=(0.0, 0.0), r=0.3, d_safe=0.005):
        self.c, self.r, self.d_safe = np.asarray(c, float), r, d_safe
        self.space = SimpleNamespace(lower=np.full(2, -3.0), upper=np.full(2, 3.0))
        self.queried = 0

    def own_distances_and_gradients(self, Q):
        v = Q - self.c
        n = np.linalg.norm(v, axis=1)
        self.queried += len(Q)
        return n - self.r, v / n[:, None]

    def edges_valid(self, A, B):
        t = np.linspace(0.0, 1.0, 200)[None, :, None]
        S = A[:, None] + t * (B - A)[:, None]
        return (np.linalg.norm(S - self.c, axis=2) - self.r > self.d_safe).all(axis=1)


def detour() -> np.ndarray:
    """A valid path from (-1, 0) to (1, 0) far around the disc, over (0, 1)."""
    return np.array([[-1.0, 0.0], [-1.0, 1.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def test_resample_keeps_ends_and_spacing():
    P = detour()
    R = resample(P, 9)
    np.testing.assert_allclose(R[[0, -1]], P[[0, -1]])
    np.testing.assert_allclose(np.linalg.norm(np.diff(R, axis=0), axis=1), path_length(P) / 8)
    assert np.isclose(path_length(R), path_length(P))  # the resampled states lie on the polyline


def test_a_detour_is_pulled_onto_the_obstacle():
    """The tightened path is valid, keeps its ends and is within 1.5 % of the shortest path that keeps
    d_safe + margin: the two tangents and the arc of the inflated disc (4.0 rad -> ~2.5)."""
    chk = Disc()
    r = tighten_path(detour(), chk, chk.edges_valid)
    assert r.tightened and r.length_before == pytest.approx(4.0) and r.length_after == pytest.approx(path_length(r.path))
    np.testing.assert_allclose(r.path[[0, -1]], detour()[[0, -1]])
    assert chk.edges_valid(r.path[:-1], r.path[1:]).all()
    R = chk.r + chk.d_safe + 0.002
    geodesic = 2 * np.sqrt(1 - R**2) + R * (np.pi - 2 * np.arccos(R))
    assert r.length_after == pytest.approx(geodesic, rel=0.015)
    assert 0 < r.queries == chk.queried < 2_000


def test_an_invalid_result_or_a_stop_returns_the_original_path():
    chk = Disc()
    never = tighten_path(detour(), chk, lambda A, B: np.zeros(len(A), bool))
    assert not never.tightened and never.path is not None and np.array_equal(never.path, detour())
    assert never.length_after == never.length_before
    stopped = tighten_path(detour(), chk, chk.edges_valid, stop=lambda: True)
    assert not stopped.tightened and np.array_equal(stopped.path, detour()) and stopped.queries == 0


def test_a_straight_path_stays():
    """Nothing to shorten (the disc is out of the way): the path comes back as it was."""
    chk = Disc(c=(0.0, 2.0))
    P = np.array([[-1.0, 0.0], [1.0, 0.0]])
    r = tighten_path(P, chk, chk.edges_valid)
    assert not r.tightened and np.array_equal(r.path, P)


@pytest.fixture(scope="module")
def model():
    from ompl_handnet.learn.model import DistanceModel

    return DistanceModel.load("allegro_left")


def test_paper_planners_tighten_their_paths(model, gt):
    """DSRRTstar and DynamicPRMstar publish their tightened path by default (same seed: no longer than
    with tighten=false, the same ends, certified on the exact geometry); the counters say so."""
    from ompl_handnet import plan
    from ompl_handnet.planning.problems import open_hand_to_fist
    from ompl_handnet.planning.verify import verify_path

    problem = open_hand_to_fist()
    for planner in ("DSRRTstar", "DynamicPRMstar"):
        kw = dict(planner=planner, time_limit=20.0, seed=0, model=model)
        loose = plan(problem.start, problem.goal, problem.scene, tighten=False, **kw)
        tight = plan(problem.start, problem.goal, problem.scene, **kw)
        assert loose.exact_valid and tight.exact_valid, planner
        assert "tightened" not in loose.counters and tight.counters["tightened"] and tight.counters["tighten_time_s"] > 0
        assert tight.length < loose.length and tight.counters["length_untightened"] == pytest.approx(loose.length)
        np.testing.assert_allclose(tight.path[[0, -1]], loose.path[[0, -1]])
        assert verify_path(tight.path, gt, problem.scene).certified


def test_bad_paths_and_parameters_are_refused():
    """tighten_path names a path of the wrong shape or with NaN; the planners' tighten and
    reverse_check take true or false only, and a misspelt name is refused."""
    from ompl_handnet.planning.planners import PYTHON_PLANNERS

    chk = Disc()
    P = detour()
    with pytest.raises(ValueError, match=r"path must have shape \(2,\) or \(B, 2\)"):
        tighten_path(P[:, :1], chk)
    bad = P.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="path contains NaN or inf"):
        tighten_path(bad, chk)
    for name in ("DSRRTstar", "DynamicPRMstar"):
        S = PYTHON_PLANNERS[name].Settings
        for v in (float("nan"), "yes", 1):
            with pytest.raises(ValueError, match="tighten' must be true or false"):
                S.from_params({"tighten": v}, name)
        with pytest.raises(ValueError, match="has no parameters"):
            S.from_params({"tighen": False}, name)
    S = PYTHON_PLANNERS["DSRRTstar"].Settings
    with pytest.raises(ValueError, match="reverse_check' must be true or false"):
        S.from_params({"reverse_check": float("nan")}, "DSRRTstar")
    with pytest.raises(ValueError, match="has no parameters"):
        S.from_params({"reverse_chek": True}, "DSRRTstar")
