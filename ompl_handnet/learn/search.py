"""The paper's two searches on a reduced budget: layer widths (cross-validated accuracy bar chart)
and the loss weights (w2, w3) (false-positive heat map)."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from ..data import Dataset
from ..hand import Hand
from .train import TrainConfig, classification_metrics, train_net

__all__ = ["WIDTHS", "search_widths", "search_weights"]

WIDTHS = [[64, 32], [350, 175], [64, 32, 16], [128, 64, 32], [250, 125, 60], [350, 175, 90], [550, 275, 140], [350, 175, 90, 45]]


def _subset(data: Dataset, idx: np.ndarray) -> Dataset:
    return Dataset(data.inputs[idx], data.targets[idx], data.metadata)


def _folds(n: int, k: int, rng) -> list[tuple[np.ndarray, np.ndarray]]:
    perm = rng.permutation(n)
    parts = np.array_split(perm, k)
    return [(np.concatenate(parts[:i] + parts[i + 1:]), parts[i]) for i in range(k)]


def _fit_and_score(train: Dataset, test: Dataset, cfg: TrainConfig, hand: Hand) -> dict:
    import torch

    net, _ = train_net(train, cfg, hand, progress=False)
    with torch.inference_mode():
        pred = net(torch.as_tensor(test.inputs, dtype=torch.float32)).numpy()
    return classification_metrics(pred, test.targets)


def _trial(train_idx: np.ndarray, test_idx: np.ndarray, cfg: TrainConfig, hand_file: str, *,
           data: Dataset) -> dict:
    """One search trial (an executor task): train on ``data[train_idx]``, score on ``data[test_idx]``."""
    from ..executor import worker_cache

    hand = worker_cache(("hand", hand_file), lambda: Hand.load(hand_file))
    return _fit_and_score(_subset(data, train_idx), _subset(data, test_idx), cfg, hand)


def _run_trials(trials: list[tuple], data: Dataset, hand: Hand, executor, desc: str, progress: bool) -> list[dict]:
    """The trials' metrics in trial order; each trial one task (the data sent to each worker once)."""
    from ..executor import make_executor

    ex = executor or make_executor("local")
    hand_file = str(hand.spec.source)
    tasks = [(tr, te, cfg, hand_file) for tr, te, cfg in trials]
    out: list = [None] * len(tasks)
    for i, m in ex.map_unordered(_trial, tasks, desc=desc, progress=progress, shared={"data": data}):
        out[i] = m
    return out


def search_widths(data: Dataset, hand: Hand, out: Path, n: int = 200_000, folds: int = 3, epochs: int = 15,
                  widths=WIDTHS, seed: int = 0, progress: bool = True, executor=None) -> dict:
    """k-fold cross-validated collision-detection accuracy per hidden-layer structure; bar chart.

    One trial (structure, fold) per task on ``executor`` (default: this machine's processes); the
    results do not depend on the executor (each trial is seeded and runs on one thread)."""
    rng = np.random.default_rng(seed)
    sub = _subset(data, rng.permutation(len(data))[:n])
    splits = _folds(len(sub), folds, rng)
    jobs = [(w, f) for w in widths for f in range(folds)]
    trials = [(*splits[f], TrainConfig(hidden=list(w), epochs=epochs, seed=seed + f, val_fraction=0.02))
              for w, f in jobs]
    scores = _run_trials(trials, sub, hand, executor, "width search", progress)
    res: dict = {}
    for (w, _), m in zip(jobs, scores):
        res.setdefault(str(w), []).append(m["accuracy"])
    summary = {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "folds": v} for k, v in res.items()}
    _bar_chart(summary, out / "search_widths.png", n, folds, epochs)
    return summary


def search_weights(data: Dataset, hand: Hand, out: Path, n: int = 200_000, epochs: int = 12,
                   values=(1.0, 2.0, 4.0, 6.0, 8.0), hidden=(350, 175, 90), seed: int = 0, progress: bool = True,
                   executor=None) -> dict:
    """Held-out FP rate for each (w2, w3) with w1 = 0.1; heat map. One trial per task on ``executor``."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(data))[: n + n // 4]
    sub = _subset(data, perm)
    tr, te = np.arange(n), np.arange(n, len(perm))
    cells = list(itertools.product(enumerate(values), enumerate(values)))
    trials = [(tr, te, TrainConfig(hidden=list(hidden), epochs=epochs, seed=seed, loss_weights=(0.1, w2, w3),
                                   val_fraction=0.02)) for (_, w2), (_, w3) in cells]
    scores = _run_trials(trials, sub, hand, executor, "loss-weight search", progress)
    grid = np.zeros((len(values), len(values)))
    acc = np.zeros_like(grid)
    for ((i, _), (j, _)), m in zip(cells, scores):
        grid[i, j], acc[i, j] = m["fp"], m["accuracy"]
    _heat_map(grid, acc, values, out / "search_weights.png", n, epochs)
    i, j = np.unravel_index(np.argmin(grid), grid.shape)
    return {"values": list(values), "fp": grid.tolist(), "accuracy": acc.tolist(),
            "best": {"w2": values[i], "w3": values[j], "fp": float(grid[i, j])}}


def _bar_chart(summary: dict, path: Path, n: int, folds: int, epochs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(summary)
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.bar(range(len(keys)), [100 * summary[k]["mean"] for k in keys],
           yerr=[100 * summary[k]["std"] for k in keys], capsize=4, color="tab:blue")
    ax.set_xticks(range(len(keys)), keys, rotation=20, fontsize=8)
    lo = min(100 * summary[k]["mean"] for k in keys)
    ax.set_ylim(lo - 2, 100)
    ax.set_ylabel("collision-detection accuracy (%)")
    ax.set_title(f"self-collision net: {folds}-fold cross-validated accuracy by hidden widths "
                 f"({n:,} samples, {epochs} epochs each)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _heat_map(fp: np.ndarray, acc: np.ndarray, values, path: Path, n: int, epochs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.imshow(100 * fp, cmap="viridis_r", origin="lower")
    for i in range(len(values)):
        for j in range(len(values)):
            ax.text(j, i, f"{100 * fp[i, j]:.2f}\n({100 * acc[i, j]:.1f})", ha="center", va="center", fontsize=7,
                    color="w" if fp[i, j] > np.median(fp) else "k")
    i, j = np.unravel_index(np.argmin(fp), fp.shape)
    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="white", lw=3))
    ax.set_xticks(range(len(values)), values)
    ax.set_yticks(range(len(values)), values)
    ax.set_xlabel("w3 (free predicted colliding)")
    ax.set_ylabel("w2 (colliding predicted free)")
    fig.colorbar(im, label="held-out FP (% of samples)")
    ax.set_title(f"FP % (accuracy %) by loss weights, w1 = 0.1\n({n:,} samples, {epochs} epochs each)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
