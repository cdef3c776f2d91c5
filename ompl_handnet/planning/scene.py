"""Obstacles as a point cloud in the hand's base frame, with a radius per point.

A point with radius r is a sphere: its signed distance to a convex body is the distance from its
centre minus r (exact, also in penetration), so spheres, capsules (spheres along the axis, like the
paper's glue stick: 100 spheres of radius 8 mm) and plain points (r = 0, e.g. mesh surface samples or
a depth camera's cloud) share one representation and one network query. An empty scene means
self-collision only.

``set_points`` updates the cloud over time and keeps a finite-difference velocity estimate (m/s),
used for the moving-obstacle term of dynamic PRM*'s node update.
"""
from __future__ import annotations

import numpy as np

from ..validation import as_float_array, as_radii

__all__ = ["Scene"]


class Scene:
    """Obstacle spheres ``points`` ``(N, 3)`` (m, hand base frame) with ``radii`` ``(N,)`` (m).

    Parameters
    ----------
    points : array_like (N, 3), optional
    radii : float or array_like (N,), optional (default 0)
    t : float, optional
        Time stamp of the points (s).
    """

    def __init__(self, points=None, radii=0.0, t: float | None = None):
        self.points = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.velocity = np.zeros((0, 3))
        self.t = t
        self.version = 0  # bumped on every change, so planners can tell that the scene moved
        if points is not None:
            self.set_points(points, t=t, radii=radii)

    # ------------------------------------------------------------------ builders
    @classmethod
    def sphere(cls, center, radius: float) -> "Scene":
        """One sphere (m)."""
        return cls(np.asarray(center, dtype=float)[None], radius)

    @classmethod
    def spheres(cls, centers, radii) -> "Scene":
        return cls(centers, radii)

    @classmethod
    def capsule(cls, p0, p1, radius: float, n: int = 100) -> "Scene":
        """A capsule (or a cylinder, to within ``radius``) from ``p0`` to ``p1``: ``n`` spheres along its axis."""
        p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
        s = np.linspace(0.0, 1.0, n)[:, None]
        return cls(p0 + s * (p1 - p0), radius)

    @classmethod
    def glue_stick(cls, center, axis, length: float = 0.147, radius: float = 0.008, n: int = 100) -> "Scene":
        """The paper's glue stick: a cylinder of radius 8 mm, length 147 mm, as 100 spheres on its axis."""
        a = np.asarray(axis, dtype=float)
        a = a / np.linalg.norm(a)
        c = np.asarray(center, dtype=float)
        return cls.capsule(c - a * length / 2, c + a * length / 2, radius, n)

    @classmethod
    def mesh(cls, mesh, n: int = 200, seed: int | None = 0, transform=None) -> "Scene":
        """``n`` points sampled evenly on a trimesh surface (optionally moved by a ``(4, 4)`` transform)."""
        import logging

        import trimesh

        tlog = logging.getLogger("trimesh")
        level, _ = tlog.level, tlog.setLevel(logging.ERROR)  # "only got k/n samples": topped up below
        try:
            pts, _ = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
        finally:
            tlog.setLevel(level)
        if len(pts) < n:  # sample_surface_even may return fewer; top up uniformly
            more, _ = trimesh.sample.sample_surface(mesh, n - len(pts), seed=seed)
            pts = np.concatenate([pts, more])
        if transform is not None:
            T = np.asarray(transform, dtype=float)
            pts = pts @ T[:3, :3].T + T[:3, 3]
        return cls(pts, 0.0)

    def __add__(self, other: "Scene") -> "Scene":
        return Scene(np.concatenate([self.points, other.points]), np.concatenate([self.radii, other.radii]))

    # ------------------------------------------------------------------ state
    def __len__(self) -> int:
        return len(self.points)

    @property
    def empty(self) -> bool:
        return len(self.points) == 0

    def set_points(self, X, t: float | None = None, radii=None) -> None:
        """Replace the cloud. With time stamps on both updates and the same N, velocity = ΔX / Δt."""
        X = as_float_array(X, "points")
        if X.ndim == 1 and X.shape == (3,):
            X = X[None]
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("points contain NaN or inf")
        r = self.radii if radii is None and len(self.radii) == len(X) else as_radii(radii, len(X))
        if t is not None and not np.isfinite(t):
            raise ValueError(f"t must be a finite time stamp (s), got {t}")
        if t is not None and self.t is not None and t > self.t and len(X) == len(self.points):
            self.velocity = (X - self.points) / (t - self.t)
        else:
            self.velocity = np.zeros_like(X)
        self.points, self.radii, self.t = X.copy(), r, t
        self.version += 1

    def displacement(self, dt: float) -> np.ndarray:
        """Expected motion of each point over ``dt`` seconds, ``(N, 3)`` (m)."""
        return self.velocity * dt

    def __repr__(self) -> str:
        return f"Scene({len(self)} points, radii {self.radii.min() if len(self) else 0:.3g}-{self.radii.max() if len(self) else 0:.3g} m)"
