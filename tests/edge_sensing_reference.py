"""The torch formulation of the LiDAR edge estimate, the reference its Warp kernels reproduce to the bit.

:class:`TorchLidarEdge` is :class:`agile_newton.edge_sensing.LidarEdge` with its scan read and its
estimate carried on by batched torch operations, as the env computed them before the kernels of
:mod:`kernels.edge_sensing` took that work over; ``tests/test_edge_sensing.py`` runs both on the same
scans and compares every estimate.
"""

import math

import torch

from agile_newton.edge_sensing import (
    DROP,
    FACE_FOOT,
    FACE_HOLD_STEPS,
    FACE_REACQUIRE_STEPS,
    FACE_STEP_TOLERANCE,
    LEVEL_AGREEMENT,
    LEVEL_SHARE,
    MAX_FACE_STEP,
    MAX_LATERAL,
    MIN_DESCENT,
    LidarEdge,
    ScanBounds,
)
from agile_newton.sensors import level_rotation


class TorchLidarEdge(LidarEdge):
    """:class:`LidarEdge` computed in torch."""

    def update(
        self,
        imu: torch.Tensor,
        depth: torch.Tensor,
        travel: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> None:
        """Take one scan per env (or of the envs in ``mask``) into the estimates.

        Args:
            imu: IMU readings of the scan, ``(E, 5)``: roll and pitch [rad] first
                (:attr:`agile_newton.sensors.SensorView.imu`).
            depth: The scans, normalised depths in [0, 1], ``(E, ray_count)``
                (:attr:`agile_newton.lidar.Lidar.depth`).
            travel: The trunk's forward travel since the last scan from another source [m], ``(E,)``
                (the leg odometry's), taken where the faces' range does not give it.
            mask: ``(E,)`` bool, the envs whose scan is new; default: all.
        """
        scan = self.bounds(imu, depth)
        step = self.face - scan.face  # per ray
        expected = (self.face_speed * self.dt)[:, None]
        raw = torch.isfinite(step) & (step.abs() <= MAX_FACE_STEP)
        consistent = raw & ((step - expected).abs() <= FACE_STEP_TOLERANCE)
        # with no speed held, or none of the rays consistent with it for FACE_REACQUIRE_STEPS scans
        # (a wrong one held), every ray that saw a face again counts
        lost = (self._face_age >= FACE_REACQUIRE_STEPS)[:, None]
        fresh = (torch.isnan(expected) | lost) & ~consistent.any(dim=1, keepdim=True)
        same = torch.where(fresh, raw, consistent)
        seen = same.any(dim=1)
        face_travel = torch.nanmedian(torch.where(same, step, math.nan), dim=1).values
        age = torch.where(seen, 0, self._face_age + 1)
        held = torch.where(age <= FACE_HOLD_STEPS, self.face_speed, math.nan)
        face_speed = torch.where(seen, face_travel / self.dt, held)
        # the travel: the faces' range change, else at the speed held from them, else the other source's
        other = torch.nan_to_num(travel, nan=0.0, posinf=0.0, neginf=0.0)
        moved = torch.where(seen, face_travel, torch.where(torch.isfinite(held), held * self.dt, other))

        carried = self.distance - moved
        bounded = torch.minimum(carried, scan.upper)
        bounded = torch.where(torch.isfinite(bounded), torch.maximum(bounded, scan.lower), bounded)
        # once the trunk has passed an edge, what the scan sees ahead is not that edge
        distance = torch.where(self.distance > 0.0, bounded, carried)
        far_carried = self.far_distance - moved
        # beyond every hole seen short of ground beyond the gap (the course's end is a hole too)
        last_hole = torch.where(torch.isfinite(scan.beyond), scan.last_hole, -math.inf)
        far_bounded = torch.maximum(torch.nan_to_num(far_carried, nan=-math.inf, posinf=-math.inf), last_hole)
        far_bounded = torch.maximum(far_bounded, bounded)  # and beyond the near edge
        far_bounded = torch.where(torch.isfinite(bounded), far_bounded, math.inf)
        far = torch.where(self.far_distance > 0.0, far_bounded, far_carried)

        if mask is None:
            mask = torch.ones_like(seen)
        for value, new in (
            (self.distance, distance),
            (self.far_distance, far),
            (self.face_speed, face_speed),
            (self._face_age, age),
        ):
            value.copy_(torch.where(mask, new, value))
        self.face.copy_(torch.where(mask[:, None], scan.face, self.face))

    def sensor_height(self, rotation: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The sensor's height over the course surface from the steep rays [m], ``(E,)``.

        Returns:
            ``(height, level)``: the median drop of the steep rays (NaN where none hit), and whether
            at least :data:`LEVEL_SHARE` of them agree with it within :data:`LEVEL_AGREEMENT` (the
            scan sees level ground below the robot).
        """
        u_z = torch.einsum("ej,rj->er", rotation[:, 2], self._directions[self.steep_rays])
        reading = depth[:, self.steep_rays]
        drop = reading * self.max_range * -u_z
        drop = torch.where((reading < 1.0) & (u_z < -MIN_DESCENT), drop, math.nan)
        height = torch.nanmedian(drop, dim=1).values
        agree = ((drop - height[:, None]).abs() <= LEVEL_AGREEMENT).float().mean(dim=1)
        return height, agree >= LEVEL_SHARE

    def bounds(self, imu: torch.Tensor, depth: torch.Tensor) -> ScanBounds:
        """What one scan says about the edges and the faces ahead (:class:`ScanBounds`)."""
        rotation = level_rotation(imu[:, 0], imu[:, 1])  # (E, 3, 3), trunk to level frame
        u = torch.einsum("eij,rj->eri", rotation, self._directions[self.rays])  # (E, R, 3)
        mount = (rotation @ self._mount)[:, None]  # the sensor relative to the trunk, (E, 1, 3)
        height, level = self.sensor_height(rotation, depth)
        height = height[:, None]
        reading = depth[:, self.rays]
        depth_m = reading * self.max_range
        hit_ahead = mount[..., 0] + depth_m * u[..., 0]
        hit_z = height - depth_m * -u[..., 2]  # above the surface
        to_surface = height / (-u[..., 2]).clamp(min=MIN_DESCENT)  # along the ray to the surface level
        # a ray that would reach the surface level within range (a miss beyond it says nothing)
        # (the edges only from a scan over level ground, whose height is sure)
        descends = (
            (u[..., 2] < -MIN_DESCENT) & (height > 0.0) & (to_surface < self.max_range) & level[:, None]
        )
        hit = reading < 1.0
        crossing = mount[..., 0] + to_surface * u[..., 0]
        aside = mount[..., 1] + to_surface * u[..., 1]
        # a hole straight ahead: the course's sides, seen by the outer rays far ahead, are none
        hole = descends & (~hit | (hit_z < -DROP)) & (aside.abs() <= MAX_LATERAL)
        inf = torch.full_like(crossing, math.inf)
        upper = torch.where(hole, crossing, inf).amin(dim=1)
        upper = torch.nan_to_num(upper, nan=math.inf, posinf=math.inf)
        face = torch.where(hit & (height > 0.0) & (hit_z.abs() > DROP), hit_ahead, inf)
        ground = descends & hit & (hit_z.abs() <= DROP)
        seen_hole = torch.isfinite(upper)[:, None]
        before = ground & seen_hole & (hit_ahead < upper[:, None])
        # ground beyond the hole, but not a face's foot at the surface level (the hurdle's near face)
        on_face = ((hit_ahead[:, :, None] - face[:, None, :]).abs() <= FACE_FOOT).any(dim=2)
        after = ground & seen_hole & (hit_ahead > upper[:, None]) & ~on_face
        lower = torch.where(before, hit_ahead, -inf).amax(dim=1)
        beyond = torch.where(after, hit_ahead, inf).amin(dim=1)
        last_hole = torch.where(hole & (crossing < beyond[:, None]), crossing, -inf).amax(dim=1)

        def clean(value: torch.Tensor, nan: float) -> torch.Tensor:
            return torch.nan_to_num(value, nan=nan, posinf=math.inf, neginf=-math.inf)

        return ScanBounds(
            clean(upper, math.inf),
            clean(lower, -math.inf),
            clean(beyond, math.inf),
            clean(last_hole, -math.inf),
            clean(face, math.inf),
        )
