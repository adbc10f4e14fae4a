"""The Unitree A1 as a Newton articulation, loaded from the URDF that PyBullet ships."""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET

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


def urdf_path() -> str:
    """Return the path of ``a1/a1.urdf`` inside the installed ``pybullet_data`` package."""
    import pybullet_data  # noqa: PLC0415  (optional heavy import, only needed to locate the file)

    path = os.path.join(pybullet_data.getDataPath(), "a1", "a1.urdf")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"A1 URDF not found at {path}; is the 'pybullet' package installed?")
    return path


@functools.cache
def collision_urdf() -> str:
    """Return the A1 URDF as XML text with the ``<visual>`` elements removed.

    The simulation needs only the collision primitives (boxes, cylinders, spheres); dropping the
    visual OBJ meshes keeps mesh loaders out of the simulation path.
    """
    root = ET.parse(urdf_path()).getroot()
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    return ET.tostring(root, encoding="unicode")


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Return the lower and upper limits [rad] of the 12 motors, read from the URDF."""
    root = ET.parse(urdf_path()).getroot()
    by_name = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    lower = np.array([float(by_name[n].get("lower")) for n in JOINT_NAMES], dtype=np.float32)
    upper = np.array([float(by_name[n].get("upper")) for n in JOINT_NAMES], dtype=np.float32)
    return lower, upper


def add_a1(builder: newton.ModelBuilder, *, base_height: float = 0.30) -> None:
    """Add one A1 to ``builder`` in the standing pose, with its joints in effort mode.

    The joints get no built-in position or velocity drive (``target_ke = target_kd = 0``,
    :attr:`newton.JointTargetMode.EFFORT`): the torque comes only from ``Control.joint_f``.
    Self-collisions are off and fixed joints are collapsed, which leaves 13 bodies and 18
    degrees of freedom (6 floating-base, 12 motors).

    Args:
        builder: Builder of one world; the robot becomes its first articulation.
        base_height: Initial height of the trunk origin above z = 0 [m].
    """
    builder.add_urdf(
        collision_urdf(),
        xform=wp.transform(wp.vec3(0.0, 0.0, base_height), wp.quat_identity()),
        floating=True,
        enable_self_collisions=False,
        collapse_fixed_joints=True,
    )
    first_coord = len(builder.joint_q) - MOTOR_COUNT
    first_dof = builder.joint_dof_count - MOTOR_COUNT
    builder.joint_q[first_coord:] = list(STANDING_POSE)
    for dof in range(first_dof, first_dof + MOTOR_COUNT):
        builder.joint_target_mode[dof] = int(newton.JointTargetMode.EFFORT)
        builder.joint_target_ke[dof] = 0.0
        builder.joint_target_kd[dof] = 0.0
