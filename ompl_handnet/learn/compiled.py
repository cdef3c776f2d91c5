"""The learned distance field as one compiled call per query (numba): the small-batch path.

:meth:`DistanceModel.min_distance <ompl_handnet.learn.model.DistanceModel.min_distance>` on numpy
inputs of planner-sized batches (OMPL's one-state ``isValid``, an edge's states, a DS step) runs
here: posing the bodies' bounding spheres, the exact lower bounds that prune point rows, the self
network, the kept rows' object networks, the minimum and its gradient, all in one compiled loop per
state, with the same float32 network arithmetic as the torch path (float64 sphere bounds, as the
numpy bounds). Why numba and not torch or a C++ extension: docs/models.md ("Small batches").

The networks are packed into flat arrays once per model (:class:`PackedField`); the kernels are
compiled on first use and cached on disk (``$NUMBA_CACHE_DIR``, default the project's cache folder),
so a new process loads them in ~0.1 s instead of compiling them (~5 s).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..compiled_bounds import capsule_point_bounds
from ..jit import numba

__all__ = ["PackedField", "pack_field", "field_min_distance"]

_FASTMATH = {"contract", "reassoc", "nsz", "arcp"}  # vectorised dot products (no NaN/inf assumptions)


# the packed arrays, in this order (name, dtype); :func:`_unpack` reads them back in the same order
_F32 = ("weights", "in_center", "in_scale", "out_up", "out_low", "group_R", "group_p", "col_off")
_I64 = ("layers", "nets", "self_plan", "self_joints", "group_net", "group_joints", "group_nj", "parent", "q_index",
        "end_joint", "body_group", "group_on")
_F64 = ("R0", "p0", "axis", "ends", "capsule_radius", "lower", "upper")


class PackedField(NamedTuple):
    """A :class:`DistanceModel`'s networks, object plan, capsule bounds and limits as three flat arrays
    (one compiled call unboxes few arguments: ~0.3 µs each) and a header of their offsets.

    Networks: nets ``0 .. S-1`` compute the self distances (one for a :class:`DistanceNet`, one per
    group pair for a :class:`PairNet`): ``self_plan[s] = (offset in self_joints, n_joints, first
    column, n_columns)``, its input the joints ``self_joints[o : o + n_joints]``; the object networks
    follow. ``layers[l] = (weight offset, bias offset, n_in, n_out, offset of the transposed weights)``
    with weights ``(n_in, n_out)`` row-major and a ``(n_out, n_in)`` copy (one state's products read
    whole rows of either: dot products forward, axpys back); ``nets[k] = (first layer, n_layers,
    offset of its input normalisation, offset of its output scales)``. Groups: ``group_net[g]`` (its object network),
    ``group_joints[g, :group_nj[g]]`` (canonical joint indices of its network input), ``group_R``,
    ``group_p`` (its base frame). The tree and capsules: :class:`~ompl_handnet.bounds.SphereKinematics`.
    Rows left out (:meth:`DistanceModel.excluding <ompl_handnet.learn.model.DistanceModel.excluding>`):
    ``col_off[c]`` is added to self column ``c`` (0, or +inf: the pair is left out), ``group_on[g]``
    is 0 where group ``g``'s point rows are left out.
    """

    f32: np.ndarray
    i64: np.ndarray
    f64: np.ndarray
    header: np.ndarray  # int64: [dof, max_width, then (offset, size) of each packed array]
    dof: int
    n_bodies: int


def pack_field(nets: dict, object_plan: list, groups: list[str], kinematics, lower, upper, skip_pairs=None,
               skip_groups=None) -> PackedField:
    """Pack float32 copies of ``nets`` (``"self"``: a :class:`PairNet` or :class:`DistanceNet`,
    ``"object.<model>"``: :class:`DistanceNet`),
    the model's object plan ``(model, group indices, joints (G, J) or None, R (G,3,3), p (G,3))``,
    :class:`~ompl_handnet.bounds.SphereKinematics` (or None: no pruning) and the limits (rad) the
    queries are checked against into a :class:`PackedField`; ``skip_pairs`` ``(C,)`` / ``skip_groups``
    ``(G,)`` bool (default none): self columns and groups' point rows the queries leave out."""
    dof = len(lower)
    self_parts = _self_parts(nets["self"])
    parts = [part for _, part in self_parts] + [_mlp_parts(nets[f"object.{m}"]) for m, *_ in object_plan]
    weights, layers, net_rows, ins_c, ins_s, outs_u, outs_l = [], [], [], [], [], [], []
    w_off = io_in = io_out = 0
    widths = [dof]
    for lin, c_in, s_in, up, low in parts:
        net_rows.append((len(layers), len(lin), io_in, io_out))
        for W, b in lin:
            layers.append((w_off, w_off + W.size, W.shape[0], W.shape[1], w_off + W.size + b.size))
            weights += [W.ravel(), b, np.ascontiguousarray(W.T).ravel()]
            w_off += 2 * W.size + b.size
            widths += list(W.shape)
        ins_c.append(c_in), ins_s.append(s_in), outs_u.append(up), outs_l.append(low)
        io_in += len(c_in)
        io_out += len(up)
    self_plan, self_joints, col = [], [], 0
    for joints, (lin, *_) in self_parts:
        self_plan.append((len(self_joints), len(joints), col, lin[-1][0].shape[1]))
        self_joints += list(joints)
        col += lin[-1][0].shape[1]
    S = len(self_parts)
    G = len(groups)
    width = max([1] + [J.shape[1] for _, _, J, _, _ in object_plan if J is not None])  # joints per group input
    group_net, group_joints, group_nj = np.zeros(G, np.int64), np.zeros((G, width), np.int64), np.zeros(G, np.int64)
    group_R, group_p = np.zeros((G, 3, 3), np.float32), np.zeros((G, 3), np.float32)
    for k, (_, group_idx, J, R, p) in enumerate(object_plan):
        for i, g in enumerate(group_idx):
            group_net[g] = k + S
            if J is not None:
                group_nj[g] = J.shape[1]
                group_joints[g, : J.shape[1]] = J[i]
            group_R[g], group_p[g] = np.asarray(R[i], np.float32), np.asarray(p[i], np.float32)
    if kinematics is None:  # no pruning: an empty tree; every point row is evaluated
        kin = dict(parent=np.zeros(1), R0=np.eye(3)[None], p0=np.zeros((1, 3)), axis=np.zeros((1, 3)),
                   q_index=np.full(1, -1), body_joint=np.zeros(0), segment=np.zeros((0, 2, 3)),
                   segment_radius=np.zeros(0), body_group=np.zeros(0))
    else:
        kin = kinematics._asdict()
    arrays = dict(weights=np.concatenate(weights), in_center=np.concatenate(ins_c), in_scale=np.concatenate(ins_s),
                  out_up=np.concatenate(outs_u), out_low=np.concatenate(outs_l), group_R=group_R, group_p=group_p,
                  layers=np.array(layers), nets=np.array(net_rows), self_plan=np.array(self_plan),
                  self_joints=np.array(self_joints), group_net=group_net, group_joints=group_joints,
                  group_nj=group_nj, parent=kin["parent"], q_index=kin["q_index"],
                  end_joint=np.repeat(kin["body_joint"], 2),  # body m's capsule ends: rows 2m, 2m + 1
                  body_group=kin["body_group"], R0=kin["R0"], p0=kin["p0"], axis=kin["axis"],
                  ends=kin["segment"], capsule_radius=kin["segment_radius"], lower=np.asarray(lower), upper=np.asarray(upper),
                  col_off=np.where(np.zeros(col, bool) if skip_pairs is None else np.asarray(skip_pairs, bool), np.inf, 0.0),
                  group_on=np.ones(G) if skip_groups is None else ~np.asarray(skip_groups, bool))
    header = [dof, max(widths)]
    packed = []
    for names, dtype in ((_F32, np.float32), (_I64, np.int64), (_F64, np.float64)):
        parts = [np.ascontiguousarray(arrays[n], dtype=dtype).ravel() for n in names]
        off = 0
        for part in parts:
            header += [off, part.size]
            off += part.size
        packed.append(np.concatenate(parts))
    return PackedField(*packed, np.array(header, np.int64), dof, len(kin["body_joint"]))


def _f32(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def _mlp_parts(net):
    """A :class:`DistanceNet` as ``([(W (n_in, n_out), b)...], in_center, in_scale, out_up, out_low)``."""
    import torch

    lin = [(_f32(m.weight.T), _f32(m.bias)) for m in net.mlp if isinstance(m, torch.nn.Linear)]
    return lin, _f32(net.in_center), _f32(net.in_scale), _f32(net.out_up), _f32(net.out_low)


def _self_parts(net) -> list:
    """The self network as the packed networks that compute it, each with its input joints: itself on
    every joint, or a :class:`PairNet`'s pairs on theirs."""
    from .networks import PairNet

    if not isinstance(net, PairNet):
        return [(list(range(net.d_in)), _mlp_parts(net))]
    c, k, up, low = _f32(net.in_center), _f32(net.in_scale), _f32(net.out_up), _f32(net.out_low)
    return [(j, ([(_f32(W), _f32(b)) for W, b in net.pair_layers(p)], c[j], k[j], up[p : p + 1], low[p : p + 1]))
            for p, j in enumerate(net.pair_joints)]


#: what :func:`field_min_distance` reports instead of computing (the caller's checks name the culprit)
BAD_Q, OUTSIDE_LIMITS, BAD_X, BAD_RADII = 1, 2, 3, 4


def field_min_distance(f: PackedField, Q: np.ndarray, X: np.ndarray | None, radii: np.ndarray | None,
                       grad: bool, prune: bool, limit_tolerance: float, stop: float | None = None):
    """:meth:`DistanceModel.min_distance` on numpy inputs of the right shapes, checked in the same call.

    Parameters
    ----------
    Q : (B, dof) float64, rad
    X : None, (N, 3) shared or (B, N, 3) points, float64, m
    radii : None or (N,) float64, m
    grad : also return ∂d/∂q ``(B, dof)`` and ∂d/∂x (``(B, N, 3)``, None without ``X``)
    prune : skip point rows whose exact sphere bound is not below the state's self distance
    limit_tolerance : rad; configurations further outside the limits are refused
    stop : None, or m: a decision query, whether ``d > stop``, without ``grad``. A state's work ends at
        its first value at or below ``stop`` (later self networks and point rows are skipped), and
        only point rows whose exact bound is at most ``stop`` run. ``d`` is then the smallest value
        computed: above ``stop`` exactly where no network row that the bounds leave is at or below it.

    Returns
    -------
    d (B,) float64, or ``(d, ∂d/∂q, ∂d/∂x)``; or an int status (:data:`BAD_Q`, :data:`OUTSIDE_LIMITS`,
    :data:`BAD_X`, :data:`BAD_RADII`) when a value is not finite, outside the limits or negative.
    """
    B = len(Q)
    if X is None:
        X3, r = _NO_POINTS, _NO_RADII
    else:
        X3 = X[None] if X.ndim == 2 else X
        r = _NO_RADII if radii is None else radii
    N = X3.shape[1]
    d = np.empty(B)
    if grad:
        gq, gx = np.zeros((B, f.dof)), np.zeros((B, N, 3))
    else:  # never written: shared empty arrays of the compiled types
        gq, gx = _NO_GQ, _NO_GX
    status = _field(f.f32, f.i64, f.f64, f.header, Q, X3, r, radii is not None, grad,
                    prune and f.n_bodies > 0, limit_tolerance, np.inf if stop is None else stop, d, gq, gx)
    if status:
        return status
    if not grad:
        return d
    return d, gq, None if X is None else gx


_NO_POINTS, _NO_RADII = np.zeros((1, 0, 3)), np.zeros(0)
_NO_GQ, _NO_GX = np.zeros((0, 0)), np.zeros((0, 0, 3))


@numba.njit(cache=True, nogil=True)
def _unpack(f32, i64, f64, h):
    """Views of the packed arrays, in the orders of _F32, _I64, _F64 (shapes from the header)."""
    dof = h[0]
    o = 2
    weights, in_center, in_scale, out_up, out_low = (f32[h[o] : h[o] + h[o + 1]], f32[h[o + 2] : h[o + 2] + h[o + 3]],
                                                     f32[h[o + 4] : h[o + 4] + h[o + 5]],
                                                     f32[h[o + 6] : h[o + 6] + h[o + 7]],
                                                     f32[h[o + 8] : h[o + 8] + h[o + 9]])
    G = h[o + 11] // 9
    group_R = f32[h[o + 10] : h[o + 10] + h[o + 11]].reshape((G, 3, 3))
    group_p = f32[h[o + 12] : h[o + 12] + h[o + 13]].reshape((G, 3))
    col_off = f32[h[o + 14] : h[o + 14] + h[o + 15]]
    o += 16
    layers = i64[h[o] : h[o] + h[o + 1]].reshape((h[o + 1] // 5, 5))
    nets = i64[h[o + 2] : h[o + 2] + h[o + 3]].reshape((h[o + 3] // 4, 4))
    self_plan = i64[h[o + 4] : h[o + 4] + h[o + 5]].reshape((h[o + 5] // 4, 4))
    self_joints = i64[h[o + 6] : h[o + 6] + h[o + 7]]
    o += 4
    group_net = i64[h[o + 4] : h[o + 4] + h[o + 5]]
    group_joints = i64[h[o + 6] : h[o + 6] + h[o + 7]].reshape((G, h[o + 7] // G))
    group_nj = i64[h[o + 8] : h[o + 8] + h[o + 9]]
    parent = i64[h[o + 10] : h[o + 10] + h[o + 11]]
    q_index = i64[h[o + 12] : h[o + 12] + h[o + 13]]
    end_joint = i64[h[o + 14] : h[o + 14] + h[o + 15]]
    body_group = i64[h[o + 16] : h[o + 16] + h[o + 17]]
    group_on = i64[h[o + 18] : h[o + 18] + h[o + 19]]
    o += 20
    nj, M = len(parent), len(end_joint) // 2
    R0 = f64[h[o] : h[o] + h[o + 1]].reshape((nj, 3, 3))
    p0 = f64[h[o + 2] : h[o + 2] + h[o + 3]].reshape((nj, 3))
    axis = f64[h[o + 4] : h[o + 4] + h[o + 5]].reshape((nj, 3))
    ends = f64[h[o + 6] : h[o + 6] + h[o + 7]].reshape((2 * M, 3))
    capsule_radius = f64[h[o + 8] : h[o + 8] + h[o + 9]]
    lower = f64[h[o + 10] : h[o + 10] + h[o + 11]]
    upper = f64[h[o + 12] : h[o + 12] + h[o + 13]]
    return (weights, in_center, in_scale, out_up, out_low, group_R, group_p, layers, nets, self_plan, self_joints,
            group_net, group_joints, group_nj, parent, q_index, end_joint, body_group, R0, p0, axis, ends,
            capsule_radius, lower, upper, col_off, group_on, dof, h[1])


@numba.njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _forward(weights, layers, nets, in_center, in_scale, out_up, out_low, k, x, buf, y):
    """Net ``k`` on the raw input rows ``x`` ``(R, d_in)``: signed distances (m) into ``y`` ``(R, d_out)``;
    every layer's activations stay in ``buf`` (row-major ``(R, width)`` blocks, input first) for
    :func:`_backward` (float32; one BLAS product a layer for batches, :func:`_layer_row` per row for
    a few rows, on 1-D slices: a numba reshape costs ~40 ns, a slice ~2)."""
    first, n_layers, io_in, io_out = nets[k, 0], nets[k, 1], nets[k, 2], nets[k, 3]
    R, a = x.shape
    for r in range(R):
        for i in range(a):
            buf[r * a + i] = (x[r, i] - in_center[io_in + i]) * in_scale[io_in + i]
    h0, off, o = 0, R * a, a
    for l in range(n_layers):
        w0, b0, a, o, t0 = layers[first + l, 0], layers[first + l, 1], layers[first + l, 2], layers[first + l, 3], \
            layers[first + l, 4]
        relu = l < n_layers - 1
        if R > _INLINE_ROWS:
            bias = weights[b0 : b0 + o]
            out = buf[off : off + R * o].reshape((R, o))
            np.dot(buf[h0 : h0 + R * a].reshape((R, a)), weights[w0 : w0 + a * o].reshape((a, o)), out)
            for r in range(R):
                row = out[r]
                for j in range(o):
                    v = row[j] + bias[j]
                    row[j] = max(v, np.float32(0.0)) if relu else v
        else:
            for r in range(R):
                _layer_row(weights, w0, t0, b0, a, o, buf, h0 + r * a, off + r * o, relu)
        h0 = off
        off += R * o
    for r in range(R):
        for j in range(o):
            v = buf[h0 + r * o + j]
            y[r, j] = v * out_up[io_out + j] if v >= 0.0 else v * out_low[io_out + j]


#: up to this many rows a layer's product is an inline loop: a BLAS call costs ~1 µs, which for one
#: state's small pair networks (40 products) is more than their arithmetic
_INLINE_ROWS = 8


_U = numba.uint64


@numba.njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _layer_row(weights, w0, t0, b0, a, o, buf, h, out, relu):
    """One row of a layer in place in ``buf``: ``buf[out : out + o] = max(buf[h : h + a] @ W + bias, 0)``
    (or without the ReLU), float32, W ``(a, o)`` row-major at ``weights[w0:]``, its transpose at
    ``weights[t0:]``, the bias at ``weights[b0:]``. Offsets, not array views: a view costs a reference
    count and a struct per layer (~1 µs a network at one state), and unsigned indices let LLVM
    vectorise (a signed index keeps numba's negative-index check in the loop). Few inputs (the first
    layers: 3-8 joints and coordinates): axpys over W's rows; else dot products with Wt's rows, four
    outputs at a time (each load of the input feeds four FMAs): 15-22 GMAC/s on this project's CPUs
    against 6-13 for axpys at 32-320 inputs, and 2-4x slower at 4-8 inputs."""
    w0, t0, b0, a, o, h, out = _U(w0), _U(t0), _U(b0), _U(a), _U(o), _U(h), _U(out)
    if a < _U(16):
        for j in range(o):
            buf[out + _U(j)] = weights[b0 + _U(j)]
        for i in range(a):
            v = buf[h + _U(i)]
            w = w0 + _U(i) * o
            for j in range(o):
                buf[out + _U(j)] += v * weights[w + _U(j)]
    else:
        j = _U(0)
        while j + _U(4) <= o:
            r0 = t0 + j * a
            r1, r2, r3 = r0 + a, r0 + _U(2) * a, r0 + _U(3) * a
            a0 = a1 = a2 = a3 = np.float32(0.0)
            for i in range(a):
                i = _U(i)
                v = buf[h + i]
                a0 += weights[r0 + i] * v
                a1 += weights[r1 + i] * v
                a2 += weights[r2 + i] * v
                a3 += weights[r3 + i] * v
            buf[out + j] = a0 + weights[b0 + j]
            buf[out + j + _U(1)] = a1 + weights[b0 + j + _U(1)]
            buf[out + j + _U(2)] = a2 + weights[b0 + j + _U(2)]
            buf[out + j + _U(3)] = a3 + weights[b0 + j + _U(3)]
            j += _U(4)
        while j < o:
            r0 = t0 + j * a
            acc = np.float32(0.0)
            for i in range(a):
                acc += weights[r0 + _U(i)] * buf[h + _U(i)]
            buf[out + j] = acc + weights[b0 + j]
            j += _U(1)
    if relu:
        for j in range(o):
            buf[out + _U(j)] = max(buf[out + _U(j)], np.float32(0.0))


@numba.njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _dot_t(g, W, a):
    """g @ W.T (float32) with ``W`` the flat ``(a, o)`` weights: ``(n, o) -> (n, a)``; BLAS for
    batches, inline dot products over W's rows for a few rows."""
    n, o = g.shape
    if n > _INLINE_ROWS:
        return np.dot(g, W.reshape((a, o)).T)
    out = np.empty((n, a), np.float32)
    for r in range(n):
        gr = g[r]
        for i in range(a):
            w = W[i * o : (i + 1) * o]
            acc = np.float32(0.0)
            for j in range(o):
                acc += gr[j] * w[j]
            out[r, i] = acc
    return out


@numba.njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _backward(weights, layers, nets, in_scale, out_up, out_low, k, rows, col, buf, R):
    """∂d[rows[i], col[i]]/∂x ``(len(rows), d_in)`` (raw inputs) of net ``k``, from the activations
    :func:`_forward` left in ``buf`` for its ``R`` rows: back-propagated by hand through the ReLU masks."""
    first, n_layers, io_in, io_out = nets[k, 0], nets[k, 1], nets[k, 2], nets[k, 3]
    offs = np.empty(n_layers + 1, np.int64)  # where each layer's output starts in buf
    offs[0] = R * layers[first, 2]
    for l in range(n_layers):
        offs[l + 1] = offs[l] + R * layers[first + l, 3]
    last = layers[first + n_layers - 1]
    n_h, n_out, w_last = last[2], last[3], last[0]
    y0 = offs[n_layers - 1]  # the last layer's output, (R, n_out)
    n = len(rows)
    g = np.empty((n, n_h), np.float32)
    for r in range(n):
        c = col[r]
        s = out_up[io_out + c] if buf[y0 + rows[r] * n_out + c] >= 0.0 else out_low[io_out + c]
        for i in range(n_h):
            g[r, i] = weights[w_last + i * n_out + c] * s
    for l in range(n_layers - 2, -1, -1):
        a, o = layers[first + l, 2], layers[first + l, 3]
        act = offs[l]  # this layer's ReLU output, (R, o)
        for r in range(n):
            base = act + rows[r] * o
            for j in range(o):
                if buf[base + j] <= 0.0:
                    g[r, j] = np.float32(0.0)
        w0 = layers[first + l, 0]
        g = _dot_t(g, weights[w0 : w0 + a * o], a)
    for r in range(n):
        for i in range(g.shape[1]):
            g[r, i] *= in_scale[io_in + i]
    return g


@numba.njit(cache=True, nogil=True)
def _row_argmin(y, out):
    """Each row's first smallest column of ``y`` ``(R, C)`` into ``out`` ``(R,)``."""
    for r in range(y.shape[0]):
        c = 0
        for j in range(y.shape[1]):
            if y[r, j] < y[r, c]:
                c = j
        out[r] = c


@numba.njit(cache=True, nogil=True)
def _first_min(a, below):
    """The first smallest entry of ``a`` ``(N, G)`` (flat order) if below ``below``: ``(value, n, g)``,
    else ``(below, -1, -1)``."""
    best, bn, bg = below, -1, -1
    for n in range(a.shape[0]):
        for g in range(a.shape[1]):
            if a[n, g] < best:
                best, bn, bg = a[n, g], n, g
    return best, bn, bg


@numba.njit(cache=True, nogil=True)
def _group_inputs(q, x, group_joints, group_nj, group_R, group_p, gg, inp):
    """One object-network input row: ``[q_group, R^T (x - p)]`` of group ``gg`` (float32)."""
    nj = group_nj[gg]
    for i in range(nj):
        inp[i] = q[group_joints[gg, i]]
    for a in range(3):
        acc = np.float32(0.0)
        for m in range(3):
            acc += group_R[gg, m, a] * (np.float32(x[m]) - group_p[gg, m])
        inp[nj + a] = acc


@numba.njit(cache=True, nogil=True)
def _buffer_size(layers, nets, k, R):
    first, n_layers = nets[k, 0], nets[k, 1]
    n = layers[first, 2]
    for l in range(n_layers):
        n += layers[first + l, 3]
    return R * n


@numba.njit(cache=True, nogil=True)
def _eval_rows(weights, layers, nets, in_center, in_scale, out_up, out_low, group_net, group_joints, group_nj,
               group_R, group_p, Q, X, radii, sel, dp):
    """The point rows ``sel`` ``(B, N, G)``: their group networks' smallest output minus the radius
    into ``dp``, each object network once on all of its selected rows."""
    B, N, G = sel.shape
    count = np.zeros(len(nets), np.int64)  # selected rows per network
    flat = sel.reshape(B * N * G)
    picked = np.empty(B * N * G, np.int64)  # the selected entries' flat indices: one pass over sel, not one per network
    t = 0
    for i in range(B * N * G):
        if flat[i]:
            picked[t] = i
            count[group_net[i % G]] += 1
            t += 1
    picked = picked[:t]
    for k in range(len(nets)):
        R = count[k]
        if R == 0:
            continue
        inp = np.empty((R, layers[nets[k, 0], 2]), np.float32)
        rows = np.empty((R, 3), np.int64)
        r = 0
        for i in picked:
            b, rest = divmod(i, N * G)
            n, gg = divmod(rest, G)
            if group_net[gg] == k:
                xb = 0 if X.shape[0] == 1 else b
                _group_inputs(Q[b], X[xb, n], group_joints, group_nj, group_R, group_p, gg, inp[r])
                rows[r, 0], rows[r, 1], rows[r, 2] = b, n, gg
                r += 1
        y = np.empty((R, layers[nets[k, 0] + nets[k, 1] - 1, 3]), np.float32)
        kbuf = np.empty(_buffer_size(layers, nets, k, R), np.float32)
        _forward(weights, layers, nets, in_center, in_scale, out_up, out_low, k, inp, kbuf, y)
        for r in range(R):
            v = y[r, 0]
            for j in range(1, y.shape[1]):
                v = min(v, y[r, j])
            dp[rows[r, 0], rows[r, 1], rows[r, 2]] = v - np.float32(radii[rows[r, 1]])


@numba.njit(cache=True, nogil=True)
def _check_inputs(Q64, X, radii, has_radii, lower, upper, tol):
    """0, or the first problem found: :data:`BAD_Q`, :data:`OUTSIDE_LIMITS`, :data:`BAD_X`, :data:`BAD_RADII`."""
    for b in range(Q64.shape[0]):
        for i in range(Q64.shape[1]):
            v = Q64[b, i]
            if not np.isfinite(v):
                return 1
    for b in range(Q64.shape[0]):
        for i in range(Q64.shape[1]):
            v = Q64[b, i]
            if v < lower[i] - tol or v > upper[i] + tol:
                return 2
    for b in range(X.shape[0]):
        for n in range(X.shape[1]):
            for a in range(3):
                if not np.isfinite(X[b, n, a]):
                    return 3
    if has_radii:
        for n in range(len(radii)):
            if not (np.isfinite(radii[n]) and radii[n] >= 0.0):
                return 4
    return 0


@numba.njit(cache=True, nogil=True)
def _field(f32, i64, f64, header, Q64, X, radii_in, has_radii, grad, prune, tol, stop, d_out, gq_out, gx_out):
    (weights, in_center, in_scale, out_up, out_low, group_R, group_p, layers, nets, self_plan, self_joints,
     group_net, group_joints, group_nj, parent, q_index, end_joint, body_group, R0, p0, axis, ends,
     capsule_radius, lower, upper, col_off, group_on, _, max_width) = _unpack(f32, i64, f64, header)
    status = _check_inputs(Q64, X, radii_in, has_radii, lower, upper, tol)
    if status:
        return status
    B, dof = Q64.shape
    Q = Q64.astype(np.float32)
    N = X.shape[1]
    radii = radii_in if has_radii else np.zeros(N)
    G = len(group_net)
    K = len(nets)
    # the self networks (one, or one per group pair) on every state at once; their activations stay
    # in buf (net s from buf_at[s]) for the gradient
    S = len(self_plan)
    C = self_plan[S - 1, 2] + self_plan[S - 1, 3]
    ys = np.empty((B, C), np.float32)
    buf_at = np.zeros(S + 1, np.int64)
    for s in range(S):
        buf_at[s + 1] = buf_at[s] + _buffer_size(layers, nets, s, B)
    buf = np.empty(buf_at[S], np.float32)
    # a decision query (stop finite: is d > stop?) ends a state's work at its first value <= stop
    early = stop < np.inf
    decided = np.zeros(B, np.bool_)
    n_decided = 0
    for s in range(S):
        j0, nj, c0, nc = self_plan[s, 0], self_plan[s, 1], self_plan[s, 2], self_plan[s, 3]
        if n_decided == B:  # every state decided: the other pairs cannot change the answer
            for b in range(B):
                for c in range(nc):
                    ys[b, c0 + c] = np.inf
            continue
        inp = np.empty((B, nj), np.float32)
        for b in range(B):
            for i in range(nj):
                inp[b, i] = Q[b, self_joints[j0 + i]]
        y = np.empty((B, nc), np.float32)
        _forward(weights, layers, nets, in_center, in_scale, out_up, out_low, s, inp, buf[buf_at[s] : buf_at[s + 1]], y)
        for b in range(B):
            for c in range(nc):
                v = y[b, c] + col_off[c0 + c]  # +inf: a pair left out
                ys[b, c0 + c] = v
                if early and v <= stop and not decided[b]:
                    decided[b] = True
                    n_decided += 1
    col = np.empty(B, np.int64)
    _row_argmin(ys, col)
    d_self = np.empty(B, np.float32)
    for b in range(B):
        d_self[b] = ys[b, col[b]]
        d_out[b] = d_self[b]
    if grad:  # each state through the network of its smallest column only
        for s in range(S):
            j0, nj, c0, nc = self_plan[s, 0], self_plan[s, 1], self_plan[s, 2], self_plan[s, 3]
            n = 0
            for b in range(B):
                if c0 <= col[b] < c0 + nc:
                    n += 1
            if n == 0:
                continue
            rows, cs = np.empty(n, np.int64), np.empty(n, np.int64)
            n = 0
            for b in range(B):
                if c0 <= col[b] < c0 + nc:
                    rows[n], cs[n] = b, col[b] - c0
                    n += 1
            gs = _backward(weights, layers, nets, in_scale, out_up, out_low, s, rows, cs,
                           buf[buf_at[s] : buf_at[s + 1]], B)
            for r in range(n):
                for i in range(nj):
                    gq_out[rows[r], self_joints[j0 + i]] = gs[r, i]
    if N == 0:
        return 0
    # point rows (state, point, group) are evaluated where their exact sphere bound is below the
    # state's best value so far: first the row with the smallest bound (if below d_self), then the
    # rows whose bound is below min(d_self, that row's value)
    dp = np.full((B, N, G), np.inf, np.float32)
    if not prune:
        every = np.empty((B, N, G), np.bool_)
        for gg in range(G):
            every[:, :, gg] = group_on[gg] != 0
        _eval_rows(weights, layers, nets, in_center, in_scale, out_up, out_low, group_net, group_joints, group_nj,
                   group_R, group_p, Q, X, radii, every, dp)
    else:
        cut = np.empty(B)  # bounds at or above this cannot select a row (decided states: none)
        for b in range(B):
            cut[b] = -np.inf if decided[b] else min(np.float64(d_self[b]), stop)
        lb = capsule_point_bounds(Q64, X, radii, parent, R0, p0, axis, q_index, end_joint, ends, capsule_radius,
                           body_group, G, cut, group_on)
        sel = np.zeros((B, N, G), np.bool_)
        n_sel = 0
        for b in range(B):  # phase 1: each state's row of smallest bound
            if decided[b]:
                continue
            low, bn, bg = _first_min(lb[b], np.float64(d_self[b]))
            if bn >= 0 and low <= stop:
                sel[b, bn, bg] = True
                n_sel += 1
        if n_sel:
            _eval_rows(weights, layers, nets, in_center, in_scale, out_up, out_low, group_net, group_joints,
                       group_nj, group_R, group_p, Q, X, radii, sel, dp)
        n_sel = 0
        for b in range(B):  # phase 2: the rows that can still be below the state's best (and stop)
            thr = d_self[b]
            for n in range(N):
                for gg in range(G):
                    thr = min(thr, dp[b, n, gg])
            if decided[b] or (early and thr <= stop):
                for n in range(N):
                    for gg in range(G):
                        sel[b, n, gg] = False
                continue
            for n in range(N):
                for gg in range(G):
                    e = lb[b, n, gg] < thr and lb[b, n, gg] <= stop and dp[b, n, gg] == np.inf
                    sel[b, n, gg] = e
                    n_sel += e
        if n_sel:
            _eval_rows(weights, layers, nets, in_center, in_scale, out_up, out_low, group_net, group_joints,
                       group_nj, group_R, group_p, Q, X, radii, sel, dp)
    win_n = np.full(B, -1, np.int64)
    win_g = np.zeros(B, np.int64)
    for b in range(B):  # the first smallest point row (flat (n, g) order), if below d_self
        best, bn, bg = _first_min(dp[b], d_self[b])
        if bn >= 0:
            d_out[b] = best
            win_n[b], win_g[b] = bn, bg
    if not grad:
        return 0
    for k in range(S, K):  # gradients of the winning point rows, per network
        R = 0
        for b in range(B):
            if win_n[b] >= 0 and group_net[win_g[b]] == k:
                R += 1
        if R == 0:
            continue
        d_in = layers[nets[k, 0], 2]
        inp = np.empty((R, d_in), np.float32)
        who = np.empty(R, np.int64)
        r = 0
        for b in range(B):
            if win_n[b] >= 0 and group_net[win_g[b]] == k:
                xb = 0 if X.shape[0] == 1 else b
                _group_inputs(Q[b], X[xb, win_n[b]], group_joints, group_nj, group_R, group_p, win_g[b], inp[r])
                who[r] = b
                r += 1
        y = np.empty((R, layers[nets[k, 0] + nets[k, 1] - 1, 3]), np.float32)
        kbuf = np.empty(_buffer_size(layers, nets, k, R), np.float32)
        _forward(weights, layers, nets, in_center, in_scale, out_up, out_low, k, inp, kbuf, y)
        colk = np.empty(R, np.int64)
        _row_argmin(y, colk)
        gi = _backward(weights, layers, nets, in_scale, out_up, out_low, k, np.arange(R), colk, kbuf, R)
        for r in range(R):
            b, gg, n = who[r], win_g[who[r]], win_n[who[r]]
            nj = group_nj[gg]
            for i in range(dof):
                gq_out[b, i] = 0.0
            for i in range(nj):
                gq_out[b, group_joints[gg, i]] = gi[r, i]
            for a in range(3):  # ∂d/∂x = R ∂d/∂x_base
                acc = 0.0
                for m in range(3):
                    acc += group_R[gg, a, m] * gi[r, nj + m]
                gx_out[b, n, a] = acc
    return 0
