"""The gap's edges located with the trunk LiDAR, in the robot's frame.

What a leap program reads without the mentor.

Everything here is in the *level frame* of the trunk's heading: its origin at the trunk, x ahead
along the heading, z up; the trunk's roll and pitch from the IMU place the rays in it, and nothing
else of the trunk's pose is needed. One scan is read so:

* **Height.** The steep rays (:data:`STEEP_ELEVATION` and below, each direction once) that hit
  something measure how far the surface lies below the sensor; the median of their drops is the
  sensor's height over the course surface. Near the gap some of them see the hole or the hurdle's
  top, which the median passes over; a scan in which fewer than :data:`LEVEL_SHARE` of them agree
  with the median (the robot over the gap or the hurdle) locates no edge.
* **Holes.** A forward ray (within :data:`HALF_ANGLE` of the heading, pointing below the horizon and
  reaching the surface level within range and within :data:`MAX_LATERAL` aside of the heading) that
  reads no hit, or hits more than :data:`DROP` below the surface, has passed over a hole in it: the
  point where it crossed the surface level lies beyond the near edge, at a distance ahead that the
  sensor's height and the ray's direction give. The nearest such crossing bounds the near edge's
  distance from beyond.
* **Ground.** A forward ray that hits the surface (within :data:`DROP` of it) nearer than the
  nearest hole crossing shows ground up to its hit: the farthest such hit bounds the near edge's
  distance from below. Ground beyond the nearest crossing (not within :data:`FACE_FOOT` of a face
  hit, the hurdle's face at the surface level) lies past the far edge; the farthest hole crossing
  short of the nearest such hit bounds the far edge's distance from below.
* **Faces.** A forward ray that hits something off the surface level (more than :data:`DROP` above
  or below it) hits a vertical face: the gap's far wall seen through the gap, or the hurdle's near
  face. Its hit's distance ahead is a range to that face; over two scans in which the same ray hits
  a face (its range changed by at most :data:`MAX_FACE_STEP`, and by no more than
  :data:`FACE_STEP_TOLERANCE` from the travel at the speed last measured, if one is held: the same
  face, not the hurdle's top), the median change over such rays is the trunk's forward travel, and
  its rate the trunk's forward speed (:attr:`LidarEdge.face_speed`): the range rate of what the
  LiDAR sees. A speed so measured is held for :data:`FACE_HOLD_STEPS` scans in which no face is
  seen again.

**Memory.** Between scans the distances shrink by the trunk's travel: the change of the faces'
range where it is seen in both scans, the travel at the speed held from them for
:data:`FACE_HOLD_STEPS` scans, and the leg odometry's (:class:`~agile_newton.sensors.LegOdometry`)
otherwise, and each scan's bounds take their place where they are tighter: for the near edge
``D = max(min(D - travel, upper), lower)``; the far edge's bound from below, the farthest hole seen
short of ground beyond the gap, ``F = max(F - travel, last hole, D)``; each until the trunk has passed
that edge (the distance at most 0), after which only the travel carries it. As the rays sweep the
surface with every stride the near edge's estimate closes on it (with the default scan,
:mod:`agile_newton.lidar`'s 20 x 20 rays, within a few centimetres from about 2 m before it).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp

from kernels.edge_sensing import EdgeRules, edge_scan, edge_update

from .lidar import Lidar
from .sensors import level_rotation

HALF_ANGLE = math.radians(20.0)
"""Largest azimuth of a ray that looks for the edge, either side of the heading [rad]."""
DROP = 0.05
"""How far off the course surface a hit counts as a hole (below) or a face [m]."""
MIN_DESCENT = 0.02
"""Least downward component of a ray's level-frame direction for it to cross the surface (unitless)."""
STEEP_ELEVATION = math.radians(-54.0)
"""Highest elevation in the sensor frame of a ray that measures the sensor's height [rad]."""
MAX_LATERAL = 0.8
"""Largest distance aside of the heading at which a ray's surface crossing counts as a hole ahead [m]
(the course is 2 m wide; its sides are no edge to leap)."""
FACE_FOOT = 0.05
"""A hit at the surface level within this distance ahead of a face's hit in the same scan is on
that face, not ground beyond the gap [m]."""
LEVEL_AGREEMENT = 0.01
"""Largest difference of a steep ray's drop from their median that agrees with it [m]."""
LEVEL_SHARE = 0.5
"""Least share of the steep rays that agree with their median for a scan to locate the edges: the
robot is over level ground (not over the gap or the hurdle), and the sensor's height is sure."""
MAX_FACE_STEP = 0.05
"""Largest change of a ray's range to a face between two scans that counts as the same face seen
again [m] (the A1's top speed, 3.5 m/s, for 10 ms, with a margin)."""
FACE_STEP_TOLERANCE = 0.01
"""Largest difference of a ray's range change from the travel at the speed held that counts as the
same face seen again [m] (a change of speed of 0.5 m/s in a 10 ms step)."""
FACE_REACQUIRE_STEPS = 3
"""Scans without a ray consistent with the speed held after which the rays that see a face again
measure it afresh."""
FACE_HOLD_STEPS = 30
"""Scans for which the last speed measured on a face is held while no face is seen again."""


class ScanBounds:
    """What one scan says, per env, in distances ahead of the trunk [m] (the module docstring)."""

    FIELDS = ("upper", "lower", "beyond", "last_hole", "face")
    """The fields, in the constructor's order."""

    def __init__(self, upper, lower, beyond, last_hole, face):
        self.upper = upper
        """The nearest surface crossing over a hole, ``(E,)``; inf if none."""
        self.lower = lower
        """The farthest ground hit nearer than ``upper``, ``(E,)``; -inf if none."""
        self.beyond = beyond
        """The nearest ground hit beyond ``upper`` (past the far edge), ``(E,)``; inf if none."""
        self.last_hole = last_hole
        """The farthest surface crossing over a hole nearer than ``beyond`` (short of the far edge),
        ``(E,)``; -inf if none."""
        self.face = face
        """Each edge ray's range to the face it hit, ``(E, R)``; inf where it hit none."""


class LidarEdge:
    """Per-env distances ahead of the trunk to the gap's near and far edges [m].

    From the LiDAR and the travel.

    Args:
        lidar: The scanner whose scans :meth:`update` reads (its ray layout, mount and range).
        num_envs: Number of envs (E).
        dt: Time between two scans [s] (a policy step).
        device: Torch device of the scans.
    """

    def __init__(self, lidar: Lidar, num_envs: int, *, dt: float, device: torch.device | str):
        directions = lidar.ray_directions.numpy()
        azimuth = np.arctan2(directions[:, 1], directions[:, 0])
        used = (np.abs(azimuth) <= HALF_ANGLE) & (directions[:, 2] < 0.0)
        self.rays = torch.as_tensor(np.flatnonzero(used), device=device)
        """Indices of the rays that look for the edges, ``(R,)``."""
        steep = directions[:, 2] <= math.sin(STEEP_ELEVATION) + 1e-6
        _, first = np.unique(np.round(directions, 6), axis=0, return_index=True)
        once = np.zeros(len(directions), dtype=bool)
        once[first] = True
        self.steep_rays = torch.as_tensor(np.flatnonzero(steep & once), device=device)
        """Indices of the rays that measure the sensor's height (each direction once), ``(S,)``."""
        self._directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
        self._mount = torch.as_tensor(np.array(lidar.mount.p), dtype=torch.float32, device=device)
        self.max_range = lidar.max_range
        """Range of a depth reading of 1 [m]."""
        self.dt = dt
        e = num_envs
        self.distance = torch.full((e,), math.inf, device=device)
        """Distance from the trunk ahead (level frame of its heading) to the near edge at the last scan
        [m], ``(E,)``: the nearest surface crossing over a hole seen this episode, carried along by the
        travel and held within the last scan's bounds; inf where none was seen."""
        self.far_distance = torch.full((e,), math.inf, device=device)
        """Distance from the trunk ahead at the last scan to the farthest hole seen this episode short of
        ground beyond the gap, carried along by the travel, or the near edge's if farther [m], ``(E,)``: a
        bound on the far edge from below; inf while no near edge is seen."""
        self.face = torch.full((e, len(self.rays)), math.inf, device=device)
        """Range ahead of the trunk of each edge ray's hit on a vertical face in the last scan [m],
        ``(E, R)``; inf where the ray hit none."""
        self.face_speed = torch.full((e,), math.nan, device=device)
        """Forward speed from the faces' range rate [m/s], ``(E,)``, measured over the last two scans or
        held from one of the last :data:`FACE_HOLD_STEPS`; NaN where none was."""
        self._face_age = torch.full((e,), FACE_HOLD_STEPS + 1, dtype=torch.int64, device=device)
        self._device = wp.device_from_torch(torch.device(device))
        self._rules = EdgeRules()
        rules = dict(max_range=self.max_range, drop=DROP, min_descent=MIN_DESCENT, max_lateral=MAX_LATERAL)
        rules.update(face_foot=FACE_FOOT, level_agreement=LEVEL_AGREEMENT, level_share=LEVEL_SHARE)
        rules.update(max_face_step=MAX_FACE_STEP, face_step_tolerance=FACE_STEP_TOLERANCE)
        rules.update(face_reacquire_steps=FACE_REACQUIRE_STEPS, face_hold_steps=FACE_HOLD_STEPS)
        for name, value in rules.items():
            setattr(self._rules, name, value)
        r, s = len(self.rays), len(self.steep_rays)
        self._u = torch.zeros(e, r, 3, device=device)
        self._sensor = torch.zeros(e, 3, device=device)
        self._steep_z = torch.zeros(e, s, device=device)
        self._travel = torch.zeros(e, device=device)
        self._envs = torch.ones(e, dtype=torch.bool, device=device)
        self._scan_bounds = {name: torch.zeros(e, device=device) for name in ScanBounds.FIELDS[:-1]}
        self._scan_bounds["face"] = torch.zeros(e, r, device=device)
        """The last scan's :class:`ScanBounds`, which :func:`~kernels.edge_sensing.edge_scan` writes."""
        view = wp.from_torch
        scan = [view(self._scan_bounds[name]) for name in ScanBounds.FIELDS]
        envs = view(self._envs)
        rays = [view(self.rays.to(torch.int32)), view(self.steep_rays.to(torch.int32))]
        vectors = [view(self._u, dtype=wp.vec3), view(self._sensor, dtype=wp.vec3), view(self._steep_z)]
        drops = view(torch.zeros(e, s, device=device))
        self._scan_args = (vectors, [*rays, envs, self._rules], [*scan, drops])
        state = (self.distance, self.far_distance, self.face, self.face_speed, self._face_age)
        self._update_args = (
            [scan[-1], *scan[:-1], view(self._travel), envs, self.dt, self._rules],
            [*(view(t) for t in state), view(torch.zeros(e, r, device=device))],
        )
        """The kernels' arguments: Warp views (zero copy, each holding its tensor)."""

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget what the envs in ``mask`` saw (``(E,)`` bool; default: all)."""
        if mask is None:
            mask = torch.ones_like(self.distance, dtype=torch.bool)
        self.distance.masked_fill_(mask, math.inf)
        self.far_distance.masked_fill_(mask, math.inf)
        self.face.masked_fill_(mask[:, None], math.inf)
        self.face_speed.masked_fill_(mask, math.nan)
        self._face_age.masked_fill_(mask, FACE_HOLD_STEPS + 1)

    def update(
        self,
        imu: torch.Tensor,
        depth: torch.Tensor,
        travel: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> None:
        """Take one scan per env (or of the envs in ``mask``) into the estimates.

        Two kernel launches (:func:`kernels.edge_sensing.edge_scan`, then
        :func:`~kernels.edge_sensing.edge_update`), after the rays are placed in the level frame.

        Args:
            imu: IMU readings of the scan, ``(E, 5)``: roll and pitch [rad] first
                (:attr:`agile_newton.sensors.SensorView.imu`).
            depth: The scans, normalised depths in [0, 1], ``(E, ray_count)``
                (:attr:`agile_newton.lidar.Lidar.depth`).
            travel: The trunk's forward travel since the last scan from another source [m], ``(E,)``
                (the leg odometry's), taken where the faces' range does not give it.
            mask: ``(E,)`` bool, the envs whose scan is new; default: all.
        """
        if mask is None:
            self._envs.fill_(True)
        else:
            self._envs.copy_(mask)
        self._scan(imu, depth)
        self._travel.copy_(travel)
        inputs, outputs = self._update_args
        wp.launch(edge_update, dim=len(self._envs), inputs=inputs, outputs=outputs, device=self._device)

    def bounds(self, imu: torch.Tensor, depth: torch.Tensor) -> ScanBounds:
        """What one scan per env says about the edges and the faces ahead (:class:`ScanBounds`, copies)."""
        self._envs.fill_(True)
        self._scan(imu, depth)
        return ScanBounds(*(self._scan_bounds[name].clone() for name in ScanBounds.FIELDS))

    def _scan(self, imu: torch.Tensor, depth: torch.Tensor) -> None:
        """Read the scans of the envs in ``self._envs`` into ``self._scan_bounds``.

        The rays' directions and the sensor's position in the level frame of the trunk's heading, from
        the IMU's roll and pitch, in torch; the rest per env in :func:`kernels.edge_sensing.edge_scan`.
        """
        shape = (len(self._envs), len(self._directions))
        if imu.shape[0] != shape[0] or depth.shape != shape:
            raise ValueError(f"scans of shape {shape}, got {tuple(depth.shape)}, IMU of {imu.shape[0]}")
        rotation = level_rotation(imu[:, 0], imu[:, 1])  # (E, 3, 3), trunk to level frame
        self._u.copy_(torch.einsum("eij,rj->eri", rotation, self._directions[self.rays]))
        self._sensor.copy_(rotation @ self._mount)
        self._steep_z.copy_(torch.einsum("ej,rj->er", rotation[:, 2], self._directions[self.steep_rays]))
        vectors, rest, outputs = self._scan_args
        inputs = [*vectors, wp.from_torch(depth.contiguous()), *rest]
        wp.launch(edge_scan, dim=len(self._envs), inputs=inputs, outputs=outputs, device=self._device)
