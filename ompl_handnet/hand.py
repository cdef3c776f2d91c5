"""The robot description: joints in canonical order, limits, groups, forward kinematics.

A :class:`Hand` is built from a small declarative ``hand.toml`` (see ``robots/``) that names a URDF
inside an installed Python distribution. Pinocchio parses the URDF and is the reference FK;
pytorch-kinematics gives a differentiable batched FK of the same chain. The two libraries (and
MuJoCo) order joints differently, so every mapping below is by joint *name*.

Conventions: angles in radians, lengths in metres, poses as homogeneous ``(4, 4)`` matrices in the
hand's base frame (the URDF root link, ``palm_link`` for the Allegro).
"""
from __future__ import annotations

import hashlib
import itertools
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .resources import find_hand_file, find_package_share, read_toml
from .validation import as_configurations, as_count, as_seed, check_within_limits

__all__ = ["Hand", "HandSpec", "Cut", "MirrorSpec", "CONTROL_RATE_HZ"]

#: the hand's joint-controller rate (Hz): the Allegro's 200 Hz, the period of the online planners'
#: steps (``step(..., dt=1 / CONTROL_RATE_HZ)``) and of the simulator's controller
CONTROL_RATE_HZ = 200.0


@dataclass(frozen=True)
class Cut:
    """Planes that cut one link's mesh into convex slabs (each slab gets its own hull)."""

    link: str
    normal: tuple[float, float, float]  # unit normal, link frame
    offsets: tuple[float, ...]  # plane positions along the normal (m)


@dataclass(frozen=True)
class MirrorSpec:
    """A hand declared as another hand's mirror image (``[mirror]`` in its ``hand.toml``).

    Its bodies at ``q`` are the reflections, in the hand frame's plane normal to ``axis``, of the other
    hand's bodies at ``q`` with the ``negate`` joints' signs flipped (:mod:`ompl_handnet.mirror`)."""

    of: str  # the mirrored hand (a name or a hand.toml path)
    axis: str  # "x", "y" or "z": the hand-frame coordinate the reflection negates
    negate: tuple[str, ...]  # joints whose angles change sign


@dataclass(frozen=True)
class HandSpec:
    """The parsed content of a ``hand.toml``; see ``robots/allegro_left/hand.toml`` for the format."""

    name: str
    description: str
    joints: tuple[str, ...]
    urdf_package: str
    urdf_path: str
    groups: dict[str, tuple[str, ...]]
    cuts: tuple[Cut, ...] = ()
    exclude: tuple[tuple[str, str], ...] = ()
    object_models: dict[str, tuple[str, ...]] = field(default_factory=dict)
    mirror: MirrorSpec | None = None
    source: Path | None = field(default=None, compare=False)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "HandSpec":
        path = Path(path)
        raw = read_toml(path, "hand description")

        def need(table: dict, key: str, kind, where: str):
            if key not in table:
                raise ValueError(f"{path}: missing key '{where}{key}'")
            v = table[key]
            if not isinstance(v, kind):
                raise ValueError(f"{path}: '{where}{key}' must be {getattr(kind, '__name__', kind)}")
            return v

        urdf = need(raw, "urdf", dict, "")
        groups_raw = need(raw, "groups", dict, "")
        groups = {}
        for g, links in groups_raw.items():
            if not (isinstance(links, list) and links and all(isinstance(s, str) for s in links)):
                raise ValueError(f"{path}: 'groups.{g}' must be a non-empty list of link names")
            groups[g] = tuple(links)
        cuts = []
        for i, c in enumerate(raw.get("cuts", [])):
            where = f"cuts[{i}]."
            normal = np.asarray(need(c, "normal", list, where), dtype=float)
            if normal.shape != (3,) or np.linalg.norm(normal) == 0:
                raise ValueError(f"{path}: '{where}normal' must be a non-zero 3-vector")
            offsets = tuple(sorted(float(o) for o in need(c, "offsets", list, where)))
            cuts.append(Cut(need(c, "link", str, where), tuple(float(x) for x in normal / np.linalg.norm(normal)), offsets))
        excl = []
        for pair in raw.get("self_collision", {}).get("exclude", []):
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(s, str) for s in pair)):
                raise ValueError(f"{path}: 'self_collision.exclude' entries must be pairs of names, got {pair!r}")
            excl.append((pair[0], pair[1]))
        object_models = {}
        for name, served in raw.get("object_models", {}).items():
            if not (isinstance(served, list) and served and all(g in groups for g in served)):
                raise ValueError(f"{path}: 'object_models.{name}' must list groups among {list(groups)}")
            object_models[name] = tuple(served)
        joints = need(raw, "joints", list, "")
        if len(set(joints)) != len(joints):
            raise ValueError(f"{path}: 'joints' lists a joint twice")
        mirror = None
        if "mirror" in raw:
            m = need(raw, "mirror", dict, "")
            axis, negate = need(m, "axis", str, "mirror."), need(m, "negate", list, "mirror.")
            if axis not in ("x", "y", "z"):
                raise ValueError(f"{path}: 'mirror.axis' must be \"x\", \"y\" or \"z\", got {axis!r}")
            unknown = [j for j in negate if j not in joints]
            if unknown:
                raise ValueError(f"{path}: 'mirror.negate' names joints not in 'joints': {unknown}")
            mirror = MirrorSpec(need(m, "of", str, "mirror."), axis, tuple(negate))
        return cls(
            name=need(raw, "name", str, ""),
            description=raw.get("description", ""),
            joints=tuple(joints),
            urdf_package=need(urdf, "package", str, "urdf."),
            urdf_path=need(urdf, "path", str, "urdf."),
            groups=groups,
            cuts=tuple(cuts),
            exclude=tuple(excl),
            object_models=object_models,
            mirror=mirror,
            source=path.resolve(),
        )


class Hand:
    """A multi-fingered hand: canonical joint order, limits, groups and forward kinematics.

    Use :meth:`Hand.load`. Attributes (all read-only by convention):

    name : str
    joint_names : list[str]
        Canonical order of every public ``q`` array (Allegro: ``joint_0.0 ... joint_15.0``).
    lower, upper : np.ndarray, shape (dof,)
        Joint limits (rad).
    groups : list[str]
        Group names in column order (Allegro: palm, thumb, index, middle, ring).
    group_pairs : list[tuple[str, str]]
        The ``G (G-1) / 2`` group pairs, in the column order of every self-distance array.
    link_names : list[str]
        Every link that carries geometry, in group order.
    joint_groups : list[str]
        The group each canonical joint moves.
    group_joints : dict[str, np.ndarray]
        Canonical indices of each group's joints, in chain order (empty for the palm).
    group_base : dict[str, np.ndarray]
        Fixed pose ``(4, 4)`` of each group's base frame (its first joint at q = 0) in the hand frame.
    object_model_of : dict[str, str]
        The hand-object model serving each group (``"middle" -> "index"``).
    model : pinocchio.Model
        The Pinocchio model (its own joint order; use :attr:`pin_q_index` to map).
    """

    def __init__(self, spec: HandSpec):
        import pinocchio as pin

        self.spec = spec
        self.name = spec.name
        self.urdf_path, self.package_share = find_package_share(spec.urdf_package, spec.urdf_path)
        self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        self._data = self.model.createData()

        pin_joints = {self.model.names[j]: j for j in range(1, self.model.njoints)}
        movable = {n for n, j in pin_joints.items() if self.model.joints[j].nq > 0}
        if set(spec.joints) != movable:
            missing, extra = sorted(movable - set(spec.joints)), sorted(set(spec.joints) - movable)
            raise ValueError(
                f"{spec.source}: 'joints' does not match the URDF's movable joints "
                f"(missing {missing}, not in URDF {extra})"
            )
        for j in movable:
            if self.model.joints[pin_joints[j]].nq != 1:
                raise ValueError(f"{spec.source}: joint {j!r} is not a 1-DoF joint")
        self.joint_names: list[str] = list(spec.joints)
        self.dof = len(self.joint_names)
        # pin_q_index[i]: where canonical joint i sits in Pinocchio's q vector
        self.pin_q_index = np.array([self.model.idx_qs[pin_joints[n]] for n in self.joint_names])
        self._pin_order = np.argsort(self.pin_q_index)  # q_pin = q[_pin_order]
        self.lower = np.asarray(self.model.lowerPositionLimit)[self.pin_q_index].copy()
        self.upper = np.asarray(self.model.upperPositionLimit)[self.pin_q_index].copy()
        #: (dof,) rad/s, the URDF's joint velocity limits in canonical order (by joint name: Pinocchio's v index)
        self.velocity_limit = np.asarray(self.model.velocityLimit)[[self.model.idx_vs[pin_joints[n]] for n in self.joint_names]].copy()

        frames = {f.name: i for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}
        self.groups: list[str] = list(spec.groups)
        self.group_pairs: list[tuple[str, str]] = list(itertools.combinations(self.groups, 2))
        self.link_names: list[str] = [l for g in self.groups for l in spec.groups[g]]
        if len(set(self.link_names)) != len(self.link_names):
            raise ValueError(f"{spec.source}: a link belongs to two groups")
        unknown = [l for l in self.link_names if l not in frames]
        if unknown:
            raise ValueError(f"{spec.source}: links not in the URDF: {unknown}")
        self.link_group = {l: g for g in self.groups for l in spec.groups[g]}
        self.frame_ids = {l: frames[l] for l in self.link_names}  #: link name -> Pinocchio frame index
        child = {}  # Pinocchio joint -> its child link (the first body frame it carries)
        for f in self.model.frames:
            if f.type == pin.FrameType.BODY:
                child.setdefault(f.parentJoint, f.name)
        #: group moved by each canonical joint (e.g. "index" for joint_0.0)
        self.joint_groups: list[str | None] = [self.link_group.get(child.get(pin_joints[n], "")) for n in self.joint_names]
        self.root_link = self.model.frames[1].name if len(self.model.frames) > 1 else "universe"
        self._init_group_frames(pin_joints)

    def _init_group_frames(self, pin_joints: dict[str, int]) -> None:
        """Per group: its joints (chain order) and the fixed base frame the object models use."""
        self.group_joints: dict[str, np.ndarray] = {}
        self.group_base: dict[str, np.ndarray] = {}
        for g in self.groups:
            idx = [i for i in range(self.dof) if self.joint_groups[i] == g]
            idx.sort(key=lambda i: pin_joints[self.joint_names[i]])  # Pinocchio: parents first
            self.group_joints[g] = np.array(idx, dtype=np.int64)
            if not idx:
                self.group_base[g] = np.eye(4)
                continue
            first = pin_joints[self.joint_names[idx[0]]]
            if self.model.parents[first] != 0:
                raise ValueError(f"{self.spec.source}: group {g!r} is not mounted on the root link")
            self.group_base[g] = self.model.jointPlacements[first].homogeneous.copy()
        #: object model serving each group (e.g. middle -> "index")
        self.object_model_of: dict[str, str] = {}
        for name, served in self.spec.object_models.items():
            for g in served:
                self.object_model_of[g] = name
                if g != served[0]:
                    self._check_same_finger(served[0], g)

    def _check_same_finger(self, a: str, b: str) -> None:
        """Raise unless groups ``a`` and ``b`` are identical in their own base frames."""
        ja, jb = self.group_joints[a], self.group_joints[b]
        why = None
        if len(ja) != len(jb) or len(self.spec.groups[a]) != len(self.spec.groups[b]):
            why = "different numbers of joints or links"
        elif not (np.allclose(self.lower[ja], self.lower[jb]) and np.allclose(self.upper[ja], self.upper[jb])):
            why = "different joint limits"
        else:
            pid = lambda i: self.model.getJointId(self.joint_names[i])
            for x, y in zip(ja[1:], jb[1:]):
                if not np.allclose(self.model.jointPlacements[pid(x)].homogeneous,
                                   self.model.jointPlacements[pid(y)].homogeneous, atol=1e-9):
                    why = f"different placements of {self.joint_names[x]} and {self.joint_names[y]}"
            for x, y in zip(ja, jb):
                if self.model.joints[pid(x)].shortname() != self.model.joints[pid(y)].shortname():
                    why = f"different joint types of {self.joint_names[x]} and {self.joint_names[y]}"
            vis = {self.model.frames[o.parentFrame].name: o for o in self.visual_model.geometryObjects}
            for la, lb in zip(self.spec.groups[a], self.spec.groups[b]):
                fa, fb = (self.model.frames[self.frame_ids[l]] for l in (la, lb))
                va, vb = vis.get(la), vis.get(lb)
                if not np.allclose(fa.placement.homogeneous, fb.placement.homogeneous, atol=1e-9):
                    why = f"different frame placements of {la} and {lb}"
                elif va is None or vb is None or Path(va.meshPath).read_bytes() != Path(vb.meshPath).read_bytes() \
                        or not np.allclose(va.placement.homogeneous, vb.placement.homogeneous, atol=1e-9):
                    why = f"different meshes of {la} and {lb}"
        if why:
            raise ValueError(
                f"{self.spec.source}: object model reuse {a} -> {b} is not valid: {why}; give {b} its own model"
            )

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(cls, name_or_path: str | os.PathLike = "allegro_left") -> "Hand":
        """Load a hand by name (``"allegro_left"``, ``"allegro_right"``) or from a ``hand.toml`` path."""
        return cls(HandSpec.from_file(find_hand_file(name_or_path)))

    def __repr__(self) -> str:
        return f"Hand({self.name!r}, dof={self.dof}, groups={self.groups})"

    def __reduce__(self):
        # Rebuilt from its description in worker processes (Pinocchio objects do not pickle).
        return (_load_spec_file, (str(self.spec.source),))

    # ------------------------------------------------------------------ joints
    def check_q(self, Q, name: str = "q", limits_tol: float | None = None) -> tuple[np.ndarray, bool]:
        """Validate configurations: ``(dof,)`` or ``(B, dof)`` finite floats -> ``((B, dof) float64, single)``.

        With ``limits_tol`` (rad), configurations outside the joint limits by more than it are refused too.
        """
        q, single = as_configurations(Q, self.dof, name)
        if limits_tol is not None:
            check_within_limits(q, self.lower, self.upper, self.joint_names, limits_tol, name)
        return q, single

    def within_limits(self, Q, tol: float = 0.0) -> np.ndarray:
        """Whether each configuration lies inside the joint limits (± ``tol`` rad); bool ``(B,)`` or scalar."""
        q, single = self.check_q(Q)
        ok = np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=1)
        return bool(ok[0]) if single else ok

    def to_pinocchio(self, Q) -> np.ndarray:
        """Canonical ``(B, dof)`` -> Pinocchio's joint order ``(B, nq)``."""
        q, _ = self.check_q(Q)
        return q[:, self._pin_order]

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """``n`` configurations uniform within the joint limits, ``(n, dof)``."""
        n = as_count(n, "n")
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(as_seed(rng, "rng"))
        return rng.uniform(self.lower, self.upper, size=(n, self.dof))

    # ------------------------------------------------------------------ forward kinematics
    def joint_placements(self, Q) -> np.ndarray:
        """Forward kinematics: the world pose of every Pinocchio joint frame, ``(B, njoints, 4, 4)``.

        Index 0 is the universe (identity). For trees of 1-DoF revolute joints (the hands here) it is
        batched numpy over the configurations and over all joints of one depth of the tree (Pinocchio's
        placements and axes, Rodrigues' formula; equal to ``pinocchio.forwardKinematics`` to 1e-15 and
        bit-identical whatever the batch): 64 configurations in 2.2 ms instead of 5.6 ms of a
        per-configuration Pinocchio loop, 1,000 in 28 instead of 106 ms (one configuration: 0.39 vs
        0.26 ms). Other joint types use Pinocchio's FK per configuration. :meth:`torch_fk` is the
        differentiable version.
        """
        qp = self.to_pinocchio(Q)
        B = len(qp)
        tree = self._fk_tree
        if tree is None:  # (the batched path also for one configuration: the same bits whatever the batch)
            return self._pinocchio_placements(qp)
        hit = self._fk_memo.lookup(qp)
        if hit is not None:
            return hit
        R = np.empty((B, self.model.njoints, 3, 3))
        t = np.empty((B, self.model.njoints, 3))
        R[:, 0], t[:, 0] = np.eye(3), 0.0
        for joints, parents, PR, Pt, K, K2, col in tree:  # one step per depth of the tree (4 on a hand)
            th = qp[:, col][..., None, None]  # (B, L, 1, 1)
            Rl = PR @ (np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K2)  # placement, then the joint's rotation
            Rp = R[:, parents]
            R[:, joints] = Rp @ Rl
            t[:, joints] = (Rp @ Pt[..., None])[..., 0] + t[:, parents]
        out = np.zeros((B, self.model.njoints, 4, 4))
        out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = R, t, 1.0
        self._fk_memo.store(qp, out)
        return out

    @cached_property
    def _fk_memo(self) -> "_PlacementMemo":
        return _PlacementMemo()

    def _pinocchio_placements(self, qp: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        out = np.empty((len(qp), self.model.njoints, 4, 4))
        model, data = self.model, self._data
        for b, q in enumerate(qp):
            pin.forwardKinematics(model, data, q)
            for j, M in enumerate(data.oMi):
                out[b, j] = M.homogeneous
        return out

    @cached_property
    def joint_axes(self) -> np.ndarray | None:
        """Unit rotation axis of every Pinocchio joint in its own frame, ``(njoints, 3)`` (row 0, the
        universe, is zero), or None if a joint is not a 1-DoF revolute joint."""
        import pinocchio as pin

        model = self.model
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        axes = np.zeros((model.njoints, 3))
        for j in range(1, model.njoints):
            jm = model.joints[j]
            S = np.asarray(data.joints[j].S).reshape(6, -1)
            if jm.nq != 1 or jm.nv != 1 or np.linalg.norm(S[:3]) > 0 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-12:
                return None  # prismatic, multi-DoF, continuous (nq 2) ...
            axes[j] = S[3:, 0]
        return axes

    @cached_property
    def _fk_tree(self):
        """Per depth of the kinematic tree: (joint ids, parent ids, placement rotations and translations,
        the axes' cross-product matrices K and K², q columns), or None if a joint is not a 1-DoF revolute
        joint (:attr:`joint_axes`)."""
        model, axes = self.model, self.joint_axes
        if axes is None:
            return None  # Pinocchio's own FK
        depth = np.zeros(model.njoints, dtype=int)
        info = []
        for j in range(1, model.njoints):
            depth[j] = depth[model.parents[j]] + 1
            info.append((j, model.parents[j], model.jointPlacements[j].homogeneous, axes[j], model.joints[j].idx_q))
        tree = []
        for level in range(1, depth.max() + 1):
            rows = [r for r in info if depth[r[0]] == level]
            P = np.stack([r[2] for r in rows])
            K = _skew(np.stack([r[3] for r in rows]))
            tree.append((np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), P[:, :3, :3], P[:, :3, 3],
                         K, K @ K, np.array([r[4] for r in rows])))
        return tree

    @cached_property
    def _link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        parents = np.array([self.model.frames[self.frame_ids[l]].parentJoint for l in self.link_names])
        local = np.stack([self.model.frames[self.frame_ids[l]].placement.homogeneous for l in self.link_names])
        return parents, local

    def fk(self, Q, links: list[str] | None = None) -> np.ndarray:
        """World poses of link frames (Pinocchio), ``(B, L, 4, 4)``; ``links`` defaults to :attr:`link_names`.

        A single ``(dof,)`` configuration gives ``(L, 4, 4)``.
        """
        q, single = self.check_q(Q)
        parents, local = self._link_frames
        if links is not None:
            idx = [self._link_index(l) for l in links]
            parents, local = parents[idx], local[idx]
        oMi = self.joint_placements(q)
        out = oMi[:, parents] @ local
        return out[0] if single else out

    def _link_index(self, link: str) -> int:
        try:
            return self.link_names.index(link)
        except ValueError:
            raise ValueError(f"unknown link {link!r} for hand {self.name!r}; links: {self.link_names}") from None

    # ------------------------------------------------------------------ differentiable FK
    @cached_property
    def torch_chain(self):
        """The pytorch-kinematics chain of the same URDF (float64, CPU; move it with ``.to``)."""
        import torch
        import pytorch_kinematics as pk

        chain = pk.build_chain_from_urdf(self.urdf_path.read_bytes()).to(dtype=torch.float64)
        names = chain.get_joint_parameter_names()
        if sorted(names) != sorted(self.joint_names):
            raise ValueError(f"pytorch-kinematics sees joints {names}, the hand has {self.joint_names}")
        return chain

    @cached_property
    def torch_q_index(self) -> np.ndarray:
        """``torch_q_index[k]``: canonical index of pytorch-kinematics' k-th joint (``th = q[..., torch_q_index]``)."""
        return np.array([self.joint_names.index(n) for n in self.torch_chain.get_joint_parameter_names()])

    def torch_fk(self, Q, links: list[str] | None = None):
        """Differentiable batched FK (pytorch-kinematics): ``(B, dof)`` tensor -> ``(B, L, 4, 4)`` tensor.

        Gradients flow to ``Q``. Runs on ``Q``'s device and dtype.
        """
        import torch

        if not isinstance(Q, torch.Tensor):
            Q = torch.as_tensor(self.check_q(Q)[0])
        if Q.ndim != 2 or Q.shape[1] != self.dof:
            raise ValueError(f"q must have shape (B, {self.dof}), got {tuple(Q.shape)}")
        chain = self.torch_chain
        if chain.dtype != Q.dtype or str(chain.device) != str(Q.device):
            chain = chain.to(dtype=Q.dtype, device=Q.device)
        th = Q[:, torch.as_tensor(self.torch_q_index, device=Q.device)]
        poses = chain.forward_kinematics(th)
        links = self.link_names if links is None else links
        return torch.stack([poses[l].get_matrix() for l in links], dim=1)

    # ------------------------------------------------------------------ identity
    @cached_property
    def description_hash(self) -> str:
        """SHA-256 of everything that defines the hand: its description file, the URDF and every mesh."""
        h = hashlib.sha256()
        h.update(Path(self.spec.source).read_bytes())
        h.update(self.urdf_path.read_bytes())
        for mesh in sorted(self.mesh_files()):
            h.update(mesh.name.encode())
            h.update(mesh.read_bytes())
        return h.hexdigest()

    def mesh_files(self) -> list[Path]:
        """The mesh files the URDF's visual geometry uses (found through Pinocchio)."""
        return sorted({Path(g.meshPath) for g in self.visual_model.geometryObjects})

    @cached_property
    def visual_model(self):
        """Pinocchio's visual GeometryModel (the meshes; the URDF's collision model is only primitives)."""
        import pinocchio as pin

        return pin.buildGeomFromUrdf(
            self.model, str(self.urdf_path), pin.GeometryType.VISUAL, package_dirs=[str(self.package_share)]
        )


def _skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices of vectors ``(..., 3)`` -> ``(..., 3, 3)``."""
    K = np.zeros((*a.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return K


def _load_spec_file(path: str) -> Hand:
    return Hand(HandSpec.from_file(path))


class _PlacementMemo:
    """The last small batch of :meth:`Hand.joint_placements` (read-only): a repeated batch, or a
    batch of its rows, is answered from it. A certificate level poses the same states for their
    motion bounds, their self pairs and then some of them for their obstacle points (one FK instead
    of three). Rows match by their exact bits, so an answer is the one FK would give."""

    max_rows = 1024  # larger batches (training data) are not kept

    def __init__(self):
        self._last = None  # (q (B, nq), placements (B, nj, 4, 4), {row bytes: index} or None)

    def store(self, q: np.ndarray, out: np.ndarray) -> None:
        out.flags.writeable = False  # shared between callers
        self._last = (q.copy(), out, None) if len(q) <= self.max_rows else None

    def lookup(self, q: np.ndarray) -> np.ndarray | None:
        last = self._last
        if last is None or q.shape[1:] != last[0].shape[1:] or len(q) > len(last[0]):
            return None
        q0, out, index = last
        if q.shape == q0.shape and np.array_equal(q, q0):
            return out
        if index is None:
            index = {row.tobytes(): i for i, row in enumerate(q0)}
            self._last = (q0, out, index)
        rows = [index.get(row.tobytes()) for row in q]
        if None in rows:
            return None
        hit = out[rows]
        hit.flags.writeable = False
        return hit
