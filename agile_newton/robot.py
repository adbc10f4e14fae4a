"""The Unitree A1 as a Newton articulation, loaded from the URDF that PyBullet ships."""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from typing import Literal

import newton
import numpy as np
import warp as wp

JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{part}_joint" for leg in ("FR", "FL", "RR", "RL") for part in ("hip", "upper", "lower")
)
"""The 12 actuated joints in the order of the URDF, the motors and every joint-indexed array."""

LEG_NAMES: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Legs in motor order; leg ``k`` owns motors ``3k`` (abduction), ``3k+1`` (hip), ``3k+2`` (knee)."""

MOTOR_COUNT = 12
STANDING_POSE: tuple[float, ...] = (0.0, 0.9, -1.8) * 4
"""Standing joint angles [rad]: abduction 0, hip 0.9, knee -1.8 per leg."""

BASE_COORD_COUNT = 7
"""Joint coordinates of the floating base in ``joint_q``: position (3) and quaternion xyzw (4)."""
BASE_DOF_COUNT = 6
"""Degrees of freedom of the floating base in ``joint_qd``: linear (3) and angular (3) velocity."""

TRUNK_BODY = 0
"""Index of the trunk among the robot's bodies (the articulation root)."""

InertiaSource = Literal["pybullet", "urdf"]
"""Where the links' inertias come from.

* ``"urdf"``: the ``<inertial>`` elements of ``a1.urdf`` as written.
* ``"pybullet"``: what PyBullet's ``loadURDF`` gives with its default flags (as Google's
  locomotion code, the paper's, loads the A1): the URDF's masses and centres of mass, and each
  link's inertia recomputed by Bullet from the bounding box of its collision shapes, diagonal
  in the URDF's inertial frame (trunk: Ixx, Iyy, Izz 0.020, 0.034, 0.044 kg m^2 against the
  URDF's 0.017, 0.057, 0.065).
"""


def urdf_path() -> str:
    """Return the path of ``a1/a1.urdf`` inside the installed ``pybullet_data`` package."""
    import pybullet_data

    path = os.path.join(pybullet_data.getDataPath(), "a1", "a1.urdf")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"A1 URDF not found at {path}; is the 'pybullet' package installed?")
    return path


@functools.cache
def pybullet_inertials() -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Return, per URDF link name, the mass and inertia that PyBullet gives the A1 by default.

    The URDF is loaded with default ``loadURDF`` flags in a ``DIRECT`` client, and each link's
    ``getDynamicsInfo`` read: mass [kg], and the centre of mass [m] and inertia tensor about it
    [kg m^2], both in the link's URDF frame (PyBullet's diagonal rotated out of its inertial
    frame, which with these flags is the URDF's ``<inertial><origin>``). Fixed-joint links (IMU,
    shoulders, toes) are kept on their own, as PyBullet keeps them.
    """
    import pybullet as p

    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf_path(), flags=0, physicsClientId=client)
        names = {-1: p.getBodyInfo(body, physicsClientId=client)[0].decode()}
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            names[j] = p.getJointInfo(body, j, physicsClientId=client)[12].decode()
        inertials = {}
        for index, name in names.items():
            info = p.getDynamicsInfo(body, index, physicsClientId=client)
            mass, diagonal, com, orientation = info[0], info[2], info[3], info[4]
            rotation = np.array(p.getMatrixFromQuaternion(orientation), dtype=np.float64).reshape(3, 3)
            inertia = rotation @ np.diag(diagonal) @ rotation.T
            com = np.array(com, dtype=np.float64)
            com.setflags(write=False)
            inertia.setflags(write=False)
            inertials[name] = (float(mass), com, inertia)
        return inertials
    finally:
        p.disconnect(client)


_INERTIA_ENTRIES = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}


def _set_inertial(link: ET.Element, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    """Replace the ``<inertial>`` of ``link``: centre of mass ``com`` in the link frame, tensor about it."""
    for old in link.findall("inertial"):
        link.remove(old)
    inertial = ET.Element("inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(repr(float(x)) for x in com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(mass))
    entries = {name: repr(float(inertia[i, j])) for name, (i, j) in _INERTIA_ENTRIES.items()}
    ET.SubElement(inertial, "inertia", entries)
    link.insert(0, inertial)


@functools.cache
def collision_urdf(inertia: InertiaSource = "urdf") -> str:
    """Return the A1 URDF as XML text with the ``<visual>`` elements removed.

    The simulation needs only the collision primitives (boxes, cylinders, spheres); dropping the
    visual OBJ meshes keeps mesh loaders out of the simulation path.

    Args:
        inertia: Link inertias to write (:data:`InertiaSource`). With ``"pybullet"`` every
            link's ``<inertial>`` is replaced by :func:`pybullet_inertials`, link by link, so a
            loader that merges fixed-joint links combines them as it does the URDF's own.
    """
    if inertia not in ("pybullet", "urdf"):
        raise ValueError(f"inertia must be 'pybullet' or 'urdf', got {inertia!r}")
    root = ET.parse(urdf_path()).getroot()
    inertials = pybullet_inertials() if inertia == "pybullet" else None
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        if inertials is not None:
            _set_inertial(link, *inertials[link.get("name")])
    return ET.tostring(root, encoding="unicode")


def _origin(element: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation matrix of the ``<origin>`` child of ``element`` (identity if none)."""
    origin = element.find("origin")
    xyz = np.zeros(3)
    rpy = np.zeros(3)
    if origin is not None:
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    rotation = np.array(  # URDF convention: fixed axes x, y, z, i.e. Rz(yaw) Ry(pitch) Rx(roll)
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    return xyz, rotation


def link_inertials(inertia: InertiaSource = "urdf") -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Mass [kg], centre of mass [m] and inertia tensor about it [kg m^2] of each URDF link, by name.

    The centre of mass and the inertia tensor are in the link's frame; ``inertia`` names their
    source (:data:`InertiaSource`).
    """
    if inertia == "pybullet":
        return pybullet_inertials()
    if inertia != "urdf":
        raise ValueError(f"inertia must be 'pybullet' or 'urdf', got {inertia!r}")
    inertials = {}
    for link in ET.parse(urdf_path()).getroot().iter("link"):
        element = link.find("inertial")
        if element is None:
            continue
        com, rotation = _origin(element)
        tensor = np.zeros((3, 3))
        entries = element.find("inertia")
        for name, (i, j) in _INERTIA_ENTRIES.items():
            tensor[i, j] = tensor[j, i] = float(entries.get(name, 0.0))
        inertials[link.get("name")] = (
            float(element.find("mass").get("value")),
            com,
            rotation @ tensor @ rotation.T,
        )
    return inertials


@functools.cache
def merged_inertials(inertia: InertiaSource = "urdf") -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Return :func:`link_inertials` with every fixed-joint link merged into the link it hangs from.

    Keys are the links that remain once fixed joints are collapsed (the 13 bodies); values are
    the combined mass, centre of mass and inertia about that combined centre, in the remaining
    link's frame.
    """
    root = ET.parse(urdf_path()).getroot()
    fixed = {}
    for joint in root.findall("joint"):
        if joint.get("type") == "fixed":
            fixed[joint.find("child").get("link")] = (joint.find("parent").get("link"), *_origin(joint))
    parts: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {}
    for name, (mass, com, tensor) in link_inertials(inertia).items():
        while name in fixed:  # express the part in its parent's frame, up to a movable link
            name, offset, rotation = fixed[name]
            com, tensor = offset + rotation @ com, rotation @ tensor @ rotation.T
        parts.setdefault(name, []).append((mass, com, tensor))
    merged = {}
    for name, group in parts.items():
        mass = sum(m for m, _, _ in group)
        com = sum(m * c for m, c, _ in group) / mass
        tensor = sum(
            t + m * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com)) for m, c, t in group
        )
        com.setflags(write=False)
        tensor.setflags(write=False)
        merged[name] = (mass, com, tensor)
    return merged


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Return the lower and upper limits [rad] of the 12 motors, read from the URDF."""
    root = ET.parse(urdf_path()).getroot()
    by_name = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    lower = np.array([float(by_name[n].get("lower")) for n in JOINT_NAMES], dtype=np.float32)
    upper = np.array([float(by_name[n].get("upper")) for n in JOINT_NAMES], dtype=np.float32)
    return lower, upper


def add_a1(
    builder: newton.ModelBuilder, *, base_height: float = 0.30, inertia: InertiaSource = "urdf"
) -> None:
    """Add one A1 to ``builder`` in the standing pose, with its joints in effort mode.

    The joints get no built-in position or velocity drive (``target_ke = target_kd = 0``,
    :attr:`newton.JointTargetMode.EFFORT`): the torque comes only from ``Control.joint_f``.
    Self-collisions are off and fixed joints are collapsed, which leaves 13 bodies and 18
    degrees of freedom (6 floating-base, 12 motors).

    Args:
        builder: Builder of one world; the robot becomes its first articulation.
        base_height: Initial height of the trunk origin above z = 0 [m].
        inertia: Where the link inertias come from (:data:`InertiaSource`); the masses
            (12.458 kg in all) and centres of mass are the URDF's either way. Each body gets
            the inertia of its URDF links combined (:func:`merged_inertials`).
    """
    first_body = builder.body_count
    builder.add_urdf(
        collision_urdf(inertia),
        xform=wp.transform(wp.vec3(0.0, 0.0, base_height), wp.quat_identity()),
        floating=True,
        enable_self_collisions=False,
        collapse_fixed_joints=True,
    )
    # Newton 1.8's collapse_fixed_joints adds a merged link's inertia shifted to the joint origin,
    # not to the combined centre of mass (a shank with its toe gets 5.4e-3 kg m^2 instead of the
    # URDF's 3.4e-3); masses and centres of mass it combines correctly. Set the combined tensors.
    merged = merged_inertials(inertia)
    for body in range(first_body, builder.body_count):
        mass, com, tensor = merged[builder.body_label[body].rsplit("/", 1)[-1]]
        if not (
            np.isclose(builder.body_mass[body], mass) and np.allclose(builder.body_com[body], com, atol=1e-6)
        ):
            raise RuntimeError(f"unexpected mass or centre of mass of body {builder.body_label[body]!r}")
        builder.body_inertia[body] = wp.mat33(tensor)
        builder.body_inv_inertia[body] = wp.inverse(wp.mat33(tensor))
    first_coord = len(builder.joint_q) - MOTOR_COUNT
    first_dof = builder.joint_dof_count - MOTOR_COUNT
    builder.joint_q[first_coord:] = list(STANDING_POSE)
    for dof in range(first_dof, first_dof + MOTOR_COUNT):
        builder.joint_target_mode[dof] = int(newton.JointTargetMode.EFFORT)
        builder.joint_target_ke[dof] = 0.0
        builder.joint_target_kd[dof] = 0.0


def toe_spheres(model: newton.Model, body_count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The toe spheres among the shapes of the first ``body_count`` bodies (one env's robot).

    Returns:
        Body index ``(F,)``, sphere centre in its body's frame ``(F, 3)`` [m] and radius ``(F,)``
        [m] of each foot.

    Raises:
        ValueError: A body has more than one sphere shape, or none has any.
    """
    shape_body = model.shape_body.numpy()
    spheres = np.flatnonzero(
        (model.shape_type.numpy() == int(newton.GeoType.SPHERE))
        & (shape_body >= 0)
        & (shape_body < body_count)
    )
    bodies = shape_body[spheres]
    if spheres.size == 0 or np.unique(bodies).size != spheres.size:
        raise ValueError(f"expected one toe sphere per foot body, got spheres on bodies {bodies.tolist()}")
    return bodies, model.shape_transform.numpy()[spheres, :3], model.shape_scale.numpy()[spheres, 0]
