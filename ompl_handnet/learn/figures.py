"""Figures of the learned C-space: 2-D slices like the paper's (prediction, ground truth, error)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..groundtruth import GroundTruth
from .model import DistanceModel

__all__ = ["FIST", "cspace_slice"]

#: the authors' closed-hand ("fist") configuration, canonical joint order (rad)
FIST = np.array([-0.19693, 1.3903904, 1.3273159, 0.358972, -0.069842, 1.3148996, 1.27591, 0.43,
                 0.0, 1.3293476, 1.2510544, 0.55, 1.1357499, 0.9659528, 1.5200892, 0.6767379])


def cspace_slice(model: DistanceModel, gt: GroundTruth, q0: np.ndarray, joints: tuple[int, int],
                 path: str | Path, n: int = 81, title: str = "") -> dict:
    """Plot the self-collision d_min over joints ``(i, j)`` (full range) with the others at ``q0``.

    Returns the slice's statistics (mean |error| in mm, boundary disagreement fraction).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hand = model.hand
    i, j = joints
    a = np.linspace(hand.lower[i], hand.upper[i], n)
    b = np.linspace(hand.lower[j], hand.upper[j], n)
    A, Bg = np.meshgrid(a, b)
    Q = np.tile(q0, (n * n, 1))
    Q[:, i], Q[:, j] = A.ravel(), Bg.ravel()
    pred = model.self_distances(Q).min(axis=1).reshape(n, n) * 1e3
    true = gt.self_distances(Q).min(axis=1).reshape(n, n) * 1e3
    err = pred - true
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    lim = np.nanmax(np.abs(true))
    for k, (Z, name) in enumerate([(pred, "network"), (true, "ground truth")]):
        im = ax[k].contourf(A, Bg, Z, levels=np.linspace(-lim, lim, 41), cmap="RdBu")
        ax[k].contour(A, Bg, Z, levels=[0], colors="k", linewidths=2)
        ax[k].contour(A, Bg, true if k == 0 else pred, levels=[0], colors="y", linewidths=1, linestyles="--")
        ax[k].set_title(f"{name}: d_min (mm)")
        fig.colorbar(im, ax=ax[k])
    e = np.nanmax(np.abs(err))
    im = ax[2].contourf(A, Bg, err, levels=np.linspace(-e, e, 41), cmap="PiYG")
    ax[2].contour(A, Bg, true, levels=[0], colors="k", linewidths=1)
    ax[2].set_title("error: network - ground truth (mm)")
    fig.colorbar(im, ax=ax[2])
    for x in ax:
        x.plot(q0[i], q0[j], "o", color="tab:blue", ms=8)
        x.set_xlabel(f"{hand.joint_names[i]} (rad)")
        x.set_ylabel(f"{hand.joint_names[j]} (rad)")
    fig.suptitle(f"{title}\nblack: the panel's collision boundary (d_min = 0), yellow dashed: the other panel's; "
                 f"dot: the closed hand")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return {"joints": [hand.joint_names[i], hand.joint_names[j]], "mae_mm": float(np.abs(err).mean()),
            "max_abs_error_mm": float(np.abs(err).max()),
            "boundary_disagreement": float(((pred > 0) != (true > 0)).mean())}
