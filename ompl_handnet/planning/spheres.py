"""The peers' way as an OMPL validity checker: the hand as spheres (:class:`SphereValidityChecker`).

Same interface as :class:`~ompl_handnet.planning.validity.HandValidityChecker` and
:class:`~ompl_handnet.planning.validity.ExactValidityChecker` (``isValid``, ``clearance``, batched
``distances`` / ``gradients`` / ``valid``, interrupts and exceptions handled by the shared base), so
every planner, the batched motion validator and ``ompl.tools.Benchmark`` take it unchanged.
Distances come from :class:`~ompl_handnet.spheres.SphereModel` (one batched FK, sphere-sphere and
sphere-point distances); gradients are central finite differences (one batched call).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..hand import Hand
from ..spheres import FLAVOURS, SphereModel
from .scene import Scene
from .space import HandSpace
from .validity import DistanceChecker

__all__ = ["SphereValidityChecker", "sphere_model"]


@lru_cache(maxsize=8)
def sphere_model(hand: str, spheres: str) -> SphereModel:
    """The shipped sphere model ``spheres`` (coarse | covering) of ``hand``, loaded once per process."""
    return SphereModel(hand, spheres)


class SphereValidityChecker(DistanceChecker):
    """Validity from a sphere model of the hand: valid iff the sphere ``d_min > d_safe``.

    Parameters
    ----------
    si : ompl.base.SpaceInformation of ``space.space``
    hand : Hand or str
    scene : Scene, optional (None or empty: self-collision only)
    d_safe : float
        Safety margin (m).
    space : HandSpace
        The joint space ``si`` was built on.
    spheres : "coarse" | "covering" | SphereModel
        ``coarse``: the peers' density (about 40 spheres, the palm as one); ``covering``: every hull
        inside its spheres, so sphere-valid implies exactly valid (docs/hand.md).
    fd_step : float
        Step (rad) of the central differences for gradients (over the space's joints, one batched call).
    """

    def __init__(self, si, hand: Hand | str, scene: Scene | None = None, d_safe: float = 0.005,
                 space: HandSpace | None = None, spheres: str | SphereModel = "coarse", fd_step: float = 1e-4):
        if isinstance(spheres, SphereModel):
            model = spheres
        elif isinstance(spheres, str) and spheres in FLAVOURS:
            model = sphere_model(hand if isinstance(hand, str) else hand.name, spheres)
        else:
            raise ValueError(f"spheres must be one of {', '.join(FLAVOURS)} or a SphereModel, got {spheres!r}")
        hand = model.hand if isinstance(hand, str) else hand
        if model.hand.name != hand.name:
            raise ValueError(f"the sphere model is for hand {model.hand.name!r}, not {hand.name!r}")
        super().__init__(si, space, scene, d_safe, hand, "the sphere model")
        self.model = model
        self.fd_step = fd_step

    def _min_distance(self, Q: np.ndarray) -> np.ndarray:
        sc = self.scene
        if sc.empty:
            return np.atleast_1d(self.model.min_distance(Q))
        return np.atleast_1d(self.model.min_distance(Q, sc.points, sc.radii))

    def _distance_gradient(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B, n = Q.shape
        active = np.asarray(self.space.joints)  # only the space's joints move: 2 x dim neighbours, not 2 x dof
        E = np.zeros((len(active), n))
        E[np.arange(len(active)), active] = self.fd_step
        a = len(active)
        Qs = np.concatenate([Q, (Q[:, None, :] + E[None]).reshape(-1, n), (Q[:, None, :] - E[None]).reshape(-1, n)])
        d = self._min_distance(Qs)  # one batched call: the states and their neighbours
        g = np.zeros((B, n))
        g[:, active] = ((d[B : B + B * a] - d[B + B * a :]) / (2 * self.fd_step)).reshape(B, a)
        return d[:B], g

    def _gradient(self, Q: np.ndarray) -> np.ndarray:
        return self._distance_gradient(Q)[1]
