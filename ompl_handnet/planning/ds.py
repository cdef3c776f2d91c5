"""Dynamical-system (DS) modulation for obstacle avoidance in joint space (the paper's DS section).

Nominal system ``f(q) = A (q - q_g)`` with ``A`` negative definite. Near the boundary of the collision
region the velocity is modulated, ``q̇ = E D E⁻¹ f(q)``, with ``E``'s first column the normal
``n = ∂Γ/∂q`` and the others spanning the tangent space, ``D = diag(λ_n, λ_t, …, λ_t)``,

    Γ = α₁ (d_min − d_safe) + 1,   λ_n = 1 − 1/|Γ|^{1/ρ},   λ_t = 1 + 1/|Γ|^{1/ρ}.

For *any* such basis, ``E D E⁻¹ = λ_t I + (λ_n − λ_t) n nᵀ / ‖n‖²``: O(d) per state, batched, no
inverse and no tangent basis to build (the authors' explicit basis breaks when n's first component is
0). Tail effect: when ``f`` points away from the boundary (``n·f ≥ 0``) there is no modulation.
At Γ = 1 (d_min = d_safe) the normal component vanishes; inside (Γ < 1) it is reversed, pushing the
state back out; far away (Γ → ∞) ``q̇ → f(q)``.
"""
from __future__ import annotations

import numpy as np

from ..jit import numba

__all__ = ["modulate", "nominal_velocity", "modulated_velocity", "ds_velocity", "reactive_velocity",
           "evasive_velocity"]


def modulate(f: np.ndarray, n: np.ndarray, gamma: np.ndarray, rho: float = 1.0, tail: bool = True) -> np.ndarray:
    """Modulated velocities ``(B, d)`` of nominal velocities ``f`` ``(B, d)``.

    Parameters
    ----------
    f : (B, d) nominal velocities
    n : (B, d) boundary normals (∂Γ/∂q; any positive scale)
    gamma : (B,) Γ values
    rho : reactivity (> 0): smaller is sharper
    tail : no modulation where ``n · f >= 0``
    """
    f, n = np.atleast_2d(f), np.atleast_2d(n)
    gamma = np.atleast_1d(np.asarray(gamma, dtype=float))
    if rho <= 0:
        raise ValueError("rho must be > 0")
    inv = 1.0 / np.maximum(np.abs(gamma), 1e-12) ** (1.0 / rho)
    lam_n, lam_t = 1.0 - inv, 1.0 + inv
    nn = np.einsum("bi,bi->b", n, n)
    nf = np.einsum("bi,bi->b", n, f)
    ok = nn > 1e-24  # no normal (zero gradient): nothing to modulate
    coef = np.where(ok, (lam_n - lam_t) * nf / np.where(ok, nn, 1.0), 0.0)
    out = lam_t[:, None] * f + coef[:, None] * n
    if tail:
        away = (nf >= 0) | ~ok
        out[away] = f[away]
    return out


def nominal_velocity(Q: np.ndarray, q_goal: np.ndarray, A=2.0, max_speed: float | None = None) -> np.ndarray:
    """``f(q) = A (q − q_g)`` for ``A`` a matrix (negative definite) or ``-A·I`` for a scalar gain ``A > 0``.

    ``max_speed`` (rad/s) caps ‖f‖ (the authors cap it at 2)."""
    Q = np.atleast_2d(Q)
    e = Q - np.asarray(q_goal, dtype=float)
    if np.ndim(A) == 0:
        if A <= 0:
            raise ValueError("a scalar gain A must be > 0 (f = -A (q - q_g))")
        f = -float(A) * e
    else:
        A = np.asarray(A, dtype=float)
        if np.any(np.linalg.eigvalsh((A + A.T) / 2) >= 0):
            raise ValueError("A must be negative definite")
        f = e @ A.T
    if max_speed is not None:
        s = np.linalg.norm(f, axis=1, keepdims=True)
        f = f * np.minimum(1.0, max_speed / np.maximum(s, 1e-12))
    return f


def modulated_velocity(Q: np.ndarray, q_goal: np.ndarray, gain: float, max_speed: float, d: np.ndarray,
                       g: np.ndarray, alpha1: float, d_ref: float, rho: float = 1.0) -> np.ndarray:
    """``modulate(nominal_velocity(Q, q_goal, gain, max_speed), alpha1 g, alpha1 (d - d_ref) + 1, rho)``
    (tail on) in one compiled call, ``(B, dim)`` rad/s: states ``Q`` ``(B, dim)`` (rad), distances
    ``d`` ``(B,)`` (m) and their gradients ``g`` ``(B, dim)`` (m/rad). The same arithmetic within
    rounding; a DS integration steps one to sixteen states at a time, where the ~25 numpy calls of
    the two functions cost more than the model query (64 against 41 µs for one state)."""
    Q, g = np.atleast_2d(np.asarray(Q, dtype=np.float64)), np.atleast_2d(np.asarray(g, dtype=np.float64))
    d = np.atleast_1d(np.asarray(d, dtype=np.float64))
    q_goal = np.asarray(q_goal, dtype=np.float64)
    if Q.shape != g.shape or d.shape != (len(Q),) or q_goal.shape != Q.shape[1:]:
        raise ValueError(f"modulated_velocity: Q {Q.shape}, g {g.shape}, d {d.shape}, q_goal {q_goal.shape} disagree")
    if not all(np.isfinite(a).all() for a in (Q, g, d, q_goal)):
        raise ValueError("modulated_velocity: Q, g, d and q_goal must be finite (no NaN or inf)")
    if not (gain > 0 and rho > 0 and max_speed >= 0):
        raise ValueError(f"gain and rho must be > 0 and max_speed >= 0, got {gain}, {rho}, {max_speed}")
    out = np.empty_like(Q)
    _modulated_velocity(Q, q_goal, float(gain), float(max_speed), d, g, float(alpha1), float(d_ref), float(rho), out)
    return out


@numba.njit(cache=True, nogil=True)
def _modulated_velocity(Q, q_goal, gain, max_speed, d, g, alpha1, d_ref, rho, out):  # pragma: no cover (compiled)
    for b in range(Q.shape[0]):
        modulated_row(Q[b], q_goal, gain, max_speed, d[b], g[b], alpha1, d_ref, rho, out[b])


@numba.njit(cache=True, nogil=True)
def modulated_row(q, q_goal, gain, max_speed, d, g, alpha1, d_ref, rho, out):  # pragma: no cover (compiled)
    """One state's :func:`modulated_velocity` into ``out`` ``(dim,)`` (a numba function, for kernels
    that integrate the DS)."""
    n = q.shape[0]
    ss = 0.0
    for i in range(n):
        f = -gain * (q[i] - q_goal[i])
        out[i] = f
        ss += f * f
    scale = min(1.0, max_speed / max(np.sqrt(ss), 1e-12))
    nn = 0.0
    nf = 0.0
    for i in range(n):
        out[i] *= scale
        a = alpha1 * g[i]
        nn += a * a
        nf += a * out[i]
    if nn <= 1e-24 or nf >= 0.0:  # no normal, or f points away from the boundary: f itself
        return
    inv = 1.0 / max(abs(alpha1 * (d - d_ref) + 1.0), 1e-12) ** (1.0 / rho)
    coef = -2.0 * inv * nf / nn  # (lam_n - lam_t) n.f / n.n
    for i in range(n):
        out[i] = (1.0 + inv) * out[i] + coef * alpha1 * g[i]


def ds_velocity(S, s_goal, checker, A=2.0, alpha1: float = 100.0, rho: float = 1.0, max_speed: float | None = 2.0,
                tail: bool = True) -> np.ndarray:
    """The modulated DS velocity ``(B, dim)`` (rad/s) at reduced states ``S`` ``(B, dim)``.

    ``checker`` is a :class:`HandValidityChecker` (or :class:`ExactValidityChecker`): it supplies
    d_min and ∂d_min/∂s (one batched call), the scene and d_safe.
    """
    S = np.atleast_2d(np.asarray(S, dtype=float))
    f = nominal_velocity(S, s_goal, A, max_speed)
    d, g = checker.distances_and_gradients(S)
    d, g = np.atleast_1d(d), np.atleast_2d(g)
    gamma = alpha1 * (d - checker.d_safe) + 1.0
    return modulate(f, alpha1 * g, gamma, rho, tail)


def reactive_velocity(S, s_home, checker, d_react: float = 0.015, push: float = 4.0, A=2.0, alpha1: float = 100.0,
                      max_speed: float | None = 2.0) -> np.ndarray:
    """The reactive controller of the paper's avoidance experiment, batched: the modulated DS towards
    ``s_home`` plus a push along ∂d/∂q of ``push`` (rad/s) x (d_react − d)/d_react wherever
    d < ``d_react`` (m). One model query (distances and gradients) per call; ``(B, dim)`` rad/s."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    d, g = checker.distances_and_gradients(S)
    d, g = np.atleast_1d(d), np.atleast_2d(g)
    f = nominal_velocity(S, s_home, A, max_speed)
    v = modulate(f, alpha1 * g, alpha1 * (d - checker.d_safe) + 1.0)
    w = np.where(d < d_react, push * (d_react - d) / d_react, 0.0)
    return v + w[:, None] * g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)


def evasive_velocity(S, checker, band: float = 0.01, gain: float = 20.0, max_speed: float | None = None) -> np.ndarray:
    """A safe command where no path is known: the velocity ``(B, dim)`` (rad/s) along ∂d/∂q that keeps
    d_min from falling, at reduced states ``S`` ``(B, dim)``.

    The obstacles' motion changes d_min at the rate ``ḋ_x = Σ ∂d/∂x · ẋ`` (the scene's velocity
    estimate, :meth:`Scene.set_points` with time stamps); the command ``v = g r / ‖g‖²`` (g = ∂d/∂q)
    makes ``ḋ = g·v + ḋ_x`` at least ``gain (d_safe + band − d)`` inside the band (pushing out, m/s
    per m) and at least 0 wherever an obstacle approaches. Elsewhere it is 0: the hand stays. Scaled
    down (direction kept) to the joints' velocity limits (the URDF's: 7 rad/s on the Allegro) or, with
    ``max_speed`` (rad/s), to that norm. One batched model query.

    The limits, not a comfortable speed, because escaping is the point: on dynamic16 a sphere at 0.19
    m/s closed on the index finger where ‖∂d/∂q‖ = 0.043 m/rad, so no command under 4.4 rad/s keeps
    the distance; capped at 2 rad/s the finger was hit (3 mm deep) with the command pointing away.
    """
    S = np.atleast_2d(np.asarray(S, dtype=float))
    scene = checker.scene
    moving = not scene.empty and np.any(scene.velocity)
    if moving and hasattr(checker, "distances_and_point_gradients"):
        d, g, gx = checker.distances_and_point_gradients(S)
        d_x = np.einsum("bni,ni->b", gx, scene.velocity)  # m/s: how fast the obstacles close in
    else:
        d, g = checker.distances_and_gradients(S)
        d, g, d_x = np.atleast_1d(d), np.atleast_2d(g), np.zeros(len(S))
    need = np.maximum(np.maximum(0.0, -d_x) * (d < checker.d_safe + 4 * band), 0.0)  # cancel an approach near the hand
    need = np.maximum(need, gain * (checker.d_safe + band - d))  # and push out inside the band
    gg = np.einsum("bi,bi->b", g, g)
    v = g * (need / np.maximum(gg, 1e-12))[:, None]
    if max_speed is None:
        space = checker.space
        vmax = space.hand.velocity_limit[space.joints]
        over = np.max(np.abs(v) / np.maximum(vmax, 1e-12), axis=1, keepdims=True)
        return v / np.maximum(over, 1.0)
    speed = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, max_speed / np.maximum(speed, 1e-12))
