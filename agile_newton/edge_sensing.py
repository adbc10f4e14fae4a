"""The gap's near edge located with the trunk LiDAR: what a leap program reads without the mentor.

A forward ray (within :data:`HALF_ANGLE` of the trunk's heading, pointing below the horizon)
that reads no hit, or hits more than :data:`DROP` below the course surface, has passed over a
hole in it: the point where it crossed the surface level (z = 0) lies beyond the near edge. The
nearest such crossing over an episode's scans bounds the edge from beyond and closes on it as the
robot approaches, for the rays sweep the surface with every stride: with the default scan
(:mod:`agile_newton.lidar`, 20 x 20 rays) on the shipped bound it is within 2 cm of the edge from
about 2.3 m before it.

The rays are placed with the trunk's pose in the course frame, read from the simulator: it stands
for the robot's state estimate (the orientation from the IMU, the travel from odometry), which this
project does not model.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .lidar import Lidar
from .rotation import quat_rotate

HALF_ANGLE = math.radians(20.0)
"""Largest azimuth of a ray that looks for the edge, either side of the heading [rad]."""
DROP = 0.05
"""How far below the course surface a hit counts as a hole [m]."""
MIN_DESCENT = 0.02
"""Least downward component of a ray's world direction for it to cross the surface (unitless)."""


class LidarEdge:
    """Per-env estimate of the near edge's x [m] from each env's LiDAR scans over its episode.

    Args:
        lidar: The scanner whose scans :meth:`update` reads (its ray layout, mount and range).
        num_envs: Number of envs (E).
        device: Torch device of the scans.
    """

    def __init__(self, lidar: Lidar, num_envs: int, *, device: torch.device | str):
        directions = lidar.ray_directions.numpy()
        azimuth = np.arctan2(directions[:, 1], directions[:, 0])
        used = (np.abs(azimuth) <= HALF_ANGLE) & (directions[:, 2] < 0.0)
        self.rays = torch.as_tensor(np.flatnonzero(used), device=device)
        """Indices of the rays that look for the edge, ``(R,)``."""
        self._directions = torch.as_tensor(directions[used], dtype=torch.float32, device=device)
        self._mount = torch.as_tensor(np.array(lidar.mount.p), dtype=torch.float32, device=device)
        self.max_range = lidar.max_range
        """Range of a depth reading of 1 [m]."""
        self.edge = torch.full((num_envs,), math.inf, device=device)
        """Nearest surface crossing over a hole seen this episode, course x [m], ``(E,)``; inf where none."""

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the crossings seen by the envs in ``mask`` (``(E,)`` bool; default: all)."""
        if mask is None:
            self.edge.fill_(math.inf)
        else:
            self.edge.masked_fill_(mask, math.inf)

    def update(self, pose: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Take one scan per env (or of the envs in ``mask``) into the estimate.

        Args:
            pose: Trunk pose of the scan in the course frame, ``(E, 7)``: position [m] and
                quaternion (x, y, z, w).
            depth: The scans, normalised depths in [0, 1], ``(E, ray_count)``
                (:attr:`agile_newton.lidar.Lidar.depth`).
            mask: ``(E,)`` bool, the envs whose scan is new; default: all.
        """
        e, r = pose.shape[0], len(self.rays)
        quat = pose[:, None, 3:7].expand(e, r, 4).reshape(-1, 4)
        u = quat_rotate(quat, self._directions.repeat(e, 1)).view(e, r, 3)
        sensor = pose[:, :3] + quat_rotate(pose[:, 3:7], self._mount.expand(e, 3))
        reading = depth[:, self.rays]
        hit_z = sensor[:, 2:3] + reading * self.max_range * u[..., 2]
        descends = (u[..., 2] < -MIN_DESCENT) & (sensor[:, 2:3] > 0.0)  # above the surface
        hole = descends & ((reading >= 1.0) | (hit_z < -DROP))
        to_surface = sensor[:, 2:3] / (-u[..., 2]).clamp(min=MIN_DESCENT)
        crossing_x = sensor[:, 0:1] + to_surface * u[..., 0]
        nearest = torch.where(hole, crossing_x, math.inf).amin(dim=1)
        nearest = torch.nan_to_num(nearest, nan=math.inf, posinf=math.inf)
        if mask is not None:
            nearest = torch.where(mask, nearest, math.inf)
        torch.minimum(self.edge, nearest, out=self.edge)
