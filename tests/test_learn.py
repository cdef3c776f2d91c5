"""Networks, normalisation and the paper's weighted loss (no full training here)."""
import numpy as np
import pytest
import torch

from ompl_handnet.learn.loss import weight_table, weighted_loss
from ompl_handnet.learn.networks import DistanceNet, output_bounds


def test_weight_table_is_the_papers_table_ii():
    W = weight_table((0.1, 6.0, 4.0))
    # rows: truth <= 0, (0, 0.5], > 0.5; columns: prediction likewise
    np.testing.assert_allclose(W.numpy(), [[0.1, 6, 6], [4, 1, 1], [4, 1, 0.1]])


@pytest.mark.parametrize(
    "t, p, w",
    [
        (-0.2, -0.1, 0.1),  # both in collision
        (-0.2, 0.3, 6.0),  # collision predicted free: the unsafe false positive
        (-0.2, 0.8, 6.0),
        (0.3, -0.1, 4.0),  # free predicted in collision
        (0.8, -0.1, 4.0),
        (0.3, 0.4, 1.0),
        (0.8, 0.4, 1.0),
        (0.8, 0.9, 0.1),  # both far
        (0.0, 0.0, 0.1),  # the boundary counts as collision
    ],
)
def test_weighted_loss_uses_the_masks(t, p, w):
    loss = weighted_loss(torch.tensor([[p]]), torch.tensor([[t]]), weight_table((0.1, 6.0, 4.0)))
    assert float(loss) == pytest.approx(w * (t - p) ** 2)


def test_normalisation_round_trip_and_gradients():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    net = DistanceNet(lo, hi, [0.05, 0.1], [0.01, 0.02], [8]).double()
    d = torch.tensor([[0.025, -0.01], [-0.005, 0.2]], dtype=torch.float64)
    y = net.normalise_targets(d)
    np.testing.assert_allclose(y.numpy(), [[0.5, -0.5], [-0.5, 2.0]])
    np.testing.assert_allclose(net.denormalise(y).numpy(), d.numpy())  # buffers only: no grad
    np.testing.assert_allclose(net.normalise_inputs(torch.tensor([[1.0, 0.0]], dtype=torch.float64)).numpy(), [[1, -1]])
    # gradient w.r.t. raw inputs includes the 2 / (hi - lo) factor (the authors' code dropped it)
    x = torch.tensor([[0.3, 1.2]], dtype=torch.float64, requires_grad=True)
    g, = torch.autograd.grad(net(x).sum(), x)
    eps = 1e-6
    fd = [(net(x.detach() + eps * e).sum() - net(x.detach() - eps * e).sum()) / (2 * eps)
          for e in torch.eye(2, dtype=torch.float64)[:, None, :]]
    np.testing.assert_allclose(g[0].numpy(), torch.stack(fd).detach().numpy(), rtol=1e-6)


def test_output_bounds():
    rng = np.random.default_rng(0)
    t = np.c_[rng.uniform(-0.01, 0.1, 10000), rng.uniform(0.001, 0.05, 10000)]
    up, low = output_bounds(t)
    assert up[0] == pytest.approx(0.099, abs=0.002) and low[0] == pytest.approx(0.0099, abs=0.001)
    assert low[1] == 1e-3  # no negatives: the floor
