"""Fully connected ReLU networks with the paper's input and output normalisation built in.

A :class:`DistanceNet` maps raw inputs (radians, metres) to raw signed distances (metres):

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

__all__ = ["DistanceNet", "output_bounds"]


class DistanceNet(nn.Module):
    """``(.., d_in)`` raw inputs -> ``(.., d_out)`` signed distances (m).

    Parameters
    ----------
    in_lower, in_upper : (d_in,) input bounds mapped to -1 and +1
    out_up, out_low : (d_out,) positive scales of the positive and negative distances (m)
    hidden : hidden layer widths
    """

    def __init__(self, in_lower, in_upper, out_up, out_low, hidden: list[int]):
        super().__init__()
        in_lower, in_upper = torch.as_tensor(in_lower, dtype=torch.float32), torch.as_tensor(in_upper, dtype=torch.float32)
        self.register_buffer("in_center", (in_upper + in_lower) / 2)
        self.register_buffer("in_scale", 2.0 / (in_upper - in_lower))
        self.register_buffer("out_up", torch.as_tensor(out_up, dtype=torch.float32))
        self.register_buffer("out_low", torch.as_tensor(out_low, dtype=torch.float32))
        sizes = [len(in_lower), *hidden, len(out_up)]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]  # in place: no extra activation copies
        self.mlp = nn.Sequential(*layers[:-1])
        self.hidden = list(hidden)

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
            parts = [self.value_and_input_grad(x[s : s + self.chunk_rows],
                                               None if select is None else select[s : s + self.chunk_rows])
                     for s in range(0, len(x), self.chunk_rows)]
            return tuple(torch.cat(t) for t in zip(*parts))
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
