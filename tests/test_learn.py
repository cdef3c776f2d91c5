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


def test_metrics_are_rates_within_each_class():
    """The paper's definitions: FP among the colliding, FN among the free; balanced accuracy their mean."""
    from ompl_handnet.learn.evaluate import calibrated_margin
    from ompl_handnet.learn.train import classification_metrics

    true = np.array([-1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])[:, None] * 1e-3  # 4 colliding
    pred = true.copy()
    pred[0] = 2e-3  # one colliding sample predicted free (at 2 mm)
    pred[4:7] = -1e-3  # three free ones predicted colliding
    m = classification_metrics(pred, true)
    assert m["fp"] == 1 / 4 and m["fn"] == 3 / 8 and m["n_colliding"] == 4
    assert m["balanced_accuracy"] == 1 - (1 / 4 + 3 / 8) / 2 and m["accuracy"] == 8 / 12
    assert m["fp_share"] == 1 / 12 and m["fn_share"] == 3 / 12
    assert classification_metrics(pred, true, 0.003)["fp"] == 0.0  # the margin removes the 2 mm FP
    assert calibrated_margin(pred.min(1), true.min(1), 0.0) == 2e-3  # FP rate 0 from 2 mm on
    assert calibrated_margin(pred.min(1), true.min(1), 0.25) == 0.0  # one in four allowed


def test_evaluation_table_states_the_definitions(gt):
    from ompl_handnet.data import Dataset
    from ompl_handnet.learn.evaluate import PAPER, evaluate_component, evaluation_markdown
    from ompl_handnet.learn.model import DistanceModel

    model = DistanceModel.load("allegro_left")
    q = model.hand.sample(64, np.random.default_rng(0))
    data = Dataset(q, gt.self_distances(q), {"spec": {"kind": "self", "balance": None}})
    r = evaluate_component(model, "self", data)
    assert 0 <= r["fp"] <= 1 and sum(b["n"] for b in r["min_error_bins"]) <= 64
    text = evaluation_markdown({"hand": "allegro_left", "results": {"self@uniform": r}, "paper": PAPER,
                                "safety_margin": r["margin_fp_1e-4"]})
    assert "within its class" in text and "| self (ours) | uniform | 64 |" in text


@pytest.mark.parametrize("architecture", ["pairs", "mlp"])
def test_train_a_self_network_and_export_it_beside_the_shipped_ones(gt, tmp_path, architecture):
    """train_net writes a component of either architecture; assemble fills the missing ones from a base."""
    from ompl_handnet.data import Dataset
    from ompl_handnet.learn.components import assemble
    from ompl_handnet.learn.model import DistanceModel
    from ompl_handnet.learn.networks import PairNet
    from ompl_handnet.learn.train import TrainConfig, train_net

    base = DistanceModel.load("allegro_left")
    hand = base.hand
    q = hand.sample(256, np.random.default_rng(1))
    meta = {"spec": {"kind": "self", "balance": None}, "geometry_hash": base.metadata["geometry_hash"]}
    cfg = TrainConfig(hidden=[8, 8], epochs=1, batch_size=64, architecture=architecture)
    net, report = train_net(Dataset(q, gt.self_distances(q), meta), cfg, hand, tmp_path, "self", progress=False)
    assert isinstance(net, PairNet) == (architecture == "pairs")
    if architecture == "pairs":  # each pair's network sees exactly its two groups' joints
        assert net.pair_joints == [list(np.r_[hand.group_joints[a], hand.group_joints[b]]) for a, b in hand.group_pairs]
    model = assemble(hand, tmp_path, base)
    assert type(model.networks["self"]) is type(net)
    assert model.networks["object.thumb"] is base.networks["object.thumb"]
    assert model.metadata["training"]["object.thumb"] == base.metadata["training"]["object.thumb"]
    assert model.metadata["training"]["self"]["config"]["architecture"] == architecture
    with pytest.raises(ValueError, match="component 'object.palm'"):
        assemble(hand, tmp_path)  # no base: every component must be in the folder
    with pytest.raises(ValueError, match="'pairs' architecture is for self-collision"):
        train_net(Dataset(q[:, :7], np.zeros((256, 5)), {"spec": {"kind": "object"}, "group": "thumb"}),
                  TrainConfig(architecture="pairs"), hand, progress=False)


def test_evaluation_table_reports_a_baseline_self_network():
    """``evaluate --baseline``: the other file's self rows follow the model's, named by architecture."""
    from ompl_handnet.learn.evaluate import PAPER, evaluation_markdown

    r = {"n": 10, "collision_fraction": 0.5, "balanced_accuracy": 0.99, "accuracy": 0.99, "fp": 0.01, "fn": 0.01,
         "fp_3mm": 0.0, "fn_3mm": 0.1, "fp_5mm": 0.0, "fn_5mm": 0.2, "margin_fp_1e-4": 0.002, "min_mae_mm": 0.4,
         "min_std_mm": 0.5, "mae_mm": 0.3, "std_mm": 0.4, "min_error_bins": [],
         "dataset": {"kind": "self", "balance": 0.5}}
    pairs = {"d_in": 16, "d_out": 10, "hidden": [96, 64, 32], "kind": "pairs", "pair_joints": [[0]] * 10}
    mlp = {"d_in": 16, "d_out": 10, "hidden": [350, 175, 90]}
    text = evaluation_markdown({"hand": "allegro_left", "results": {"self": r, "object.palm": r}, "paper": PAPER,
                                "safety_margin": 0.002, "self_architecture": pairs,
                                "baseline": {"weights": "old.safetensors", "self": mlp, "results": {"self": r}}})
    rows = [line.split(" | ")[0] for line in text.splitlines() if line.startswith("| self") or line.startswith("| object")]
    assert rows[:4] == ["| self, one network per group pair (10 x 96-64-32) (ours)", "| self (paper)",
                        "| self, one network (350-175-90, the paper's architecture) (baseline: old.safetensors)",
                        "| object.palm (ours)"]
