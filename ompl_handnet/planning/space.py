"""OMPL state spaces over the hand's joints, and fast state <-> numpy conversion.

:func:`make_space` gives a :class:`HandSpace`: an ``ob.RealVectorStateSpace`` over all joints or a
subset (the paper's 2-D and 8-D problems), bounded by the joint limits, the other joints held at
fixed values. States are read and written through the space's serialisation into a numpy buffer
(about 0.2 µs) rather than element by element (the OMPL 2 bindings have no bounds check on ``s[i]``).
"""
from __future__ import annotations

import ctypes

import numpy as np

from ..hand import Hand

__all__ = ["HandSpace", "make_space", "StateBuffer"]

_PyCapsule_New = ctypes.pythonapi.PyCapsule_New
_PyCapsule_New.restype = ctypes.py_object
_PyCapsule_New.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]


class StateBuffer:
    """A numpy ``(dim,)`` buffer wrapped in the capsule OMPL's (de)serialize accept.

    The array and the capsule are kept together: the capsule only holds the array's pointer.
    """

    def __init__(self, space, dim: int):
        self.space = space
        self.array = np.zeros(dim, dtype=np.float64)
        self._capsule = _PyCapsule_New(self.array.ctypes.data, b"nb_handle", None)

    def read(self, state) -> np.ndarray:
        """The state's values (a view of the buffer: copy it to keep it)."""
        self.space.serialize(self._capsule, state)
        return self.array

    def write(self, state, values) -> None:
        self.array[:] = values
        self.space.deserialize(state, self._capsule)


class HandSpace:
    """A hand's joint space as OMPL sees it.

    Attributes
    ----------
    hand : Hand
    space : ompl.base.RealVectorStateSpace, dimension ``len(joints)``
    joints : np.ndarray (dim,)
        Canonical indices of the active joints (in the space's dimension order).
    fixed : np.ndarray (dof,)
        Full configuration used for the inactive joints (rad).
    """

    def __init__(self, hand: Hand, joints=None, fixed=None, resolution: float = 0.01):
        from ompl import base as ob

        from ..validation import as_joint_indices, as_number

        self.hand = hand
        self.joints = np.arange(hand.dof) if joints is None else as_joint_indices(joints, hand.joint_names)
        if fixed is None:
            fixed = np.clip(np.zeros(hand.dof), hand.lower, hand.upper)
        fixed, single = hand.check_q(fixed, "fixed")
        if not single:
            raise ValueError(f"fixed must be one configuration of shape ({hand.dof},), got {fixed.shape}")
        self.fixed = fixed[0].copy()
        resolution = as_number(resolution, "resolution", positive=True)
        joints = self.joints
        self.dim = len(joints)
        self._identity = self.dim == hand.dof and bool(np.all(joints == np.arange(hand.dof)))
        self.space = ob.RealVectorStateSpace(self.dim)
        bounds = ob.RealVectorBounds(self.dim)
        for k, j in enumerate(joints):  # once at set-up
            bounds.setLow(k, float(hand.lower[j]))
            bounds.setHigh(k, float(hand.upper[j]))
        self.space.setBounds(bounds)
        # the resolution is a fraction of the space's extent in OMPL; given here in radians
        self.resolution = float(resolution)
        self.space.setLongestValidSegmentFraction(self.resolution / self.space.getMaximumExtent())
        self.space.setup()
        self._buffer = StateBuffer(self.space, self.dim)

    @property
    def lower(self) -> np.ndarray:
        return self.hand.lower[self.joints]

    @property
    def upper(self) -> np.ndarray:
        return self.hand.upper[self.joints]

    # ------------------------------------------------------------------ conversions
    def check(self, S, name: str = "state") -> tuple[np.ndarray, bool]:
        """Validate reduced states ``(dim,)`` or ``(B, dim)``."""
        from ..validation import as_configurations

        return as_configurations(S, self.dim, name)

    def to_full(self, S) -> np.ndarray:
        """Reduced ``(B, dim)`` -> full configurations ``(B, dof)`` in canonical order."""
        s, single = self.check(S)
        Q = self.expand(s)
        return Q[0] if single else Q

    @property
    def is_identity(self) -> bool:
        """Whether the space is the whole hand in canonical joint order (states are configurations)."""
        return self._identity

    def expand(self, s: np.ndarray) -> np.ndarray:
        """:meth:`to_full` of already checked float64 ``(B, dim)`` states, unchecked (the hot path of
        the validity checkers); ``s`` itself when the space is the whole hand in canonical order."""
        if self._identity:
            return s
        Q = np.tile(self.fixed, (len(s), 1))
        Q[:, self.joints] = s
        return Q

    def from_full(self, Q) -> np.ndarray:
        """Full ``(B, dof)`` -> reduced ``(B, dim)``."""
        q, single = self.hand.check_q(Q)
        s = q[:, self.joints]
        return s[0] if single else s

    def read(self, state, si=None) -> np.ndarray:
        """An OMPL state of this space -> a new numpy ``(dim,)`` array.

        An OMPL state carries no dimension: a state of another space would be read past its end.
        Pass the ``si`` it was allocated from to have that checked (:meth:`check_si`).
        """
        if si is not None:
            self.check_si(si)
        return self._buffer.read(state).copy()

    def check_si(self, si, what: str = "space information") -> None:
        """Raise a ``ValueError`` unless ``si`` (an ``ob.SpaceInformation``) is built on this space."""
        if si.getStateSpace() is not self.space:
            raise ValueError(f"the {what} is built on another state space (dimension {si.getStateDimension()}) "
                             f"than this HandSpace ({self.dim}-D over {self.hand.name}): its states cannot be read here")

    def write(self, state, values) -> None:
        """numpy ``(dim,)`` -> an existing OMPL state (validated: no NaN, right length)."""
        v, single = self.check(values)
        if not single:
            raise ValueError(f"write takes one state of shape ({self.dim},)")
        self._buffer.write(state, v[0])

    def new_state(self, si, values=None):
        """Allocate a state from ``si`` (freed with ``si``), optionally set to ``values``."""
        s = si.allocState()
        if values is not None:
            self.write(s, values)
        return s

    def segment_count(self, A, B) -> np.ndarray:
        """OMPL's ``validSegmentCount`` for each pair of rows of ``A``, ``B`` ``(M, dim)`` -> ``(M,)``:
        ``factor * ceil(|b - a| / longest valid segment)`` (the L2 metric of a real vector space)."""
        d = np.linalg.norm(np.atleast_2d(B) - np.atleast_2d(A), axis=1)
        longest = self.space.getLongestValidSegmentLength()
        return self.space.getValidSegmentCountFactor() * np.ceil(d / longest).astype(np.int64)

    def motion_states(self, a, b) -> np.ndarray:
        """The states OMPL's default (discrete) motion validator checks on ``a -> b``: ``a + (b - a) j / n``
        for ``j = 1 .. n`` (the start is taken as valid), ``(n, dim)``."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        n = max(int(self.segment_count(a, b)[0]), 1)
        t = np.arange(1, n + 1, dtype=float)[:, None] / n
        return a + t * (b - a)


def make_space(hand: Hand, joints=None, fixed=None, resolution: float = 0.01) -> HandSpace:
    """An OMPL ``RealVectorStateSpace`` over ``joints`` (names or canonical indices; default all),
    bounded by the joint limits, the other joints at ``fixed`` (default: 0 clipped to the limits).
    ``resolution`` (rad): the longest segment OMPL checks without an intermediate state."""
    return HandSpace(hand, joints, fixed, resolution)
