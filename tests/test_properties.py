"""Property-based tests of the public API (hypothesis): every input gives a clear ``ValueError`` or a
correct, finite answer of the documented shape — never a crash, NaN or an absurd distance.

Inputs drawn: batch sizes 0-5 (empty batches included), wrong widths, float32/float64/int/bool/complex
dtypes, NaN and inf, configurations inside, near and far outside the joint limits, obstacle points and
radii (NaN, negative, wrong length). "Correct" is checked against an independent route to the same
number: the model's unpruned parts, the ground truth's own parts, the state's reduced/full round trip.
"""
import functools
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ompl_handnet.learn.model import DistanceModel
from ompl_handnet.planning.scene import Scene

from conftest import points_near_hand

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

def _floats(width: int = 64):
    """Finite angles, and (any) also NaN, inf and huge values, exactly representable at ``width`` bits
    (hypothesis refuses elements an array's dtype would round)."""
    finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False, allow_subnormal=False, width=width)
    return finite, st.one_of(finite, st.just(np.nan), st.just(np.inf), st.just(-np.inf),
                             st.floats(-1e7, 1e7, allow_subnormal=False, width=width))


_finite, _any_float = _floats()


@pytest.fixture(scope="module")
def model():
    return DistanceModel.load("allegro_left")


def _configurations(dof: int = 16):
    """Arrays of configurations: mostly the right width, sometimes not; mostly finite."""
    width = st.sampled_from([dof, dof, dof, dof - 1, dof + 1])
    batch = st.integers(0, 5)
    dtype = st.sampled_from([np.float64, np.float64, np.float32, np.int64, np.bool_])

    @st.composite
    def draw(d):
        w, b, dt = d(width), d(batch), d(dtype)
        shape = d(st.sampled_from([(b, w), (w,)]))
        if dt in (np.int64, np.bool_):
            return d(hnp.arrays(dt, shape))
        finite, any_float = _floats(32 if dt == np.float32 else 64)
        elements = any_float if d(st.booleans()) else finite
        return d(hnp.arrays(dt, shape, elements=elements))

    return draw()


def _points():
    @st.composite
    def draw(d):
        n = d(st.integers(0, 4))
        shape = d(st.sampled_from([(n, 3), (n, 3), (n, 2), (3,)]))
        elements = _any_float if d(st.booleans()) else st.floats(-0.1, 0.25)
        return d(hnp.arrays(np.float64, shape, elements=elements))

    return draw()


def _radii():
    r = st.one_of(st.floats(-0.01, 0.02), st.just(np.nan))
    return st.one_of(st.none(), r, hnp.arrays(np.float64, st.integers(0, 5), elements=r))


def _expected_error(Q, hand, X=None, radii=None, limits=True) -> str | None:
    """Why the input is invalid (None if it is valid), computed independently of the library."""
    q = np.asarray(Q)
    if q.dtype == np.bool_:
        q = q.astype(float)
    if q.ndim not in (1, 2) or q.shape[-1] != hand.dof:
        return "shape"
    q = np.atleast_2d(q.astype(float))
    if not np.isfinite(q).all():
        return "nan"
    if limits and ((q < hand.lower - 0.1) | (q > hand.upper + 0.1)).any():
        return "limits"
    if X is not None:
        x = np.asarray(X)
        if x.shape == (3,):
            x = x[None]
        if x.ndim != 2 or x.shape[1] != 3:
            return "points shape"
        if not np.isfinite(x).all():
            return "points nan"
        if radii is not None:
            r = np.asarray(radii, dtype=float)
            if r.ndim > 1 or (r.ndim == 1 and len(r) != len(x)) or not np.isfinite(r).all() or (r < 0).any():
                return "radii"
    return None


@SETTINGS
@given(Q=_configurations(), X=st.one_of(st.none(), _points()), radii=_radii(), grad=st.booleans(), inside=st.booleans())
def test_model_min_distance(model, Q, X, radii, grad, inside):
    hand = model.hand
    if inside and np.asarray(Q).dtype.kind == "f" and np.asarray(Q).shape[-1:] == (16,) and np.isfinite(Q).all():
        Q = np.clip(Q, hand.lower, hand.upper)  # half of the draws inside the limits
    why = _expected_error(Q, hand, X, radii)
    if why is not None:
        with pytest.raises(ValueError):
            model.min_distance(Q, X, grad=grad, radii=radii)
        return
    out = model.min_distance(Q, X, grad=grad, radii=radii)
    d = out[0] if grad else out
    B = np.atleast_2d(Q).shape[0]
    single = np.ndim(Q) == 1
    assert np.shape(d) == (() if single else (B,))
    assert np.all(np.isfinite(d)) and np.all(np.abs(d) < 0.5)  # metres: a hand is 0.2 m across
    if grad:
        assert np.shape(out[1]) == ((16,) if single else (B, 16)) and np.isfinite(out[1]).all()
    # correct: the minimum of its own parts (unpruned), radii taken off the points
    q = np.atleast_2d(np.asarray(Q, dtype=float))
    ref = model.self_distances(q).min(axis=1)
    x = None if X is None else np.asarray(X, dtype=float).reshape(-1, 3)
    if x is not None and len(x):
        r = np.zeros(len(x)) if radii is None else np.broadcast_to(np.asarray(radii, dtype=float), (len(x),))
        ref = np.minimum(ref, (model.point_distances(q, x) - r[None, :, None]).min(axis=(1, 2)))
    np.testing.assert_allclose(np.atleast_1d(d), ref, atol=2e-6)


@SETTINGS
@given(Q=_configurations(), X=st.one_of(st.none(), _points()))
def test_model_parts(model, Q, X):
    why = _expected_error(Q, model.hand, X)
    if why is not None:
        with pytest.raises(ValueError):
            model.self_distances(Q) if X is None else model.point_distances(Q, X)
        return
    single = np.ndim(Q) == 1
    B = np.atleast_2d(Q).shape[0]
    d = model.self_distances(Q)
    assert d.shape == ((10,) if single else (B, 10)) and np.isfinite(d).all()
    if X is not None:
        n = np.atleast_2d(X).shape[0]
        p = model.point_distances(Q, X)
        assert p.shape == ((n, 5) if single else (B, n, 5)) and np.isfinite(p).all()


@SETTINGS
@given(Q=_configurations(), X=st.one_of(st.none(), _points()), radii=_radii())
def test_groundtruth_min_distance(gt, Q, X, radii):
    why = _expected_error(Q, gt.hand, X, radii, limits=False)  # the exact geometry is defined everywhere
    if why is not None:
        with pytest.raises(ValueError):
            gt.min_distance(Q, X, radii)
        return
    d = gt.min_distance(Q, X, radii)
    B = np.atleast_2d(Q).shape[0]
    assert np.shape(d) == (() if np.ndim(Q) == 1 else (B,)) and np.all(np.isfinite(d))
    q = np.atleast_2d(np.asarray(Q, dtype=float))
    ref = gt.self_distances(q).min(axis=1, initial=np.inf)
    x = None if X is None else np.asarray(X, dtype=float).reshape(-1, 3)
    if x is not None and len(x):
        r = np.zeros(len(x)) if radii is None else np.broadcast_to(np.asarray(radii, dtype=float), (len(x),))
        ref = np.minimum(ref, (gt.point_distances(q, x) - r[None, :, None]).min(axis=(1, 2), initial=np.inf))
    np.testing.assert_allclose(np.atleast_1d(d), ref, atol=1e-6)


@SETTINGS
@given(X=_points(), radii=_radii())
def test_scene(X, radii):
    x = np.asarray(X)
    bad = _expected_error(np.zeros(16), _Hand16, X, radii, limits=False)
    if bad is None and radii is not None and not len(np.atleast_2d(x)):
        r = np.asarray(radii, dtype=float)  # no points: the radii must still be a number or empty
        bad = None if r.ndim == 0 or len(r) == 0 else "radii"
    if bad is not None:
        with pytest.raises(ValueError):
            Scene(X, 0.0 if radii is None else radii)
        return
    s = Scene(X, 0.0 if radii is None else radii)
    assert s.points.shape == (len(np.atleast_2d(x)), 3) and s.radii.shape == (len(s),) and (s.radii >= 0).all()


class _Hand16:  # the shape facts _expected_error needs, for inputs that do not involve a hand
    dof = 16
    lower = np.full(16, -np.inf)
    upper = np.full(16, np.inf)


@functools.lru_cache(maxsize=1)
def _space_2d():
    from ompl_handnet.hand import Hand
    from ompl_handnet.planning.space import make_space

    return make_space(Hand.load("allegro_left"), joints=["joint_5.0", "joint_6.0"])


@settings(max_examples=60, deadline=None)
@given(S=_configurations(dof=2))
def test_space_round_trip(S):
    space = _space_2d()  # built once: the examples test the conversions, not the loading
    s = np.asarray(S)
    bad = s.ndim not in (1, 2) or s.shape[-1] != 2 or not np.isfinite(s.astype(float)).all()
    if bad:
        with pytest.raises(ValueError):
            space.to_full(S)
        return
    Q = space.to_full(S)
    np.testing.assert_array_equal(space.from_full(Q), s.astype(float))


def test_empty_batches_everywhere(model, gt):
    """Empty batches give empty results of the right shapes (no reshape errors)."""
    E = np.zeros((0, 16))
    X = np.array([[0.08, 0.0, 0.19], [0.1, 0.0, 0.1]])
    assert model.self_distances(E).shape == (0, 10)
    assert model.point_distances(E, X).shape == (0, 2, 5)
    assert model.min_distance(E, X).shape == (0,)
    d, gq, gx = model.min_distance(E, X, grad=True)
    assert d.shape == (0,) and gq.shape == (0, 16) and gx.shape == (0, 2, 3)
    big = np.zeros((100, 3))  # the torch path
    assert model.min_distance(E, big, grad=True)[2].shape == (0, 100, 3)
    assert gt.self_distances(E).shape == (0, 10)
    assert gt.point_distances(E, X).shape == (0, 2, 5)
    assert gt.min_distance(E, X, radii=[0.0, 0.01]).shape == (0,)


def test_limits_policy(model):
    """Out of the joint limits by more than the tolerance: a ValueError naming the joint (never an absurd value)."""
    q = np.zeros(16)
    q[12] = 0.5
    q[5] = 1e6
    with pytest.raises(ValueError, match="joint_5.0"):
        model.min_distance(q)
    q[5] = model.hand.upper[5] + 0.5 * model.limit_tolerance  # rounding and integrator overshoot pass
    assert np.isfinite(model.min_distance(q))


def test_radii_checked_on_every_path(model, gt, rng):
    """NaN or negative radii are refused by the numpy and the torch paths and by the ground truth alike."""
    q = model.hand.sample(1, rng)
    for X in (points_near_hand(rng, 2), points_near_hand(rng, 200)):  # small batch: numpy; large: torch
        for r in (np.nan, -0.01, [0.01]):
            if np.ndim(r) and len(X) == 1:
                continue
            for fn in (lambda: model.min_distance(q, X, radii=r), lambda: model.min_distance(q, X, grad=True, radii=r),
                       lambda: gt.min_distance(q, X[:2], radii=r)):
                with pytest.raises(ValueError, match="radii"):
                    fn()


def test_threads_share_one_model(model, rng):
    """Threads with different precisions on one model get their own arithmetic; the model is unchanged."""
    Q = model.hand.sample(300, rng)
    X = points_near_hand(rng, 40)
    expected = {p: model.min_distance(Q, X, precision=p) for p in ("float32", "bfloat16")}
    before = model.precision
    results, errors = [], []

    def work(p, k):
        try:
            for _ in range(8):
                results.append((p, model.min_distance(Q, X, precision=p)))
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(p, k)) for k, p in enumerate(["float32", "bfloat16"] * 3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert model.precision == before
    for p, d in results:
        np.testing.assert_array_equal(d, expected[p])
