"""The paper's weighted loss (its Table II), as written.

Each element's squared error ``(t - p)^2`` of normalised distances is weighted by where the truth
``t`` and the prediction ``p`` fall among ``<= 0`` (collision), ``(0, 0.5]`` (near) and ``> 0.5`` (far):

======================  ========  ============  ========
truth \\ prediction      p <= 0    0 < p <= 0.5   p > 0.5
======================  ========  ============  ========
t <= 0                   w1        w2             w2
0 < t <= 0.5             w3        1              1
t > 0.5                  w3        1              w1
======================  ========  ============  ========

So a collision predicted free (the unsafe false positive) costs ``w2``, a free state predicted in
collision ``w3``, and both-in-collision or both-far only ``w1``. (The authors' public code computes
these masks but then does not use them; this implementation applies them.)
"""
from __future__ import annotations

import torch

__all__ = ["weight_table", "weighted_loss"]


def weight_table(w=(0.1, 6.0, 4.0)) -> torch.Tensor:
    w1, w2, w3 = (float(x) for x in w)
    return torch.tensor([[w1, w2, w2], [w3, 1.0, 1.0], [w3, 1.0, w1]])


def _bin(x: torch.Tensor) -> torch.Tensor:
    return (x > 0).long() + (x > 0.5).long()


def weighted_loss(pred: torch.Tensor, target: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
    """Mean of ``W[bin(target), bin(pred)] * (target - pred)^2`` over all elements (normalised units)."""
    with torch.no_grad():
        w = table.to(pred.device)[_bin(target), _bin(pred)]
    return (w * (target - pred) ** 2).mean()
