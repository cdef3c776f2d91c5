"""DS modulation: closed form, limits, tail effect, batching."""
import numpy as np
import pytest

from ompl_handnet.planning.ds import modulate, modulated_velocity, nominal_velocity


def explicit(f, n, gamma, rho=1.0):
    """E D E^-1 f with an explicit orthonormal basis whose first column is n/|n|."""
    d = len(n)
    M = np.eye(d)
    M[:, 0] = n
    E, _ = np.linalg.qr(M)  # Gram-Schmidt: E[:, 0] = ±n/|n|, others span n-perp
    inv = 1 / abs(gamma) ** (1 / rho)
    D = np.diag([1 - inv] + [1 + inv] * (d - 1))
    return E @ D @ np.linalg.inv(E) @ f


def test_closed_form_equals_explicit_basis(rng):
    for d in (2, 8, 16):
        for _ in range(20):
            f, n = rng.normal(size=d), rng.normal(size=d)
            n[0] = 0.0 if d == 16 else n[0]  # the case where the authors' basis breaks
            gamma, rho = rng.uniform(0.5, 5), rng.uniform(0.5, 2)
            np.testing.assert_allclose(modulate(f[None], n[None], [gamma], rho, tail=False)[0],
                                       explicit(f, n, gamma, rho), atol=1e-10)


def test_normal_component_vanishes_at_the_boundary(rng):
    f, n = rng.normal(size=(50, 16)), rng.normal(size=(50, 16))
    f -= 2 * np.maximum(np.einsum("bi,bi->b", f, n), 0)[:, None] * n / np.einsum("bi,bi->b", n, n)[:, None]  # towards
    out = modulate(f, n, np.full(50, 1.0 + 1e-12))
    np.testing.assert_allclose(np.einsum("bi,bi->b", out, n), 0, atol=1e-9)
    tangential = f - (np.einsum("bi,bi->b", f, n) / np.einsum("bi,bi->b", n, n))[:, None] * n
    np.testing.assert_allclose(out, 2 * tangential, atol=1e-9)  # λ_t = 2 at Γ = 1


def test_far_away_is_the_nominal_system(rng):
    f, n = rng.normal(size=(20, 16)), rng.normal(size=(20, 16))
    np.testing.assert_allclose(modulate(f, n, np.full(20, 1e9), tail=False), f, rtol=1e-6, atol=1e-8)


def test_tail_effect_and_inside(rng):
    n = np.array([[1.0, 0.0]])
    away = np.array([[1.0, 1.0]])
    np.testing.assert_allclose(modulate(away, n, [1.0]), away)  # moving away: unmodulated
    towards = np.array([[-1.0, 1.0]])
    inside = modulate(towards, n, [0.5])  # Γ < 1: the normal component is reversed (pushes out)
    assert inside[0, 0] > 0


def test_batched_equals_one_by_one(rng):
    f, n, g = rng.normal(size=(30, 16)), rng.normal(size=(30, 16)), rng.uniform(0.2, 4, 30)
    batch = modulate(f, n, g, 1.5)
    one = np.stack([modulate(f[i:i + 1], n[i:i + 1], g[i:i + 1], 1.5)[0] for i in range(30)])
    np.testing.assert_allclose(batch, one)


def test_nominal_system():
    q, goal = np.array([[1.0, 2.0]]), np.array([0.0, 0.0])
    np.testing.assert_allclose(nominal_velocity(q, goal, 2.0), [[-2.0, -4.0]])
    assert np.linalg.norm(nominal_velocity(q, goal, 2.0, max_speed=1.0)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="negative definite"):
        nominal_velocity(q, goal, np.eye(2))


@pytest.mark.parametrize("rho", [0.5, 1.0, 2.0])
def test_compiled_modulation_equals_the_numpy_one(rng, rho):
    """``modulated_velocity`` (one compiled call, DSRRTstar's DS) is ``modulate(nominal_velocity(...))``
    within rounding: inside and outside d_safe, towards and away from the boundary, without a normal,
    below and above the speed cap; inconsistent shapes and bad gains are refused."""
    B, n = 200, 16
    Q = rng.uniform(-1, 1, (B, n))
    q_goal = rng.uniform(-1, 1, n)
    Q[:5] = q_goal + rng.normal(0, 0.01, (5, n))  # under the speed cap
    d = rng.uniform(-0.01, 0.03, B)
    g = rng.normal(0, 0.05, (B, n))
    g[::7] = 0.0
    want = modulate(nominal_velocity(Q, q_goal, 10.0, 4.0), 100.0 * g, 100.0 * (d - 0.006) + 1.0, rho)
    got = modulated_velocity(Q, q_goal, 10.0, 4.0, d, g, 100.0, 0.006, rho)
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
    np.testing.assert_allclose(modulated_velocity(Q[3], q_goal, 10.0, 4.0, d[3], g[3], 100.0, 0.006, rho), want[3:4],
                               rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="disagree"):
        modulated_velocity(Q, q_goal, 10.0, 4.0, d[:-1], g, 100.0, 0.006, rho)
    with pytest.raises(ValueError, match="gain"):
        modulated_velocity(Q, q_goal, 0.0, 4.0, d, g, 100.0, 0.006, rho)
    with pytest.raises(ValueError, match="finite"):
        modulated_velocity(Q, q_goal, 10.0, 4.0, np.r_[np.nan, d[1:]], g, 100.0, 0.006, rho)
    with pytest.raises(TypeError):
        modulated_velocity(Q, q_goal, 10.0, 4.0, d, g, 100.0, d_rf=0.006)  # a misspelt keyword

