"""Iterative LQR on the joint-space reaching problem (the paper's iLQR baseline), written with CasADi.

Dynamics ``q_{t+1} = q_t + u_t dt`` (joint velocities, ``T`` steps); cost

    sum_t  w_u ‖u_t‖² + w_q ‖q_t − q_g‖² + w_b max(0, m − (d(q_t) − d_safe))²   +   w_T ‖q_T − q_g‖²,

the learned distance ``d`` entering as a one-sided quadratic barrier with margin ``m``. CasADi gives the
dynamics' and the quadratic terms' derivatives (symbolic, evaluated for all time steps at once with
``Function.map``); the barrier's gradient comes from the model (one batched query of the whole
trajectory per iteration) with a Gauss-Newton Hessian. Backward pass with Levenberg-Marquardt
regularisation, forward pass with a line search. The trajectory is a solution when it ends within
``goal_tolerance`` of the goal (then joined to it) and every edge is valid; otherwise it is reported
as an approximate solution.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .base import HandPlanner
from .settings import PlannerSettings, param

__all__ = ["ILQR", "ILQRSettings"]


@dataclass(frozen=True, kw_only=True)
class ILQRSettings(PlannerSettings):
    """ILQR's parameters (``seed`` is unused: iLQR is deterministic; accepted for a uniform interface)."""

    horizon: int = param(60, "time steps", low=1)
    step_time: float = param(0.05, "s per step (dt)", low=0.0, open_low=True)
    max_iterations: int = param(100, "iLQR iterations", low=0)
    w_u: float = param(1e-2, "weight of the squared joint velocities", low=0.0)
    w_q: float = param(1e-3, "weight of the squared distance to the goal at every step", low=0.0)
    w_terminal: float = param(100.0, "weight of the squared distance to the goal at the end", low=0.0)
    w_barrier: float = param(1e5, "weight of the one-sided quadratic barrier", low=0.0)
    margin: float = param(0.01, "m, the barrier is active below d_safe + margin", low=0.0)
    goal_tolerance: float = param(0.05, "rad, the end state is joined to the goal within this", low=0.0)


class ILQR(HandPlanner):
    """iLQR baseline. Parameters: :class:`ILQRSettings`."""

    Settings = ILQRSettings

    def _functions(self, dim: int):
        q, u, qg = ca.SX.sym("q", dim), ca.SX.sym("u", dim), ca.SX.sym("qg", dim)
        l = self.settings.w_u * ca.dot(u, u) + self.settings.w_q * ca.dot(q - qg, q - qg)
        lT = self.settings.w_terminal * ca.dot(q - qg, q - qg)
        f = q + self.settings.step_time * u
        lq, lu = ca.gradient(l, q), ca.gradient(l, u)
        run = ca.Function("run", [q, u, qg], [l, lq, lu, ca.hessian(l, q)[0], ca.hessian(l, u)[0],
                                               ca.jacobian(lu, q), ca.jacobian(f, q), ca.jacobian(f, u)])
        term = ca.Function("term", [q, qg], [lT, ca.gradient(lT, q), ca.hessian(lT, q)[0]])
        return run.map(self.settings.horizon), term

    def _barrier(self, Q: np.ndarray):
        """Cost, gradient (T+1, dim) and Gauss-Newton Hessian (T+1, dim, dim) of the barrier."""
        d, g = self.checker.distances_and_gradients(Q)
        d, g = np.atleast_1d(d), np.atleast_2d(g)
        v = np.maximum(0.0, self.settings.margin - (d - self.checker.d_safe))
        c = self.settings.w_barrier * v**2
        grad = (-2.0 * self.settings.w_barrier * v)[:, None] * g
        hess = (2.0 * self.settings.w_barrier * (v > 0))[:, None, None] * g[:, :, None] * g[:, None, :]
        return c, grad, hess

    def _cost(self, Q, U, qg):
        return (self.settings.w_u * (U**2).sum() + self.settings.w_q * ((Q[:-1] - qg) ** 2).sum() + self.settings.w_terminal * ((Q[-1] - qg) ** 2).sum()
                + self._barrier(Q)[0].sum())

    def _solve(self, q_start, q_goal, tol, ptc):
        st = self.settings
        dim, T, dt = self.space.dim, st.horizon, st.step_time
        run, term = self._functions(dim)
        U = np.tile((q_goal - q_start) / (T * dt), (T, 1))  # straight line at constant speed
        Q = q_start + np.r_[np.zeros((1, dim)), np.cumsum(U * dt, axis=0)]
        J = self._cost(Q, U, q_goal)
        mu = 1e-3
        for it in range(st.max_iterations):
            if ptc():
                break
            gains = self._backward(run, term, Q, U, q_goal, mu)
            if gains is None:  # Quu not positive definite: regularise more
                mu *= 10
                continue
            step = self._line_search(Q, U, J, *gains, q_start, q_goal)
            self.counters["iterations"] = it + 1
            if step is None:
                mu *= 10
                if mu > 1e8:
                    break
                continue
            Qn, Un, Jn = step
            converged = J - Jn < 1e-6 * max(J, 1.0)
            Q, U, J, mu = Qn, Un, Jn, max(mu / 3, 1e-6)
            if converged:
                break
        self.counters["nodes"] = len(Q)
        self.counters["cost"] = float(J)
        if np.linalg.norm(Q[-1] - q_goal) <= st.goal_tolerance:
            return np.r_[Q, q_goal[None]], True
        return Q, False

    def _backward(self, run, term, Q: np.ndarray, U: np.ndarray, q_goal: np.ndarray, mu: float):
        """The backward pass (Riccati recursion with Levenberg-Marquardt ``mu``) around ``(Q, U)``:
        feedforward ``k`` ``(T, dim)`` and feedback ``K`` ``(T, dim, dim)``, or None where ``Quu`` is
        not positive definite."""
        T, dim = U.shape
        _, lq, lu, lqq, luu, luq, fq, fu = (np.asarray(a) for a in run(Q[:-1].T, U.T, np.tile(q_goal, (T, 1)).T))
        # mapped outputs are concatenated along columns: reshape to per-step arrays
        lq, lu = lq.T, lu.T
        lqq, luu, luq = (np.stack(np.split(m, T, axis=1)) for m in (lqq, luu, luq))
        fq, fu = (np.stack(np.split(m, T, axis=1)) for m in (fq, fu))
        _, bg, bh = self._barrier(Q)
        _, vq, vqq = term(Q[-1], q_goal)
        Vq, Vqq = np.asarray(vq).ravel() + bg[-1], np.asarray(vqq) + bh[-1]
        k, K = np.zeros((T, dim)), np.zeros((T, dim, dim))
        for t in range(T - 1, -1, -1):  # sequential by nature
            Qx = lq[t] + bg[t] + fq[t].T @ Vq
            Qu = lu[t] + fu[t].T @ Vq
            Qxx = lqq[t] + bh[t] + fq[t].T @ Vqq @ fq[t]
            Quu = luu[t] + fu[t].T @ (Vqq + mu * np.eye(dim)) @ fu[t]
            Qux = luq[t] + fu[t].T @ (Vqq + mu * np.eye(dim)) @ fq[t]
            try:
                L = np.linalg.cholesky(Quu)
            except np.linalg.LinAlgError:
                return None
            k[t] = -np.linalg.solve(L.T, np.linalg.solve(L, Qu))
            K[t] = -np.linalg.solve(L.T, np.linalg.solve(L, Qux))
            Vq = Qx + K[t].T @ Quu @ k[t] + K[t].T @ Qu + Qux.T @ k[t]
            Vqq = Qxx + K[t].T @ Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
            Vqq = 0.5 * (Vqq + Vqq.T)
        return k, K

    def _line_search(self, Q, U, J: float, k, K, q_start, q_goal):
        """The forward pass with step sizes 1, 0.5, 0.25, 0.1, 0.03: the first rollout ``(Q, U, cost)``
        that lowers the cost ``J``, or None."""
        T, dt = len(U), self.settings.step_time
        lo, hi = self.space.lower, self.space.upper
        for alpha in (1.0, 0.5, 0.25, 0.1, 0.03):
            Qn, Un = np.empty_like(Q), np.empty_like(U)
            Qn[0] = q_start
            for t in range(T):
                Un[t] = U[t] + alpha * k[t] + K[t] @ (Qn[t] - Q[t])
                Qn[t + 1] = np.clip(Qn[t] + dt * Un[t], lo, hi)
            Jn = self._cost(Qn, Un, q_goal)
            if Jn < J:
                return Qn, Un, Jn
        return None
