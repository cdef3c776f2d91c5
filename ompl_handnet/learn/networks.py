"""Fully connected ReLU networks with the paper's input and output normalisation built in.

A :class:`DistanceNet` (one MLP) or a :class:`PairNet` (one small MLP per group pair, for the
self-collision distances) maps raw inputs (radians, metres) to raw signed distances (metres):

- inputs are scaled to [-1, 1] by fixed bounds (joint limits; for points, the box the training
  points were drawn in);
- the network predicts normalised distances ``d / up`` for ``d >= 0`` and ``d / low`` for ``d < 0``
  (``up``, ``low`` > 0 per column, set empirically from the training data, as in the paper's
  pre-processing), which :meth:`DistanceNet.forward` maps back to metres.

Both maps are affine (piecewise for the output), so gradients with respect to the raw inputs come
out of autograd with every chain-rule factor included.
"""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["DistanceNet", "PairNet", "architecture", "network_from_architecture", "output_bounds"]


class _Scaled(nn.Module):
    """The normalisation both network kinds share: raw inputs -> [-1, 1], normalised <-> raw distances,
    and :meth:`forward` in cache-sized chunks around the subclass's :meth:`forward_normalised`."""

    def __init__(self, in_lower, in_upper, out_up, out_low):
        super().__init__()
        in_lower, in_upper = torch.as_tensor(in_lower, dtype=torch.float32), torch.as_tensor(in_upper, dtype=torch.float32)
        self.register_buffer("in_center", (in_upper + in_lower) / 2)
        self.register_buffer("in_scale", 2.0 / (in_upper - in_lower))
        self.register_buffer("out_up", torch.as_tensor(out_up, dtype=torch.float32))
        self.register_buffer("out_low", torch.as_tensor(out_low, dtype=torch.float32))

    @property
    def d_in(self) -> int:
        return self.in_center.numel()

    @property
    def d_out(self) -> int:
        return self.out_up.numel()

    def normalise_inputs(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.in_center) * self.in_scale

    def normalise_targets(self, d: torch.Tensor) -> torch.Tensor:
        return torch.where(d >= 0, d / self.out_up, d / self.out_low)

    def denormalise(self, y: torch.Tensor) -> torch.Tensor:
        return torch.where(y >= 0, y * self.out_up, y * self.out_low)

    def forward_normalised(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    #: rows per chunk in :meth:`forward`: large batches are evaluated in cache-sized pieces
    #: (measured 2x faster in bfloat16 on this project's CPUs; docs/models.md)
    chunk_rows = 8192

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw inputs ``(..., d_in)`` -> signed distances ``(..., d_out)`` (m)."""
        lead = x.shape[:-1]
        flat = x.reshape(-1, x.shape[-1])
        if len(flat) <= self.chunk_rows:
            return self.denormalise(self.forward_normalised(flat)).reshape(*lead, -1)
        out = torch.cat([self.denormalise(self.forward_normalised(flat[s : s + self.chunk_rows]))
                         for s in range(0, len(flat), self.chunk_rows)])
        return out.reshape(*lead, -1)

    def _chunked_grad(self, x, select):
        """:meth:`value_and_input_grad` of a batch larger than :attr:`chunk_rows`, chunk by chunk."""
        parts = [self.value_and_input_grad(x[s : s + self.chunk_rows],
                                           None if select is None else select[s : s + self.chunk_rows])
                 for s in range(0, len(x), self.chunk_rows)]
        return tuple(torch.cat(t) for t in zip(*parts))


class DistanceNet(_Scaled):
    """``(.., d_in)`` raw inputs -> ``(.., d_out)`` signed distances (m).

    Parameters
    ----------
    in_lower, in_upper : (d_in,) input bounds mapped to -1 and +1
    out_up, out_low : (d_out,) positive scales of the positive and negative distances (m)
    hidden : hidden layer widths
    """

    def __init__(self, in_lower, in_upper, out_up, out_low, hidden: list[int]):
        super().__init__(in_lower, in_upper, out_up, out_low)
        sizes = [len(in_lower), *hidden, len(out_up)]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]  # in place: no extra activation copies
        self.mlp = nn.Sequential(*layers[:-1])
        self.hidden = list(hidden)

    def forward_normalised(self, x: torch.Tensor) -> torch.Tensor:
        """Raw inputs -> normalised prediction (what the loss sees).

        Normalisation runs in the input's dtype; the layers in their own (bfloat16 weights for fast
        inference: see :meth:`with_layer_dtype`), and the result comes back in the input's dtype."""
        h = self.normalise_inputs(x)
        w = self.mlp[0].weight.dtype
        return self.mlp(h if h.dtype == w else h.to(w)).to(x.dtype)

    def with_layer_dtype(self, dtype: torch.dtype) -> "DistanceNet":
        """A copy whose linear layers are in ``dtype`` (normalisation buffers stay as they are)."""
        import copy

        net = copy.deepcopy(self)
        for m in net.mlp:
            if isinstance(m, nn.Linear):
                m.to(dtype)
        return net

    def value_and_input_grad(self, x: torch.Tensor, select: torch.Tensor | None = None):
        """Distances ``(R, d_out)`` (m), the selected column ``k`` ``(R,)`` (default: each row's
        minimum) and ∂d_k/∂x ``(R, d_in)`` for raw inputs ``x`` ``(R, d_in)``.

        The gradient is back-propagated by hand through the ReLU masks of the same forward pass
        (no autograd graph, no second forward), in chunks like :meth:`forward`.
        """
        if len(x) > self.chunk_rows:
            return self._chunked_grad(x, select)
        lin = [m for m in self.mlp if isinstance(m, nn.Linear)]
        h = self.normalise_inputs(x).to(lin[0].weight.dtype)
        hidden = []
        for layer in lin[:-1]:
            h = layer(h).clamp_min_(0.0)  # ReLU in place; its output doubles as the mask below
            hidden.append(h)
        y = lin[-1](h).to(x.dtype)
        d = self.denormalise(y)
        k = d.argmin(dim=1) if select is None else select
        yk = y.gather(1, k[:, None])
        scale = torch.where(yk >= 0, self.out_up[k][:, None], self.out_low[k][:, None])
        g = lin[-1].weight.index_select(0, k) * scale.to(lin[-1].weight.dtype)  # ∂d_k/∂(last hidden), (R, H)
        for layer, a in zip(reversed(lin[:-1]), reversed(hidden)):
            # through the ReLU (zero where its output is 0: the fused kernel autograd uses), then the layer
            g = torch.ops.aten.threshold_backward(g, a, 0) @ layer.weight
        g = g.to(x.dtype) * self.in_scale
        return d.to(x.dtype), k, g

    def flip_inputs(self, signs) -> "DistanceNet":
        """A copy composed with ``x -> signs * x`` on the raw inputs (``signs`` ``(d_in,)`` of +-1): the
        first layer's columns and the input centre flipped (``(s x - c) k = s (x - s c) k``)."""
        import copy

        s = torch.as_tensor(signs, dtype=self.in_center.dtype)
        out = copy.deepcopy(self)
        with torch.no_grad():
            out.in_center.mul_(s)
            first = next(m for m in out.mlp if isinstance(m, nn.Linear))
            first.weight.mul_(s.to(first.weight.dtype))
        return out


class PairNet(_Scaled):
    """Self-collision distances as one small MLP per group pair, on the joints of its two groups only.

    A pair's distance depends on the joints upstream of its two groups and on nothing else (4 joints
    for the palm and a finger, 8 for two fingers), so each output column gets its own network on
    exactly those inputs: no network has to learn which inputs to ignore, and every network learns a
    4- or 8-D function instead of one 16-D network learning ten of them (held-out figures against the
    paper's single network: docs/models.md). The networks share one shape and run together as one batched product per layer
    (``torch.baddbmm``); inputs of pairs with fewer joints are padded with zeros.

    ``(.., dof)`` raw joint angles (rad) -> ``(.., P)`` signed distances (m), column p = pair p.

    Parameters
    ----------
    in_lower, in_upper : (dof,) joint bounds mapped to -1 and +1
    out_up, out_low : (P,) positive scales of each pair's positive and negative distances (m)
    pair_joints : P sequences of joint indices, each pair's network input (in that order)
    hidden : hidden layer widths of every pair's network
    """

    def __init__(self, in_lower, in_upper, out_up, out_low, pair_joints, hidden: list[int]):
        super().__init__(in_lower, in_upper, out_up, out_low)
        dof, P = self.d_in, self.d_out
        pair_joints = [list(map(int, j)) for j in pair_joints]
        if len(pair_joints) != P:
            raise ValueError(f"{len(pair_joints)} pairs' joints for {P} outputs")
        if any(not j or min(j) < 0 or max(j) >= dof or len(set(j)) != len(j) for j in pair_joints):
            raise ValueError(f"pair joints must be distinct indices in [0, {dof}), got {pair_joints}")
        width = max(len(j) for j in pair_joints)
        # index dof is a zero column appended to the normalised input: the padding
        self.register_buffer("joints", torch.tensor([j + [dof] * (width - len(j)) for j in pair_joints]))
        sizes = [width, *hidden, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):  # nn.Linear's initialisation, per pair
            bound = 1.0 / a ** 0.5
            self.weights.append(nn.Parameter(torch.empty(P, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(P, 1, b).uniform_(-bound, bound)))
        self.hidden = list(hidden)

    @property
    def pair_joints(self) -> list[list[int]]:
        """Each pair's input joints (the padding left out)."""
        return [[j for j in row if j < self.d_in] for row in self.joints.tolist()]

    def pair_layers(self, p: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Pair ``p``'s network as ``(W (n_in, n_out), b (n_out,))`` per layer, its padded inputs removed."""
        n = len(self.pair_joints[p])
        return [(W[p, :n] if l == 0 else W[p], b[p, 0]) for l, (W, b) in enumerate(zip(self.weights, self.biases))]

    def _pair_inputs(self, x: torch.Tensor) -> torch.Tensor:
        """Raw ``(R, dof)`` -> normalised pair inputs ``(P, R, width)`` in the layers' dtype."""
        h = self.normalise_inputs(x)
        h = torch.cat([h, h.new_zeros(len(h), 1)], dim=1)[:, self.joints]  # (R, P, width)
        return h.permute(1, 0, 2).to(self.weights[0].dtype)

    def _layers(self, x: torch.Tensor):
        """Raw inputs ``(R, dof)`` -> normalised prediction ``(R, P)`` and each hidden layer's ReLU
        output ``(P, R, width)`` (the masks :meth:`value_and_input_grad` goes back through)."""
        h = self._pair_inputs(x)
        acts = []
        for W, b in zip(self.weights[:-1], self.biases[:-1]):
            h = torch.baddbmm(b, h, W).clamp_min_(0.0)  # ReLU in place
            acts.append(h)
        return torch.baddbmm(self.biases[-1], h, self.weights[-1])[..., 0].T.to(x.dtype), acts

    def forward_normalised(self, x: torch.Tensor) -> torch.Tensor:
        """Raw inputs ``(R, dof)`` -> normalised prediction ``(R, P)`` (what the loss sees)."""
        return self._layers(x)[0]

    def with_layer_dtype(self, dtype: torch.dtype) -> "PairNet":
        """A copy whose layers are in ``dtype`` (normalisation buffers stay as they are)."""
        import copy

        net = copy.deepcopy(self)
        for t in [*net.weights, *net.biases]:
            t.data = t.data.to(dtype)
        return net

    def value_and_input_grad(self, x: torch.Tensor, select: torch.Tensor | None = None):
        """Distances ``(R, P)`` (m), the selected column ``k`` ``(R,)`` (default: each row's minimum) and
        ∂d_k/∂x ``(R, dof)`` for raw inputs ``x`` ``(R, dof)``: back-propagated by hand through the
        ReLU masks of the same forward pass, each row through its column's network only."""
        if len(x) > self.chunk_rows:
            return self._chunked_grad(x, select)
        y, acts = self._layers(x)  # (R, P); the ReLU outputs double as the masks below
        last = len(self.weights) - 1
        d = self.denormalise(y)
        k = d.argmin(dim=1) if select is None else select
        yk = y.gather(1, k[:, None])[:, 0]
        scale = torch.where(yk >= 0, self.out_up[k], self.out_low[k])
        g_full = x.new_zeros(len(x), self.d_in + 1)
        for p in torch.unique(k).tolist():  # a loop over the networks, not the rows
            rows = torch.nonzero(k == p)[:, 0]
            g = self.weights[last][p, :, 0][None, :] * scale[rows, None].to(self.weights[last].dtype)
            for W, a in zip(reversed(self.weights[:last]), reversed(acts)):
                g = torch.ops.aten.threshold_backward(g, a[p, rows], 0) @ W[p].T
            g_full[rows[:, None], self.joints[p][None, :]] = g.to(x.dtype)  # the padding column collects zeros
        return d, k, g_full[:, : self.d_in] * self.in_scale

    def flip_inputs(self, signs) -> "PairNet":
        """A copy composed with ``q -> signs * q`` (``signs`` ``(dof,)`` of +-1): each pair's first-layer
        rows and the input centre flipped (``(s q - c) k = s (q - s c) k``)."""
        import copy

        s = torch.as_tensor(signs, dtype=self.in_center.dtype)
        out = copy.deepcopy(self)
        with torch.no_grad():
            out.in_center.mul_(s)
            per_input = torch.cat([s, s.new_ones(1)])[self.joints]  # (P, width); the padding keeps +1
            out.weights[0].mul_(per_input[:, :, None].to(out.weights[0].dtype))
        return out


def architecture(net: DistanceNet | PairNet) -> dict:
    """What rebuilds ``net`` before its state dict is loaded (stored in the weights' metadata)."""
    arch = {"d_in": net.d_in, "d_out": net.d_out, "hidden": net.hidden}
    if isinstance(net, PairNet):
        arch.update(kind="pairs", pair_joints=net.pair_joints)
    return arch


def network_from_architecture(arch: dict) -> DistanceNet | PairNet:
    """An untrained network of the shape :func:`architecture` describes (``kind`` absent: an MLP, the
    files written before :class:`PairNet` existed)."""
    import numpy as np

    kind = arch.get("kind", "mlp")
    d_in, d_out = int(arch["d_in"]), int(arch["d_out"])
    bounds = np.zeros(d_in), np.ones(d_in), np.ones(d_out), np.ones(d_out)
    if kind == "mlp":
        return DistanceNet(*bounds, arch["hidden"])
    if kind == "pairs":
        return PairNet(*bounds, arch["pair_joints"], arch["hidden"])
    raise ValueError(f"unknown network kind {kind!r} (mlp or pairs)")


def output_bounds(targets, q: float = 0.99, min_scale: float = 1e-3):
    """Per-column ``(up, low)``: the ``q`` quantile of the positive distances and of the magnitudes of
    the negative ones (at least ``min_scale`` m; columns with few negatives use their extreme)."""
    import numpy as np

    t = np.asarray(targets, dtype=np.float64)
    up, low = np.empty(t.shape[1]), np.empty(t.shape[1])
    for j in range(t.shape[1]):  # once per column at training set-up, not a hot path
        pos, neg = t[t[:, j] > 0, j], -t[t[:, j] < 0, j]
        up[j] = np.quantile(pos, q) if len(pos) else min_scale
        low[j] = np.quantile(neg, q) if len(neg) >= 100 else (neg.max() if len(neg) else min_scale)
    return np.maximum(up, min_scale), np.maximum(low, min_scale)
