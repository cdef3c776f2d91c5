"""Offscreen rendering of the hand model (headless: ``MUJOCO_GL=egl`` or ``osmesa``)."""
from __future__ import annotations

import os

import numpy as np

from ..hand import Hand
from .model import OBSTACLE_PREFIX, joint_qpos_index, load_model

__all__ = ["VIEWS", "render", "frame_strip"]

#: named free-camera views (lookat in the hand's base frame, m; angles in degrees)
VIEWS = {
    "palm": dict(lookat=(0.0, 0.0, 0.06), distance=0.36, azimuth=180.0, elevation=-10.0),
    "thumb_side": dict(lookat=(0.0, 0.0, 0.04), distance=0.36, azimuth=90.0, elevation=-10.0),
    "back": dict(lookat=(0.0, 0.0, 0.06), distance=0.36, azimuth=0.0, elevation=-10.0),
    "oblique": dict(lookat=(0.02, 0.0, 0.05), distance=0.36, azimuth=-140.0, elevation=-25.0),
}


def render(
    hand: Hand,
    Q,
    view: str | dict = "oblique",
    width: int = 480,
    height: int = 480,
    model=None,
    obstacle_points=None,
) -> np.ndarray:
    """Render configurations ``Q`` ``(B, dof)`` (or one ``(dof,)``) -> RGB ``(B, H, W, 3)`` uint8.

    Uses ``MUJOCO_GL`` if set, else EGL. ``view`` is a name in :data:`VIEWS` or a dict with lookat,
    distance, azimuth and elevation. ``obstacle_points`` ``(B, N, 3)`` (optional) places the model's
    N obstacle spheres per frame (moving obstacles); otherwise they stay where the model put them.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    q, single = hand.check_q(Q)
    m = model if model is not None else load_model(hand)
    d = mujoco.MjData(m)
    idx = joint_qpos_index(m, hand)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    v = VIEWS[view] if isinstance(view, str) else view
    cam.lookat[:] = v["lookat"]
    cam.distance, cam.azimuth, cam.elevation = v["distance"], v["azimuth"], v["elevation"]
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    out = np.empty((len(q), height, width, 3), dtype=np.uint8)
    renderer = mujoco.Renderer(m, height, width)
    mocap = None
    if obstacle_points is not None:
        P = np.asarray(obstacle_points, dtype=float).reshape(len(q), -1, 3)
        mocap = np.array([m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{OBSTACLE_PREFIX}{i}")]
                          for i in range(P.shape[1])], dtype=int)
        if (mocap < 0).any():
            raise ValueError(f"the model has fewer than {P.shape[1]} obstacle spheres")
    try:
        for b in range(len(q)):
            d.qpos[idx] = q[b]
            if mocap is not None:
                d.mocap_pos[mocap] = P[b]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, cam)
            out[b] = renderer.render()
    finally:
        renderer.close()
    return out[0] if single else out


def frame_strip(frames: np.ndarray, labels: list[str]) -> np.ndarray:
    """Frames ``(n, H, W, 3)`` side by side with a caption under each (matplotlib, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(frames)
    fig, axes = plt.subplots(1, n, figsize=(2.4 * n, 2.75), dpi=100)
    for ax, f, lab in zip(np.atleast_1d(axes), frames, labels):
        ax.imshow(f)
        ax.set_axis_off()
        ax.set_title(lab, fontsize=9)
    fig.tight_layout(pad=0.3)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
