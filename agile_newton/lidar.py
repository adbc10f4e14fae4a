"""Batched LiDAR on the robot trunk, one scan per env, against that env's course boxes.

Sensor frame: the sensor sits at ``mount_offset`` in the trunk frame (default
:data:`MOUNT_OFFSET`, at the front top edge of the A1 trunk, whose box is
0.267 x 0.194 x 0.114 m) with the trunk's axes: +x forward, +y left, +z up.

Ray layout: ``elevation_count`` x ``azimuth_count`` rays (default 20 x 20), flattened
elevation-major, ray ``i = k * azimuth_count + j`` with

- elevation ``-90 deg + 180 deg * k / elevation_count`` (k = 0 straight down; with 20
  rows, 9 deg steps up to +81 deg, k = 10 horizontal),
- azimuth ``360 deg * j / azimuth_count`` counter-clockwise about +z from +x (j = 0
  forward; with 20 columns, 18 deg steps, j = 5 left, j = 10 back, j = 15 right),

so ray 0 (and the whole row k = 0) points straight down and, with 20 x 20 rays, ray 200
is the forward horizontal one. Direction: ``(cos el cos az, cos el sin az, sin el)``.

Reading: hit distance divided by ``max_range`` (default :data:`MAX_RANGE`), clipped to
[0, 1]; a miss, or a hit beyond ``max_range``, reads 1; a sensor inside a box reads 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import newton
import numpy as np
import warp as wp

from kernels.lidar import lidar_frames, lidar_scan

MOUNT_OFFSET = (0.15, 0.0, 0.06)
"""Default sensor position in the trunk frame [m]: front top edge of the A1 trunk."""
MAX_RANGE = 5.0
"""Default range that reads 1 [m]."""
AZIMUTH_COUNT = 20
"""Default number of azimuth columns (360 deg horizontal field of view)."""
ELEVATION_COUNT = 20
"""Default number of elevation rows (180 deg vertical field of view)."""


def ray_angles(
    *, azimuth_count: int = AZIMUTH_COUNT, elevation_count: int = ELEVATION_COUNT
) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation of each ray, in the module's ray layout.

    Args:
        azimuth_count: Number of azimuth columns.
        elevation_count: Number of elevation rows.

    Returns:
        ``(azimuth, elevation)`` [rad], each of shape [elevation_count * azimuth_count].
    """
    if azimuth_count < 1:
        raise ValueError(f"azimuth_count must be at least 1, got {azimuth_count}")
    if elevation_count < 1:
        raise ValueError(f"elevation_count must be at least 1, got {elevation_count}")
    azimuth = 2.0 * np.pi * np.arange(azimuth_count) / azimuth_count
    elevation = -0.5 * np.pi + np.pi * np.arange(elevation_count) / elevation_count
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    return az.ravel(), el.ravel()


def ray_directions(
    *, azimuth_count: int = AZIMUTH_COUNT, elevation_count: int = ELEVATION_COUNT
) -> np.ndarray:
    """Unit ray directions in the sensor frame, shape [ray_count, 3], in the module's ray layout."""
    az, el = ray_angles(azimuth_count=azimuth_count, elevation_count=elevation_count)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


class Lidar:
    """Per-env LiDAR scans of the course, computed in two kernel launches (the frames, the rays).

    Each env's rays are tested against the course boxes listed for that env only (the
    other envs' boxes and the robot's bodies are not seen). The boxes must be static
    (``body=-1``), so their shape transforms are world-frame poses; moving them with
    :class:`agile_newton.course.CourseState` is seen by the next :meth:`compute`.

    Args:
        model: Finalized model, one world per env.
        course_shape_ids: Global shape index of each env's course boxes, ``int32``,
            shape [num_envs, box_count] (:attr:`agile_newton.course.CourseState.shape_ids`).
        sensor_body: Index of the sensor-carrying body (the trunk) in the per-world
            builder; world ``w``'s is body ``model.body_world_start[w] + sensor_body``.
        mount_offset: Sensor position in that body's frame [m].
        max_range: Range that reads 1 [m].
        azimuth_count: Number of azimuth columns.
        elevation_count: Number of elevation rows.
    """

    def __init__(
        self,
        model: newton.Model,
        course_shape_ids: wp.array,
        *,
        sensor_body: int = 0,
        mount_offset: Sequence[float] = MOUNT_OFFSET,
        max_range: float = MAX_RANGE,
        azimuth_count: int = AZIMUTH_COUNT,
        elevation_count: int = ELEVATION_COUNT,
    ):
        num_envs = model.world_count
        if (
            course_shape_ids.ndim != 2
            or course_shape_ids.shape[0] != num_envs
            or course_shape_ids.dtype != wp.int32
        ):
            raise ValueError(
                f"course_shape_ids must be an int32 array of shape ({num_envs}, box_count), "
                f"got {course_shape_ids.dtype.__name__} {course_shape_ids.shape}"
            )
        if course_shape_ids.device != model.device:
            raise ValueError(
                f"course_shape_ids must be on device {model.device}, got {course_shape_ids.device}"
            )
        starts = model.body_world_start.numpy()
        body_counts = starts[1 : num_envs + 1] - starts[:num_envs]
        if sensor_body < 0 or np.any(sensor_body >= body_counts):
            raise ValueError(
                f"sensor_body must index a body of every world (counts {body_counts}), got {sensor_body}"
            )
        if len(mount_offset) != 3 or not np.all(np.isfinite(mount_offset)):
            raise ValueError(f"mount_offset must be 3 finite values, got {mount_offset}")
        if not (np.isfinite(max_range) and max_range > 0.0):
            raise ValueError(f"max_range must be positive and finite, got {max_range}")

        device = model.device
        self.model = model
        """The model whose shapes are scanned."""
        self.course_shape_ids = course_shape_ids
        """Global shape index of each env's course boxes, shape [num_envs, box_count]."""
        self.sensor_bodies = wp.array(starts[:num_envs] + sensor_body, dtype=wp.int32, device=device)
        """Global index of each env's sensor body, shape [num_envs]."""
        self.mount = wp.transform(wp.vec3(*(float(v) for v in mount_offset)), wp.quat_identity())
        """Sensor pose in the sensor body's frame [m, unitless quaternion]."""
        self.max_range = float(max_range)
        """Range that reads 1 [m]."""
        self.ray_directions = wp.array(
            ray_directions(azimuth_count=azimuth_count, elevation_count=elevation_count),
            dtype=wp.vec3,
            device=device,
        )
        """Unit ray directions in the sensor frame, shape [ray_count]."""
        self.depth = wp.ones((num_envs, self.ray_directions.shape[0]), dtype=wp.float32, device=device)
        """Latest scans, normalised depth in [0, 1], shape [num_envs, ray_count]; torch-viewable."""
        self._all_envs = wp.full(num_envs, True, dtype=wp.bool, device=device)
        box_count = course_shape_ids.shape[1]
        self._sensor_rotation = wp.zeros(num_envs, dtype=wp.quat, device=device)
        self._box_rotation = wp.zeros((num_envs, box_count), dtype=wp.quat, device=device)
        self._box_origin = wp.zeros((num_envs, box_count), dtype=wp.vec3, device=device)
        self._aligned = wp.zeros(num_envs, dtype=wp.int32, device=device)

    @property
    def ray_count(self) -> int:
        """Rays per scan."""
        return self.ray_directions.shape[0]

    def compute(self, body_q: wp.array, *, env_mask: wp.array | None = None) -> wp.array:
        """Scan every env (or the masked ones) from the current body poses.

        Args:
            body_q: Body poses in the world frame (``state.body_q``), shape [body_count].
            env_mask: Boolean array of shape [num_envs]: scan only these envs, the
                others keep their last depths. ``None`` scans every env.

        Returns:
            :attr:`depth`, overwritten in place.

        Raises:
            ValueError: ``body_q`` does not hold one pose per model body.
        """
        if body_q.shape != (self.model.body_count,) or body_q.dtype != wp.transform:
            raise ValueError(
                f"body_q must be a transform array of shape ({self.model.body_count},), "
                f"got {body_q.dtype.__name__} {body_q.shape}"
            )
        mask = self._all_envs if env_mask is None else env_mask
        model, shapes = self.model, self.course_shape_ids
        frames = [self._sensor_rotation, self._box_rotation, self._box_origin, self._aligned]
        wp.launch(
            lidar_frames,
            dim=self.depth.shape[0],
            inputs=[body_q, self.sensor_bodies, self.mount, shapes, model.shape_transform, model.shape_scale]
            + [mask],
            outputs=frames,
            device=model.device,
        )
        wp.launch(
            lidar_scan,
            dim=self.depth.shape,
            inputs=[*frames, self.ray_directions, shapes, model.shape_scale, self.max_range, mask],
            outputs=[self.depth],
            device=model.device,
        )
        return self.depth
