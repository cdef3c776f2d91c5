"""Collision bodies: convex hulls of the URDF's meshes, with cut links split into convex slabs.

The URDF's own collision model (boxes and tip spheres) is a poor stand-in for the real shape, so the
bodies are built from the *visual* meshes. Each body is the convex hull of its mesh (or of one slab of
a cut mesh), stored as vertices in the frame of the link that carries it. coal computes signed
distances between such hulls with GJK/EPA (negative = penetration depth).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .hand import Hand

__all__ = ["CollisionBody", "HandGeometry"]


@dataclass(frozen=True, eq=False)
class CollisionBody:
    """One convex collision body.

    Attributes
    ----------
    name : str
        ``link`` or ``link#k`` for the k-th slab of a cut link.
    link, group : str
    vertices : np.ndarray, shape (V, 3)
        Hull vertices in the link frame (m).
    faces : np.ndarray, shape (F, 3)
        Hull triangles (indices into ``vertices``), outward oriented.
    mesh_vertices, mesh_faces : np.ndarray
        The original (uncut) mesh in the link frame, for exact-mesh distances.
    center : np.ndarray, shape (3,)
        Centre of the bounding sphere (link frame).
    radius : float
        Bounding sphere radius (m): every hull vertex is within it.
    planes : np.ndarray, shape (F, 4)
        The hull as half-spaces ``n . x <= o`` (rows ``n_x, n_y, n_z, o``, unit ``n``, link frame).
    """

    name: str
    link: str
    group: str
    vertices: np.ndarray
    faces: np.ndarray
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    center: np.ndarray
    radius: float
    planes: np.ndarray


def _slab_points(vertices: np.ndarray, edges: np.ndarray, normal: np.ndarray, offsets) -> list[np.ndarray]:
    """Points whose convex hull is each slab of a closed mesh cut by the planes ``normal . x = offset``.

    A slab's hull is the hull of the mesh vertices inside it plus the points where mesh edges cross
    its two planes (the vertices of the cap polygons), so no mesh clipping or capping is needed.
    """
    h = vertices @ normal
    a, b = h[edges[:, 0]], h[edges[:, 1]]
    crossings = {}
    for o in offsets:
        m = (a - o) * (b - o) < 0
        t = ((o - a[m]) / (b[m] - a[m]))[:, None]
        crossings[o] = vertices[edges[m, 0]] + t * (vertices[edges[m, 1]] - vertices[edges[m, 0]])
    bounds = [-np.inf, *sorted(offsets), np.inf]
    out = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        pts = [vertices[(h >= lo) & (h <= hi)]]
        pts += [crossings[o] for o in (lo, hi) if np.isfinite(o)]
        pts = np.concatenate(pts)
        if len(pts) < 4:
            raise ValueError(f"cut planes {list(offsets)} leave an empty slab between {lo} and {hi}")
        out.append(pts)
    return out


class HandGeometry:
    """The hand's collision bodies and the body pairs checked for self-collision.

    Parameters
    ----------
    hand : Hand

    Attributes
    ----------
    bodies : list[CollisionBody]
        In group order (palm pieces first for the Allegro).
    body_group : np.ndarray, shape (M,)
        Group index of each body.
    body_joint : np.ndarray, shape (M,)
        Pinocchio joint index that carries each body.
    body_placement : np.ndarray, shape (M, 4, 4)
        Pose of each body's (link) frame in its parent joint's frame.
    self_pairs : np.ndarray, shape (P, 2)
        Body index pairs checked for self-collision (different groups, not excluded).
    self_pair_column : np.ndarray, shape (P,)
        The column of ``hand.group_pairs`` each body pair contributes to.
    """

    def __init__(self, hand: Hand):
        import trimesh

        self.hand = hand
        cuts = {c.link: c for c in hand.spec.cuts}
        visuals: dict[str, list] = {}
        for g in hand.visual_model.geometryObjects:
            frame = hand.model.frames[g.parentFrame].name
            visuals.setdefault(frame, []).append(g)
        bodies = []
        joint, placement = [], []
        for link in hand.link_names:
            objs = visuals.get(link)
            if not objs:
                raise ValueError(f"link {link!r} of hand {hand.name!r} has no visual mesh in the URDF")
            meshes = []
            for g in objs:
                m = trimesh.load(g.meshPath, force="mesh", process=True)
                m.apply_scale(np.asarray(g.meshScale))
                # geometry placement is relative to the parent *joint*; express it in the link frame
                fM = hand.model.frames[g.parentFrame].placement
                m.apply_transform((fM.inverse() * g.placement).homogeneous)
                meshes.append(m)
            mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
            pieces = [np.asarray(mesh.vertices)]
            if link in cuts:
                c = cuts[link]
                pieces = _slab_points(pieces[0], mesh.edges_unique, np.asarray(c.normal), c.offsets)
            for k, piece in enumerate(pieces):
                hull = trimesh.convex.convex_hull(piece)
                v = np.asarray(hull.vertices, dtype=np.float64)
                c = 0.5 * (v.min(0) + v.max(0))
                n = np.asarray(hull.face_normals, dtype=np.float64)
                planes = np.unique(np.round(np.c_[n, np.einsum("ij,ij->i", n, v[hull.faces[:, 0]])], 12), axis=0)
                bodies.append(
                    CollisionBody(
                        name=link if len(pieces) == 1 else f"{link}#{k}",
                        link=link,
                        group=hand.link_group[link],
                        vertices=v,
                        faces=np.asarray(hull.faces, dtype=np.int64),
                        mesh_vertices=np.asarray(mesh.vertices, dtype=np.float64),
                        mesh_faces=np.asarray(mesh.faces, dtype=np.int64),
                        center=c,
                        radius=float(np.linalg.norm(v - c, axis=1).max()),
                        planes=planes,
                    )
                )
                frame = hand.model.frames[hand.frame_ids[link]]
                joint.append(frame.parentJoint)
                placement.append(frame.placement.homogeneous)
        self.bodies: list[CollisionBody] = bodies
        self.body_names = [b.name for b in bodies]
        self.body_group = np.array([hand.groups.index(b.group) for b in bodies])
        self.body_joint = np.array(joint)
        self.body_placement = np.stack(placement)
        self._build_pairs()

    def _build_pairs(self) -> None:
        hand, bodies = self.hand, self.bodies
        by_name = {}
        for i, b in enumerate(bodies):
            for key in (b.name, b.link, b.group):
                by_name.setdefault(key, set()).add(i)
        excluded = set()
        for a, b in hand.spec.exclude:
            for key in (a, b):
                if key not in by_name:
                    raise ValueError(f"{hand.spec.source}: excluded pair names unknown body or group {key!r}")
            excluded |= {frozenset((i, j)) for i in by_name[a] for j in by_name[b]}
        col = {frozenset(p): k for k, p in enumerate(hand.group_pairs)}
        pairs, cols = [], []
        for i in range(len(bodies)):
            for j in range(i + 1, len(bodies)):
                if bodies[i].group == bodies[j].group or frozenset((i, j)) in excluded:
                    continue
                pairs.append((i, j))
                cols.append(col[frozenset((bodies[i].group, bodies[j].group))])
        empty = [f"{a}-{b}" for k, (a, b) in enumerate(hand.group_pairs) if k not in set(cols)]
        if empty:
            raise ValueError(f"{hand.spec.source}: no body pair left to check for group pairs {empty}")
        self.self_pairs = np.array(pairs, dtype=np.int64)
        self.self_pair_column = np.array(cols, dtype=np.int64)
        self.excluded_pairs = sorted(tuple(sorted(self.body_names[i] for i in p)) for p in excluded)

    def body_poses(self, Q) -> np.ndarray:
        """World pose of every body frame, ``(B, M, 4, 4)`` (Pinocchio FK)."""
        q, _ = self.hand.check_q(Q)
        oMi = self.hand.joint_placements(q)
        return oMi[:, self.body_joint] @ self.body_placement

    @cached_property
    def hash(self) -> str:
        """Geometry hash: the hand's description hash plus the hull vertices (to 0.1 µm)."""
        h = hashlib.sha256(self.hand.description_hash.encode())
        for b in self.bodies:
            h.update(b.name.encode())
            h.update(np.round(b.vertices, 7).tobytes())
        h.update(self.self_pairs.tobytes())
        return h.hexdigest()
