"""Build a MuJoCo model of a hand from its URDF and the ground truth's convex hulls.

MuJoCo parses the URDF itself (its own kinematics, an independent check of ours); the URDF's
geometry is dropped and every :class:`~ompl_handnet.geometry.CollisionBody` is added as a mesh geom
whose vertices are the hull's, so MuJoCo collides exactly the bodies the ground truth measures.
Joints are position-controlled (one ``position`` actuator per joint, range = joint limits).
"""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from ..geometry import HandGeometry
from ..hand import Hand

__all__ = ["build_mjcf", "load_model", "joint_qpos_index", "PROBE_BODY", "OBSTACLE_PREFIX"]

#: mocap body carrying a tiny sphere, used to measure point distances with mj_geomDistance
PROBE_BODY = "probe"
PROBE_RADIUS = 1e-4  # m; added back to every probe distance
#: obstacle spheres are mocap bodies and geoms named obstacle_<i>
OBSTACLE_PREFIX = "obstacle_"

_GROUP_RGBA = {
    "palm": "0.55 0.55 0.6 1",
    "thumb": "0.85 0.45 0.3 1",
    "index": "0.3 0.6 0.85 1",
    "middle": "0.35 0.75 0.45 1",
    "ring": "0.8 0.7 0.3 1",
}


def _urdf_without_geometry(hand: Hand) -> str:
    root = ET.fromstring(hand.urdf_path.read_text())
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    mj = ET.SubElement(root, "mujoco")
    # balanceinertia: some URDF inertias violate the triangle inequality MuJoCo enforces
    ET.SubElement(mj, "compiler", discardvisual="true", fusestatic="false", strippath="true", angle="radian",
                  balanceinertia="true")
    return ET.tostring(root, encoding="unicode")


def build_mjcf(
    hand: Hand,
    geometry: HandGeometry | None = None,
    kp: float = 20.0,
    damping: float = 0.5,
    timestep: float = 0.001,
    obstacles=None,
    meshes=None,
) -> str:
    """MJCF text of the hand: URDF kinematics, hull geoms, position actuators, a point probe.

    Parameters
    ----------
    kp : position gain of each joint actuator (N m / rad).
    damping : joint damping (N m s / rad).
    timestep : simulation step (s).
    obstacles : a :class:`~ompl_handnet.planning.scene.Scene` (optional): each sphere becomes a mocap
        body ``obstacle_<i>`` (moved with ``data.mocap_pos``) carrying a colliding sphere geom of the
        same radius (points of radius 0 get 1 mm, to be visible and to register contacts).
    meshes : list of ``(name, trimesh.Trimesh, (4, 4) pose, collide)`` (optional): static mesh bodies;
        ``collide=False`` makes one visual only (MuJoCo collides a mesh's convex hull, which is not the
        shape of a non-convex object: use its point cloud in ``obstacles`` for contacts then).
    """
    import mujoco

    geometry = geometry or HandGeometry(hand)
    m0 = mujoco.MjModel.from_xml_string(_urdf_without_geometry(hand))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "hand.xml")
        mujoco.mj_saveLastXML(path, m0)
        root = ET.parse(path).getroot()

    root.set("model", hand.name)
    compiler = root.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(root, "compiler")
    compiler.set("balanceinertia", "true")
    opt = root.find("option")
    if opt is None:
        opt = ET.SubElement(root, "option")
    opt.set("timestep", repr(timestep))
    opt.set("gravity", "0 0 0")  # the hand is position-controlled; gravity only adds a steady-state error
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    # a light backdrop for rendering (no effect on physics)
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient",
                  rgb1="1 1 1", rgb2="0.82 0.85 0.9", width="64", height="64")
    bodies = {b.get("name"): b for b in root.iter("body")}
    pieces: dict[str, int] = {}
    for k, body in enumerate(geometry.bodies):
        if body.link not in bodies:
            raise ValueError(f"MuJoCo model of {hand.name!r} has no body named {body.link!r}")
        mesh = f"hull_{k}"
        ET.SubElement(asset, "mesh", name=mesh, vertex=" ".join(f"{v:.9g}" for v in body.vertices.ravel()))
        rgba = np.array(_GROUP_RGBA.get(body.group, "0.7 0.7 0.7 1").split(), dtype=float)
        piece = pieces[body.link] = pieces.get(body.link, -1) + 1
        rgba[:3] = np.clip(rgba[:3] + 0.12 * piece, 0, 1)  # slabs of a cut link in lighter shades
        ET.SubElement(
            bodies[body.link], "geom", name=body.name, type="mesh", mesh=mesh,
            rgba=" ".join(f"{c:.3g}" for c in rgba), group="0",
        )
    for j in root.iter("joint"):
        j.set("damping", repr(damping))
    # contacts: same-group bodies and the hand's excluded pairs never collide (as in the ground truth)
    contact = ET.SubElement(root, "contact")
    names = [b.link for b in geometry.bodies]
    skip = set()
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            if a != b and (geometry.bodies[i].group == geometry.bodies[j].group):
                skip.add(tuple(sorted((a, b))))
    for a, b in geometry.excluded_pairs:
        la, lb = a.split("#")[0], b.split("#")[0]
        skip.add(tuple(sorted((la, lb))))
    for a, b in sorted(skip):
        ET.SubElement(contact, "exclude", body1=a, body2=b)
    act = ET.SubElement(root, "actuator")
    for name, lo, hi in zip(hand.joint_names, hand.lower, hand.upper):
        ET.SubElement(act, "position", name=name, joint=name, kp=repr(kp), ctrlrange=f"{float(lo):.9g} {float(hi):.9g}", ctrllimited="true")
    world = root.find("worldbody")
    probe = ET.SubElement(world, "body", name=PROBE_BODY, mocap="true", pos="1 1 1")
    ET.SubElement(probe, "geom", name=PROBE_BODY, type="sphere", size=repr(PROBE_RADIUS),
                  contype="0", conaffinity="0", rgba="1 0 0 1", group="3")
    ET.SubElement(world, "light", pos="0.3 0 0.5", dir="-0.5 0 -1", directional="true")
    if obstacles is not None:
        for i, (c, r) in enumerate(zip(obstacles.points, obstacles.radii)):
            b = ET.SubElement(world, "body", name=f"{OBSTACLE_PREFIX}{i}", mocap="true", pos=" ".join(f"{v:.9g}" for v in c))
            ET.SubElement(b, "geom", name=f"{OBSTACLE_PREFIX}{i}", type="sphere", size=repr(max(float(r), 1e-3)),
                          rgba="0.85 0.2 0.2 1", group="1")
    for name, mesh, pose, collide in meshes or []:
        asset_name = f"mesh_{name}"
        ET.SubElement(asset, "mesh", name=asset_name, vertex=" ".join(f"{v:.9g}" for v in np.asarray(mesh.vertices).ravel()),
                      face=" ".join(str(int(f)) for f in np.asarray(mesh.faces).ravel()))
        T = np.asarray(pose, dtype=float)
        quat = _quat(T[:3, :3])
        b = ET.SubElement(world, "body", name=f"{OBSTACLE_PREFIX}mesh_{name}", pos=" ".join(f"{v:.9g}" for v in T[:3, 3]),
                          quat=" ".join(f"{v:.9g}" for v in quat))
        ET.SubElement(b, "geom", name=f"{OBSTACLE_PREFIX}mesh_{name}", type="mesh", mesh=asset_name,
                      rgba="0.95 0.8 0.3 0.55" if not collide else "0.95 0.8 0.3 1",
                      contype="1" if collide else "0", conaffinity="1" if collide else "0", group="1")
    return ET.tostring(root, encoding="unicode")


def _quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> MuJoCo quaternion (w, x, y, z)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def load_model(hand: Hand | str = "allegro_left", geometry: HandGeometry | None = None, **kwargs):
    """Compile :func:`build_mjcf` into a ``mujoco.MjModel``."""
    import mujoco

    hand = hand if isinstance(hand, Hand) else Hand.load(hand)
    return mujoco.MjModel.from_xml_string(build_mjcf(hand, geometry, **kwargs))


def joint_qpos_index(model, hand: Hand) -> np.ndarray:
    """``idx[i]``: MuJoCo qpos address of the hand's canonical joint i (``qpos[idx] = q``), by name."""
    import mujoco

    idx = []
    for name in hand.joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"MuJoCo model has no joint {name!r}")
        idx.append(model.jnt_qposadr[jid])
    return np.array(idx)
