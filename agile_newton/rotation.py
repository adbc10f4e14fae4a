"""Unit quaternions (xyzw, Newton's order) acting on vectors and poses, batched in torch.

Every function broadcasts over leading dimensions; NumPy callers convert with
:func:`torch.as_tensor` and ``.numpy()``.
"""

from __future__ import annotations

import torch


def quat_rotate(quat: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` (``(..., 3)``) by unit quaternions ``quat`` (xyzw, ``(..., 4)``).

    Body-frame vectors go into the world frame of a body whose orientation is ``quat``.
    """
    q_vec, v = torch.broadcast_tensors(quat[..., :3], v)
    w = quat[..., 3:4]
    t = 2.0 * torch.linalg.cross(q_vec, v)
    return v + w * t + torch.linalg.cross(q_vec, t)


def quat_rotate_inverse(quat: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate world vectors ``v`` (``(..., 3)``) into the frames of ``quat`` (xyzw, ``(..., 4)``)."""
    return quat_rotate(torch.cat((-quat[..., :3], quat[..., 3:4]), dim=-1), v)


def transform_points(pose: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """World positions [m] of points ``local`` (``(..., 3)``) given in frames ``pose`` (``(..., 7)``).

    A pose is a position [m], then an orientation xyzw.
    """
    return pose[..., :3] + quat_rotate(pose[..., 3:7], local)


def quat_to_roll_pitch(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll and pitch [rad] of :func:`quat_to_rpy`, without the yaw (what an IMU's attitude reads)."""
    x, y, z, w = quat.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def quat_to_yaw(quat: torch.Tensor) -> torch.Tensor:
    """Yaw [rad] of :func:`quat_to_rpy`, without the roll and pitch (the heading)."""
    x, y, z, w = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_to_rpy(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Roll, pitch and yaw [rad] (intrinsic z-y'-x'' angles) of unit quaternions (xyzw, ``(..., 4)``).

    Returns:
        ``(roll, pitch, yaw)``, each of shape ``(...)``; pitch in [-pi/2, pi/2].
    """
    return (*quat_to_roll_pitch(quat), quat_to_yaw(quat))
