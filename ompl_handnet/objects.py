"""Object meshes (trimesh, metres, centred at the origin) for the scenarios and the problem suite."""
from __future__ import annotations

import numpy as np

__all__ = ["sliding_objects", "primitive"]


def sliding_objects() -> dict:
    """Three trimesh objects (m, centred at the origin): banana, fork, bottle."""
    import trimesh

    def banana():
        parts = []
        for a0, a1 in zip(np.linspace(-0.6, 0.6, 7)[:-1], np.linspace(-0.6, 0.6, 7)[1:]):
            p0 = 0.08 * np.array([np.cos(a0) - 1, 0, np.sin(a0)])
            p1 = 0.08 * np.array([np.cos(a1) - 1, 0, np.sin(a1)])
            c = trimesh.creation.capsule(height=float(np.linalg.norm(p1 - p0)), radius=0.012)
            T = trimesh.geometry.align_vectors([0, 0, 1], p1 - p0)
            T[:3, 3] = (p0 + p1) / 2
            c.apply_transform(T)
            parts.append(c)
        return trimesh.util.concatenate(parts)

    def fork():
        handle = trimesh.creation.box([0.008, 0.016, 0.09])
        handle.apply_translation([0, 0, -0.045])
        head = trimesh.creation.box([0.008, 0.03, 0.012])
        head.apply_translation([0, 0, 0.006])
        tines = []
        for y in (-0.012, -0.004, 0.004, 0.012):
            t = trimesh.creation.box([0.006, 0.004, 0.04])
            t.apply_translation([0, y, 0.032])
            tines.append(t)
        return trimesh.util.concatenate([handle, head, *tines])

    def bottle():
        profile = np.array([[0.0, -0.05], [0.025, -0.05], [0.025, 0.01], [0.01, 0.035], [0.01, 0.05], [0.0, 0.05]])
        return trimesh.creation.revolve(profile, sections=32)

    return {"banana": banana(), "fork": fork(), "bottle": bottle()}


def primitive(kind: str, rng: np.random.Generator):
    """A random trimesh primitive of ``kind`` (box | sphere | cylinder | capsule), 8-45 mm in size."""
    import trimesh

    if kind == "box":
        return trimesh.creation.box(rng.uniform(0.012, 0.045, size=3))
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=float(rng.uniform(0.008, 0.02)))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=float(rng.uniform(0.006, 0.015)), height=float(rng.uniform(0.03, 0.09)))
    if kind == "capsule":
        return trimesh.creation.capsule(height=float(rng.uniform(0.02, 0.07)), radius=float(rng.uniform(0.006, 0.013)))
    raise ValueError(f"unknown primitive {kind!r}; known: box, sphere, cylinder, capsule")
