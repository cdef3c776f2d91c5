"""Compiled (numba) kernels of the ground truth's cheap exact lower bounds (issue 14).

:class:`~ompl_handnet.groundtruth.GroundTruth` prunes body pairs and points with bounds that cost a
few flops each: a point's largest signed value over a hull's face planes, and a body pair's
bounding-sphere and bounding-capsule distance. The certificate asks for them at a dozen states at a
time, where numpy spent its time in calls (one loop step per body, a dozen temporaries per pair
bound): 0.3 ms for 5 x 23 plane bounds against 5 µs here, 1.1 ms for 16 states' 186 pair bounds
(with their poses) against 0.15 ms. No fast-math (no fused multiply-adds): the plane maxima are the
numpy expression's bits; the pair bounds differ from numpy's in the last bit (numpy's einsum sums
the rotated vector in another order), within 1e-15 m, and stay per state, so batch-independent
(tests/test_groundtruth.py). On 16d_static's paths the certificate's answers did not change.

The bodies' poses come from the same forward kinematics as the learned model's small-batch path
(:func:`joint_frames_one`, Pinocchio's placements and axes, Rodrigues): Pinocchio's to 1e-15, 2 µs a
state against 0.15-0.3 ms for a dozen states in numpy. The travel bound of the certified path check
(:func:`axis_data`, :func:`travel_bounds`) is here too.
"""
from __future__ import annotations

import numpy as np

from .bounds import SEGMENT_SLACK
from .jit import numba

__all__ = ["pack_planes", "plane_maxima", "body_plane_maxima", "pair_lower_bounds", "pose_points", "affine",
           "joint_frames", "body_frames", "capsule_point_bounds", "axis_data", "travel_bounds"]


def pack_planes(planes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-body plane sets ``(F_m, 4)`` -> one zero-padded ``(M, max F_m, 4)`` array and the counts ``(M,)``."""
    F = max(len(P) for P in planes)
    out = np.zeros((len(planes), F, 4))
    for m, P in enumerate(planes):
        out[m, : len(P)] = P
    return out, np.array([len(P) for P in planes], dtype=np.int64)


@numba.njit(cache=True, nogil=True, inline="always")
def _max_plane(x0, x1, x2, planes, m, count):
    best = -np.inf
    for f in range(count):  # n . x - o in the order ((n0 x0 + n1 x1) + n2 x2) - o: numpy's bits
        v = x0 * planes[m, f, 0] + x1 * planes[m, f, 1] + x2 * planes[m, f, 2] - planes[m, f, 3]
        if v > best:
            best = v
    return best


@numba.njit(cache=True, nogil=True)
def plane_maxima(xl, planes, counts):
    """``max_f (n_f . x - o_f)`` of every point ``xl[k, m]`` (body ``m``'s frame) over body ``m``'s
    planes: ``xl`` ``(K, M, 3)``, ``planes`` ``(M, F, 4)``, ``counts`` ``(M,)`` -> ``(K, M)`` m."""
    K, M = xl.shape[0], xl.shape[1]
    h = np.empty((K, M))
    for k in range(K):
        for m in range(M):
            h[k, m] = _max_plane(xl[k, m, 0], xl[k, m, 1], xl[k, m, 2], planes, m, counts[m])
    return h


@numba.njit(cache=True, nogil=True)
def body_plane_maxima(x, body, planes, counts):
    """As :func:`plane_maxima` for one body per point: ``x`` ``(K, 3)``, ``body`` ``(K,)`` -> ``(K,)``."""
    out = np.empty(len(x))
    for k in range(len(x)):
        m = body[k]
        out[k] = _max_plane(x[k, 0], x[k, 1], x[k, 2], planes, m, counts[m])
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _clip01(v):
    return min(max(v, 0.0), 1.0)


@numba.njit(cache=True, nogil=True)
def _segment_distance(a1, b1, a2, b2):
    """:func:`~ompl_handnet.bounds.segment_distances` for one pair of segments (3-vectors), the same
    branches and operations in the same order."""
    tiny = 1e-300
    d10, d11, d12 = b1[0] - a1[0], b1[1] - a1[1], b1[2] - a1[2]
    d20, d21, d22 = b2[0] - a2[0], b2[1] - a2[1], b2[2] - a2[2]
    w0, w1, w2 = a1[0] - a2[0], a1[1] - a2[1], a1[2] - a2[2]
    a = d10 * d10 + d11 * d11 + d12 * d12
    e = d20 * d20 + d21 * d21 + d22 * d22
    b = d10 * d20 + d11 * d21 + d12 * d22
    c = d10 * w0 + d11 * w1 + d12 * w2
    f = d20 * w0 + d21 * w1 + d22 * w2
    pt1, pt2 = a > tiny, e > tiny
    den = a * e - b * b
    s = _clip01((b * f - c * e) / den) if pt1 and pt2 and den > tiny else 0.0
    t = (b * s + f) / e if pt2 else 0.0
    if pt1 and (t < 0.0 or not pt2):
        s = _clip01(-c / a)
    elif pt1 and t > 1.0:
        s = _clip01((b - c) / a)
    if pt1:
        t = _clip01(t)
    else:
        t = _clip01(f / e) if pt2 else 0.0
    g0, g1, g2 = w0 + d10 * s - d20 * t, w1 + d11 * s - d21 * t, w2 + d12 * s - d22 * t
    return np.sqrt(g0 * g0 + g1 * g1 + g2 * g2) - SEGMENT_SLACK


@numba.njit(cache=True, nogil=True)
def pair_lower_bounds(R, p, centers, radii, ends, end_radii, I, J):
    """Lower bounds ``(B, P)`` (m) of the distances of the body pairs ``(I[k], J[k])`` at poses ``R``
    ``(B, M, 3, 3)``, ``p`` ``(B, M, 3)``: the better of their bounding spheres' (``centers`` ``(M, 3)``,
    ``radii``) and their bounding capsules' (``ends`` ``(M, 2, 3)``, ``end_radii``) distances, body frames."""
    B, M, P = R.shape[0], R.shape[1], len(I)
    cw = np.empty((M, 3))
    ew = np.empty((M, 2, 3))
    lb = np.empty((B, P))
    for s in range(B):
        for m in range(M):
            for i in range(3):  # R c + p
                cw[m, i] = (R[s, m, i, 0] * centers[m, 0] + R[s, m, i, 1] * centers[m, 1]
                            + R[s, m, i, 2] * centers[m, 2]) + p[s, m, i]
                for e in range(2):
                    ew[m, e, i] = (R[s, m, i, 0] * ends[m, e, 0] + R[s, m, i, 1] * ends[m, e, 1]
                                   + R[s, m, i, 2] * ends[m, e, 2]) + p[s, m, i]
        for k in range(P):
            i, j = I[k], J[k]
            v0, v1, v2 = cw[i, 0] - cw[j, 0], cw[i, 1] - cw[j, 1], cw[i, 2] - cw[j, 2]
            sphere = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) - (radii[i] + radii[j])
            capsule = _segment_distance(ew[i, 0], ew[i, 1], ew[j, 0], ew[j, 1]) - (end_radii[i] + end_radii[j])
            lb[s, k] = max(sphere, capsule)
    return lb


@numba.njit(cache=True, nogil=True)
def joint_frames_one(q, parent, R0, p0, axis, q_index, Rw, pw):
    """World rotation ``Rw`` ``(nj, 3, 3)`` and origin ``pw`` ``(nj, 3)`` of every joint frame for one
    configuration ``q`` (canonical order, rad; float64): joint ``j`` is its parent's frame times
    ``(R0[j], p0[j])`` times a rotation by ``q[q_index[j]]`` about the unit ``axis[j]`` (Rodrigues)."""
    nj = len(parent)
    for a in range(3):
        for b in range(3):
            Rw[0, a, b] = 1.0 if a == b else 0.0
        pw[0, a] = 0.0
    Rj = np.empty((3, 3))
    for j in range(1, nj):
        t = q[q_index[j]]
        ct, st = np.cos(t), np.sin(t)
        x, y, z = axis[j, 0], axis[j, 1], axis[j, 2]
        C = 1.0 - ct  # Rodrigues: rotation by t about the unit axis
        Rj[0, 0], Rj[0, 1], Rj[0, 2] = ct + x * x * C, x * y * C - z * st, x * z * C + y * st
        Rj[1, 0], Rj[1, 1], Rj[1, 2] = y * x * C + z * st, ct + y * y * C, y * z * C - x * st
        Rj[2, 0], Rj[2, 1], Rj[2, 2] = z * x * C - y * st, z * y * C + x * st, ct + z * z * C
        pa = parent[j]
        affine(Rw[pa], pw[pa], p0[j], pw[j])
        for a in range(3):
            for b in range(3):
                s = 0.0
                for m in range(3):  # (Rw[pa] R0[j] Rj)[a, b]
                    r0m = 0.0
                    for n in range(3):
                        r0m += Rw[pa, a, n] * R0[j, n, m]
                    s += r0m * Rj[m, b]
                Rw[j, a, b] = s


@numba.njit(cache=True, nogil=True)
def pose_points(q, parent, R0, p0, axis, q_index, point_joint, points, Rw, pw, c):
    """Points ``c`` (P, 3) in the hand frame for one configuration (float64): ``points[m]`` is fixed
    in joint ``point_joint[m]``'s frame."""
    joint_frames_one(q, parent, R0, p0, axis, q_index, Rw, pw)
    for m in range(len(point_joint)):
        affine(Rw[point_joint[m]], pw[point_joint[m]], points[m], c[m])


@numba.njit(cache=True, nogil=True)
def joint_frames(Q, parent, R0, p0, axis, q_index):
    """:func:`joint_frames_one` for configurations ``Q`` ``(B, dof)`` -> ``(B, nj, 3, 3)``, ``(B, nj, 3)``."""
    B, nj = Q.shape[0], len(parent)
    R, p = np.empty((B, nj, 3, 3)), np.empty((B, nj, 3))
    for b in range(B):
        joint_frames_one(Q[b], parent, R0, p0, axis, q_index, R[b], p[b])
    return R, p


@numba.njit(cache=True, nogil=True)
def body_frames(Q, parent, R0, p0, axis, q_index, body_joint, body_R, body_t):
    """World rotation ``(B, M, 3, 3)`` and origin ``(B, M, 3)`` of every body frame: body ``m`` is
    ``(body_R[m], body_t[m])`` in joint ``body_joint[m]``'s frame."""
    B, nj, M = Q.shape[0], len(parent), len(body_joint)
    Rw, pw = np.empty((nj, 3, 3)), np.empty((nj, 3))
    R, p = np.empty((B, M, 3, 3)), np.empty((B, M, 3))
    for b in range(B):
        joint_frames_one(Q[b], parent, R0, p0, axis, q_index, Rw, pw)
        for m in range(M):
            j = body_joint[m]
            affine(Rw[j], pw[j], body_t[m], p[b, m])
            for a in range(3):
                for c in range(3):
                    acc = 0.0
                    for n in range(3):
                        acc += Rw[j, a, n] * body_R[m, n, c]
                    R[b, m, a, c] = acc
    return R, p


@numba.njit(cache=True, nogil=True)
def affine(R, p, v, out):
    """out = R v + p (3-vectors)."""
    for a in range(3):
        acc = p[a]
        for b in range(3):
            acc += R[a, b] * v[b]
        out[a] = acc


@numba.njit(cache=True, nogil=True)
def capsule_point_bounds(Q64, X, radii, parent, R0, p0, axis, q_index, end_joint, ends, capsule_radius, body_group, G,
                  cut, group_on):
    """``(B, N, G)`` exact lower bounds of the point-to-group distances from the bodies' bounding
    capsules (float64, as :meth:`BodySpheres.point_lower_bounds`, up to rounding; the minimum over a
    group's bodies is taken before subtracting the point's radius, which rounding preserves).

    Only bounds below ``cut[b]`` (m) matter to the caller: a body whose capsule's bounding sphere
    already puts every point at ``cut[b]`` or more is skipped (its capsule bounds are not computed),
    so an entry is exact where the bound is below ``cut[b]`` and at least ``cut[b]`` (or +inf) elsewhere.
    Groups with ``group_on[g] == 0`` (rows left out) are +inf."""
    B, N, M = Q64.shape[0], X.shape[1], len(end_joint) // 2
    eps = np.finfo(np.float64).eps
    tiny = np.finfo(np.float64).tiny
    xmax = 0.0
    for i in range(X.shape[0]):
        for n in range(N):
            for a in range(3):
                xmax = max(xmax, abs(X[i, n, a]))
    Rw, pw = np.empty((len(parent), 3, 3)), np.empty((len(parent), 3))
    c = np.empty((2 * M, 3))
    # the points as three vectors and each group's running minimum over its bodies, so that the inner
    # loop (over the points) vectorises
    xs, ys, zs = np.empty(N), np.empty(N), np.empty(N)
    low = np.empty((G, N))
    lb = np.empty((B, N, G))
    for b in range(B):
        if b == 0 or X.shape[0] > 1:
            xb = 0 if X.shape[0] == 1 else b
            for n in range(N):
                xs[n], ys[n], zs[n] = X[xb, n, 0], X[xb, n, 1], X[xb, n, 2]
        if cut[b] == -np.inf:  # no row of this state can be selected
            lb[b] = np.inf
            continue
        pose_points(Q64[b], parent, R0, p0, axis, q_index, end_joint, ends, Rw, pw, c)
        amax = bmax = 0.0
        for m in range(M):
            for a in range(3):
                amax, bmax = max(amax, abs(c[2 * m, a])), max(bmax, abs(c[2 * m + 1, a]))
        s = xmax + amax + bmax
        slack = 64.0 * eps * s * s  # rounding of |x - a - t s|^2, as the numpy bounds
        low[:] = np.inf
        cb = cut[b]
        for m in range(M):  # body m's segment: first end a, direction d = b - a, 1 / |d|^2 (0: a sphere)
            ax, ay, az = c[2 * m, 0], c[2 * m, 1], c[2 * m, 2]
            dx, dy, dz = c[2 * m + 1, 0] - ax, c[2 * m + 1, 1] - ay, c[2 * m + 1, 2] - az
            len2 = dx * dx + dy * dy + dz * dz
            inv = 1.0 / max(len2, tiny)
            rad = capsule_radius[m]
            if group_on[body_group[m]] == 0:  # its rows are left out: +inf
                continue
            if cb < np.inf:  # the capsule's bounding sphere first: does any point come within cut of it?
                mx, my, mz = ax + 0.5 * dx, ay + 0.5 * dy, az + 0.5 * dz
                reach = cb + 0.5 * np.sqrt(len2) + rad
                near = 0
                for n in range(N):  # |x - m| < reach + r, squared, 1e-6 wide: never skips a needed body
                    e0, e1, e2 = xs[n] - mx, ys[n] - my, zs[n] - mz
                    lim = reach + radii[n]
                    near += lim > 0.0 and e0 * e0 + e1 * e1 + e2 * e2 <= lim * lim * (1.0 + 1e-6) + 1e-18
                if near == 0:
                    continue
            row = low[body_group[m]]
            for n in range(N):
                w0, w1, w2 = xs[n] - ax, ys[n] - ay, zs[n] - az
                t = min(max((w0 * dx + w1 * dy + w2 * dz) * inv, 0.0), 1.0)
                e0, e1, e2 = w0 - t * dx, w1 - t * dy, w2 - t * dz
                row[n] = min(row[n], np.sqrt(max(e0 * e0 + e1 * e1 + e2 * e2 - slack, 0.0)) - rad)
        for n in range(N):
            for g in range(G):
                lb[b, n, g] = low[g, n] - radii[n]
    return lb


@numba.njit(cache=True, nogil=True)
def axis_data(Rj, pj_w, body_joint, body_placement, centers, radii, pm, pj, axis_local, moments):
    """Per (body ``pm[l]``, upstream joint ``pj[l]``) pair: the body's largest distance from the
    joint's axis (its bounding sphere's centre's distance plus radius, m), and with ``moments`` also the joint's world axis ``u`` and ``u x (c - o)`` (c the
    body's centre, o the joint's origin; m), at joint frames ``Rj`` ``(S, nj, 3, 3)``, ``pj_w``
    ``(S, nj, 3)`` (:func:`joint_frames`), :meth:`MotionBounds.end_data
    <ompl_handnet.motion_bounds.MotionBounds.end_data>`'s layout: ``(S, L)`` or ``(S, 7 L)``
    ``[reach | u (L x 3) | moment (L x 3)]``. ``body_placement`` ``(M, 4, 4)`` puts body ``m`` in
    joint ``body_joint[m]``'s frame; ``centers`` ``(M, 3)`` body frames; ``axis_local`` ``(L, 3)``
    unit axes in the joints' frames."""
    S, M, L = Rj.shape[0], len(body_joint), len(pm)
    local = np.empty((M, 3))  # the centres in their joints' frames
    for m in range(M):
        affine(body_placement[m, :3, :3], body_placement[m, :3, 3], centers[m], local[m])
    c = np.empty((M, 3))
    out = np.empty((S, 7 * L if moments else L))
    for s in range(S):
        for m in range(M):
            affine(Rj[s, body_joint[m]], pj_w[s, body_joint[m]], local[m], c[m])
        for l in range(L):
            U, oj = Rj[s, pj[l]], pj_w[s, pj[l]]
            a0, a1, a2 = axis_local[l, 0], axis_local[l, 1], axis_local[l, 2]
            u0 = U[0, 0] * a0 + U[0, 1] * a1 + U[0, 2] * a2
            u1 = U[1, 0] * a0 + U[1, 1] * a1 + U[1, 2] * a2
            u2 = U[2, 0] * a0 + U[2, 1] * a1 + U[2, 2] * a2
            m = pm[l]
            v0, v1, v2 = c[m, 0] - oj[0], c[m, 1] - oj[1], c[m, 2] - oj[2]
            along = v0 * u0 + v1 * u1 + v2 * u2
            w0, w1, w2 = v0 - along * u0, v1 - along * u1, v2 - along * u2
            out[s, l] = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2) + radii[m]
            if moments:
                o = L + 3 * l
                out[s, o], out[s, o + 1], out[s, o + 2] = u0, u1, u2
                o += 3 * L
                out[s, o], out[s, o + 1], out[s, o + 2] = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    return out


@numba.njit(cache=True, nogil=True)
def travel_bounds(A, B, ea, eb, mode, arm, pm, pk, below, above, atbelow, rho, radii, body_group, G):
    """:meth:`MotionBounds.travel <ompl_handnet.motion_bounds.MotionBounds.travel>` ``(S, G)`` (m) of
    the segments ``A[s] -> B[s]``: ``mode`` 0, the static lever arms ``arm`` ``(L,)``; 1, tightened
    from the axes at the ends (``ea``, ``eb``: :func:`axis_data` without moments); 2, also the
    first-order bound at the better end plus its second-order remainder (``ea``, ``eb`` with
    moments), per body the smaller of the two. ``below`` / ``above`` / ``atbelow`` ``(L, dof)``: the
    lever arms of the pair's chain joints strictly between its joint and the body, 1 on those
    strictly above its joint, and ``rho`` (the bound of the centre's distance from each joint's
    origin) on the joint and those below it."""
    S, dof = A.shape
    L, M = len(pm), len(radii)
    out = np.zeros((S, G))
    dq, d = np.empty(dof), np.empty(dof)
    old, kw, kv = np.empty(M), np.empty(M), np.empty(M)
    om = np.empty((2, M, 3))
    vc = np.empty((2, M, 3))
    for s in range(S):
        for k in range(dof):
            d[k] = B[s, k] - A[s, k]
            dq[k] = abs(d[k])
        old[:] = 0.0
        kw[:] = 0.0
        kv[:] = 0.0
        om[:] = 0.0
        vc[:] = 0.0
        for l in range(L):
            m, k = pm[l], pk[l]
            a = arm[l]
            if mode > 0:
                drift = 0.0
                for i in range(dof):
                    drift += dq[i] * below[l, i]
                a = min(a, min(ea[s, l], eb[s, l]) + drift)
            old[m] += a * dq[k]
            if mode == 2:
                U = 0.0
                Sb = 0.0
                for i in range(dof):
                    U += dq[i] * above[l, i]
                    Sb += dq[i] * atbelow[l, i]
                kw[m] += dq[k] * U
                kv[m] += dq[k] * (2.0 * U * rho[l] + Sb)
                for e in range(2):
                    E = ea if e == 0 else eb
                    for i in range(3):
                        om[e, m, i] += d[k] * E[s, L + 3 * l + i]
                        vc[e, m, i] += d[k] * E[s, 4 * L + 3 * l + i]
        for m in range(M):
            t = old[m]
            if mode == 2:
                first = np.inf
                for e in range(2):
                    w = np.sqrt(om[e, m, 0] ** 2 + om[e, m, 1] ** 2 + om[e, m, 2] ** 2)
                    v = np.sqrt(vc[e, m, 0] ** 2 + vc[e, m, 1] ** 2 + vc[e, m, 2] ** 2)
                    first = min(first, v + w * radii[m])
                t = min(t, (first + 0.5 * (kv[m] + kw[m] * radii[m])) * (1.0 + 1e-9) + 1e-12)
            g = body_group[m]
            out[s, g] = max(out[s, g], t)
    return out
