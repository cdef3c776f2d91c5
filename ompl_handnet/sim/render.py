"""Offscreen rendering of the hand model (headless: ``MUJOCO_GL=egl`` or ``osmesa``)."""
from __future__ import annotations

import os

import numpy as np

from ..hand import Hand
from .model import joint_qpos_index, load_model

__all__ = ["VIEWS", "render"]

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
) -> np.ndarray:
    """Render configurations ``Q`` ``(B, dof)`` (or one ``(dof,)``) -> RGB ``(B, H, W, 3)`` uint8.

    Uses ``MUJOCO_GL`` if set, else EGL. ``view`` is a name in :data:`VIEWS` or a dict with lookat,
    distance, azimuth and elevation.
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
    try:
        for b in range(len(q)):
            d.qpos[idx] = q[b]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, cam)
            out[b] = renderer.render()
    finally:
        renderer.close()
    return out[0] if single else out
