"""Training of one distance network (self-collision or one hand-object model).

CPU by default (CUDA when present), seeded, mini-batch AdamW with cosine decay, the paper's weighted
loss, validation each epoch on a split of the training data, best checkpoint kept, and a report
(JSON + PNG of the curves) written next to the weights.
"""
from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data import Dataset
from ..hand import Hand
from .loss import weight_table, weighted_loss
from .networks import DistanceNet, PairNet, architecture, output_bounds

__all__ = ["TrainConfig", "train_net", "classification_metrics", "default_device"]


@dataclass
class TrainConfig:
    """Training settings (defaults: the paper's self-collision net and loss weights)."""

    hidden: list[int] = field(default_factory=lambda: [350, 175, 90])
    #: self networks: "mlp" (one network, the paper's) or "pairs" (:class:`PairNet`: one per group pair)
    architecture: str = "mlp"
    epochs: int = 100
    batch_size: int = 4096
    lr: float = 2e-3
    weight_decay: float = 1e-5
    loss_weights: tuple[float, float, float] = (0.1, 6.0, 4.0)
    val_fraction: float = 0.05
    max_samples: int | None = None  # train on a random subset (searches)
    seed: int = 0
    device: str | None = None  # None: CUDA if available, else CPU


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def classification_metrics(pred: np.ndarray, true: np.ndarray, margin: float = 0.0) -> dict:
    """Collision detection on the minimum over columns, with the paper's definitions. Positive = collision-free.

    ``pred``/``true`` ``(n, k)`` distances (m). A prediction counts as free when its minimum exceeds
    ``margin``. Rates within each class, as the paper: ``fp`` = predicted free among the colliding
    samples (the unsafe error), ``fn`` = predicted colliding among the free ones;
    ``balanced_accuracy`` = 1 - (fp + fn) / 2 (the paper's accuracy, on its balanced test set);
    ``accuracy`` = the fraction of all samples classified right (it depends on the class mix);
    ``fp_share`` / ``fn_share`` = the errors as fractions of all samples.
    """
    p, t = pred.min(axis=1), true.min(axis=1)
    pf, tf = p > margin, t > 0
    n, n_free = len(t), int(tf.sum())
    n_coll = n - n_free
    fp, fn = int((pf & ~tf).sum()), int((~pf & tf).sum())
    fp_rate, fn_rate = fp / max(n_coll, 1), fn / max(n_free, 1)
    return {
        "accuracy": float((pf == tf).mean()) if n else 0.0,
        "balanced_accuracy": float(1.0 - (fp_rate + fn_rate) / 2),
        "fp": float(fp_rate),
        "fn": float(fn_rate),
        "fp_share": float(fp / max(n, 1)),
        "fn_share": float(fn / max(n, 1)),
        "n": int(n),
        "n_colliding": int(n_coll),
    }


def _input_bounds(hand: Hand, dataset: Dataset) -> tuple[np.ndarray, np.ndarray]:
    meta = dataset.metadata
    if meta["spec"]["kind"] == "self":
        return hand.lower.copy(), hand.upper.copy()
    g = meta["group"]
    j = hand.group_joints[g]
    x = dataset.inputs[:, len(j):]
    lo, hi = x.min(axis=0), x.max(axis=0)
    pad = 0.05 * (hi - lo)
    return np.r_[hand.lower[j], lo - pad], np.r_[hand.upper[j], hi + pad]


def train_net(
    dataset: Dataset,
    config: TrainConfig,
    hand: Hand,
    out_dir: str | Path | None = None,
    name: str = "net",
    progress: bool = True,
) -> tuple[DistanceNet | PairNet, dict]:
    """Train a :class:`DistanceNet` (``config.architecture="pairs"``: a :class:`PairNet`) on ``dataset``;
    returns the best net (by validation loss) and a report.

    With ``out_dir``, writes ``<name>.pt`` (state dict of the best net), ``<name>_report.json`` and
    ``<name>_curves.png``.
    """
    from tqdm.auto import tqdm

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = torch.device(config.device) if config.device else default_device()
    n = len(dataset)
    idx = rng.permutation(n)
    if config.max_samples:
        idx = idx[: config.max_samples]
    n_val = max(1, int(len(idx) * config.val_fraction))
    val_idx, tr_idx = idx[:n_val], idx[n_val:]
    X = torch.as_tensor(dataset.inputs, dtype=torch.float32)
    Y = torch.as_tensor(dataset.targets, dtype=torch.float32)
    Xtr, Ytr = X[tr_idx].to(device), Y[tr_idx].to(device)
    Xva, Yva = X[val_idx].to(device), Y[val_idx].to(device)

    lo, hi = _input_bounds(hand, dataset)
    up, low = output_bounds(dataset.targets[tr_idx])
    if config.architecture == "pairs":
        if dataset.metadata["spec"]["kind"] != "self":
            raise ValueError("the 'pairs' architecture is for self-collision data")
        pair_joints = [np.r_[hand.group_joints[a], hand.group_joints[b]] for a, b in hand.group_pairs]
        net = PairNet(lo, hi, up, low, pair_joints, config.hidden).to(device)
    elif config.architecture == "mlp":
        net = DistanceNet(lo, hi, up, low, config.hidden).to(device)
    else:
        raise ValueError(f"unknown architecture {config.architecture!r} (mlp or pairs)")
    table = weight_table(config.loss_weights).to(device)
    Ttr, Tva = net.normalise_targets(Ytr), net.normalise_targets(Yva)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = -(-len(tr_idx) // config.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=config.epochs * steps_per_epoch,
                                                pct_start=0.05, anneal_strategy="cos")
    gen = torch.Generator(device="cpu").manual_seed(config.seed)
    history = []
    best = (np.inf, None, -1)
    t0 = time.time()
    bar = tqdm(range(config.epochs), desc=f"train {name}", unit="epoch", disable=not progress)
    for epoch in bar:
        net.train()
        perm = torch.randperm(len(tr_idx), generator=gen).to(device)
        total = 0.0
        for s in range(0, len(tr_idx), config.batch_size):
            b = perm[s : s + config.batch_size]
            loss = weighted_loss(net.forward_normalised(Xtr[b]), Ttr[b], table)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.detach().item() * len(b)
        net.eval()
        with torch.inference_mode():
            pn = torch.cat([net.forward_normalised(Xva[s : s + 65536]) for s in range(0, len(Xva), 65536)])
            vloss = float(weighted_loss(pn, Tva, table))
            pred = net.denormalise(pn).cpu().numpy()
        true = Yva.cpu().numpy()
        m = classification_metrics(pred, true)
        rec = {"epoch": epoch + 1, "train_loss": total / len(tr_idx), "val_loss": vloss,
               "val_accuracy": m["accuracy"], "val_fp": m["fp"], "val_fn": m["fn"],
               "val_mae_mm": float(np.abs(pred - true).mean() * 1e3), "time_s": time.time() - t0}
        history.append(rec)
        if vloss < best[0]:
            best = (vloss, copy.deepcopy(net.state_dict()), epoch + 1)
        bar.set_postfix(val_loss=f"{vloss:.2e}", acc=f"{m['accuracy']:.4f}", mae_mm=f"{rec['val_mae_mm']:.2f}")
    bar.close()
    net.load_state_dict(best[1])
    net = net.cpu().eval()
    report = {
        "name": name,
        "config": asdict(config),
        "architecture": architecture(net),
        "device": str(device),
        "dataset": {"metadata": dataset.metadata, "n_train": int(len(tr_idx)), "n_val": int(n_val)},
        "best_epoch": best[2],
        "history": history,
        "train_time_s": time.time() - t0,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        torch.save(net.state_dict(), out / f"{name}.pt")
        (out / f"{name}_report.json").write_text(json.dumps(report, indent=1, default=str))
        plot_curves(history, out / f"{name}_curves.png", title=name)
    return net, report


def plot_curves(history: list[dict], path: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(15, 3.8))
    ax[0].semilogy(ep, [h["train_loss"] for h in history], label="train")
    ax[0].semilogy(ep, [h["val_loss"] for h in history], label="validation")
    ax[0].set(xlabel="epoch", ylabel="weighted loss (normalised)", title="loss")
    ax[0].legend()
    ax[1].plot(ep, [100 * h["val_accuracy"] for h in history], label="accuracy")
    ax[1].set(xlabel="epoch", ylabel="accuracy, % of all samples", title="validation collision detection")
    ax2 = ax[1].twinx()
    ax2.plot(ep, [100 * h["val_fp"] for h in history], "r--", label="FP")
    ax2.plot(ep, [100 * h["val_fn"] for h in history], "g--", label="FN")
    ax2.set_ylabel("FP, FN rate, % of their class")  # rates within each class, as the paper
    ax2.legend(loc="center right")
    ax[2].plot(ep, [h["val_mae_mm"] for h in history])
    ax[2].set(xlabel="epoch", ylabel="mm", title="validation mean |error|")
    fig.suptitle(title)
    fig.tight_layout(w_pad=4)
    fig.savefig(path, dpi=90)
    plt.close(fig)
