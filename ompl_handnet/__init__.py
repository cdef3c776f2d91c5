"""ompl_handnet: real-time collision-free finger motion planning for multi-fingered hands.

The package is organised as (see docs/architecture.md):

- :mod:`ompl_handnet.hand` -- the robot description: joints in canonical order, limits, groups, FK.
- :mod:`ompl_handnet.geometry` -- collision bodies (convex hulls of the URDF meshes).
- :mod:`ompl_handnet.groundtruth` -- exact signed distances with coal (GJK/EPA).
- :mod:`ompl_handnet.sim` -- MuJoCo model of the same hulls (cross-check, simulation).

Heavy dependencies (torch, mujoco, ompl) are imported lazily so that worker processes stay light.
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["Hand", "GroundTruth", "plan", "__version__"]


def __getattr__(name: str):
    # Lazy exports: `import ompl_handnet` must not pull in Pinocchio/coal/torch by itself.
    if name == "Hand":
        from .hand import Hand

        return Hand
    if name == "GroundTruth":
        from .groundtruth import GroundTruth

        return GroundTruth
    if name == "plan":
        from .planning.api import plan

        return plan
    raise AttributeError(f"module 'ompl_handnet' has no attribute {name!r}")
