"""What a controller on the robot may read: the A1's sensors, in one view.

:class:`SensorView` holds, per env, what the real robot measures (its LiDAR, IMU, joint encoders
and foot force sensors), the trajectory generator's state and the last action, and the estimates
made from those alone: the forward speed from leg odometry (:class:`LegOdometry`) and the distance
to the gap's near edge ahead from the LiDAR (:class:`~agile_newton.edge_sensing.LidarEdge`).
:class:`Sensors` is the sensor model: after every physics step the env has it fill the view from
the simulator. A leap program (:class:`~agile_newton.leap_controller.LeapController`) reads only this
view where the mentor is dropped out, and in programs that read only the LiDAR's edge; the ground
truth (the trunk's pose and velocity, the course's layout) stays with the rewards, terminations,
statistics and the mentor.

The sensor model reads from the simulator only what these sensors measure:

* **IMU**: the trunk's roll and pitch (its orientation, without the yaw) and its body-frame angular
  velocity, the observation's ``imu`` part;
* **encoders**: the 12 motor angles and their velocities;
* **foot force sensors**: the contact force on each toe sphere that the solver applied in the last
  physics step of the policy step (:attr:`agile_newton.sim.A1Sim.foot_force`, a
  :class:`newton.sensors.SensorContact`); a foot is in contact when the force exceeds
  :data:`FOOT_CONTACT_FORCE`;
* **LiDAR**: the 400 normalised depths (:mod:`agile_newton.lidar`).

**Leg odometry.** With the legs' forward kinematics (:func:`foot_positions`, the URDF's geometry)
each foot's position and velocity relative to the trunk follow from the encoders; a foot in contact
stands still, so the trunk's velocity is minus its velocity, ``v = -R (w x p + dp/dt)`` with ``R``
the IMU's roll and pitch and ``w`` its angular velocity. The forward speed is the mean over the feet
in contact, in the level frame of the trunk's heading; in a flight (no foot in contact) it holds the
last estimate.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import xml.etree.ElementTree as ET

import numpy as np
import torch

from .robot import BASE_COORD_COUNT, BASE_DOF_COUNT, LEG_NAMES, MOTOR_COUNT, urdf_path
from .rotation import quat_rotate_inverse, quat_to_roll_pitch

FOOT_CONTACT_FORCE = 10.0
"""Contact force on a foot above which it counts as in contact [N]: 8 % of the A1's weight (122 N;
standing, each foot carries 28-33 N, a trotting stance foot about 60 N)."""
IMU_WIDTH = 5
"""Numbers of an IMU reading: roll, pitch [rad], roll rate, pitch rate, yaw rate [rad/s]."""
_VELOCITY_STEP = 1e-3
"""Time step of the central difference that gives the feet's velocities from the encoders [s]."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class SensorView:
    """What a controller on the robot may read, per env (``E`` envs); tensors the env fills in place.

    The fields hold the readings after the last physics step (and, for an env just reset, of its new
    episode's start). ``foot_positions``, ``foot_contact``, ``speed`` and the edges' distances are
    computed from the measurements alone.
    """

    lidar: torch.Tensor
    """Normalised LiDAR depths in [0, 1], ``(E, 400)`` (:mod:`agile_newton.lidar`)."""
    imu: torch.Tensor
    """Roll, pitch [rad], roll rate, pitch rate, yaw rate [rad/s] (body frame), ``(E, 5)``."""
    joint_angles: torch.Tensor
    """Motor angles [rad], ``(E, 12)`` (encoders)."""
    joint_velocities: torch.Tensor
    """Motor velocities [rad/s], ``(E, 12)`` (encoders)."""
    foot_positions: torch.Tensor
    """Each foot's toe-sphere centre (FR, FL, RR, RL) relative to the trunk in the level frame of its
    heading [m], ``(E, 4, 3)``, from the encoders and the IMU (forward kinematics, :func:`foot_positions`)."""
    foot_force: torch.Tensor
    """Magnitude of the contact force on each foot (FR, FL, RR, RL) [N], ``(E, 4)``."""
    foot_contact: torch.Tensor
    """Whether each foot is in contact, its force above :data:`FOOT_CONTACT_FORCE`, ``(E, 4)`` bool."""
    tg_phase: torch.Tensor
    """The trajectory generator's phase [rad], ``(E,)``: the PMTG's own tensor."""
    last_action: torch.Tensor
    """The policy's last action, clipped to [-1, 1], ``(E, 15)`` (zero at an episode's start): the
    env's own tensor."""
    speed: torch.Tensor
    """Forward speed of the trunk [m/s], ``(E,)``: the LiDAR's range rate of a face ahead where it
    sees one (:attr:`agile_newton.edge_sensing.LidarEdge.face_speed`), the leg odometry's elsewhere
    (:class:`LegOdometry`)."""
    edge_distance: torch.Tensor
    """Distance from the trunk ahead to the gap's near edge located with the LiDAR [m], ``(E,)``;
    inf while none is seen (:class:`~agile_newton.edge_sensing.LidarEdge`)."""
    far_edge_distance: torch.Tensor
    """Distance from the trunk ahead to the farthest hole the LiDAR saw short of ground beyond the gap
    [m], ``(E,)``: a bound on the far edge from below (at least the near edge's); inf while no edge
    is seen."""


@functools.cache
def leg_geometry() -> np.ndarray:
    """The A1's leg geometry from the URDF, per leg (FR, FL, RR, RL): ``(4, 4, 3)`` [m].

    Row 0: the abduction joint in the trunk frame; row 1: the hip joint in the abduction link's
    frame; row 2: the knee in the thigh's frame; row 3: the toe sphere's centre in the shank's frame.
    """
    root = ET.parse(urdf_path()).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}

    def offset(name: str) -> np.ndarray:
        return np.array([float(v) for v in joints[name].find("origin").get("xyz").split()])

    rows = []
    for leg in LEG_NAMES:
        rows.append(
            [offset(f"{leg}_{part}") for part in ("hip_joint", "upper_joint", "lower_joint", "toe_fixed")]
        )
    return np.array(rows, dtype=np.float64)


def foot_positions(joint_angles: torch.Tensor, geometry: torch.Tensor) -> torch.Tensor:
    """Toe-sphere centres in the trunk frame from the motor angles (forward kinematics) [m].

    Args:
        joint_angles: Motor angles ``(..., 12)`` [rad], legs FR, FL, RR, RL of (abduction about x,
            hip and knee about y).
        geometry: :func:`leg_geometry` as a tensor ``(4, 4, 3)``.

    Returns:
        ``(..., 4, 3)``.
    """
    q = joint_angles.unflatten(-1, (4, 3))
    abduction, hip, knee = q.unbind(-1)
    g = geometry
    thigh, shank = -g[:, 2, 2], -g[:, 3, 2]  # link lengths along -z
    # in the abduction link's frame: the hip offset, then the thigh and the shank in the x-z plane
    x = g[:, 1, 0] - thigh * torch.sin(hip) - shank * torch.sin(hip + knee)
    y = g[:, 1, 1].expand_as(hip)
    z = g[:, 1, 2] - thigh * torch.cos(hip) - shank * torch.cos(hip + knee)
    c, s = torch.cos(abduction), torch.sin(abduction)
    return torch.stack((g[:, 0, 0] + x, g[:, 0, 1] + c * y - s * z, g[:, 0, 2] + s * y + c * z), dim=-1)


def level_rotation(roll: torch.Tensor, pitch: torch.Tensor) -> torch.Tensor:
    """Rotations from the trunk frame to the level frame of its heading, ``Ry(pitch) Rx(roll)``.

    Returns:
        ``(..., 3, 3)``.
    """
    cr, sr, cp, sp = torch.cos(roll), torch.sin(roll), torch.cos(pitch), torch.sin(pitch)
    zero = torch.zeros_like(roll)
    rows = (
        (cp, sp * sr, sp * cr),
        (zero, cr, -sr),
        (-sp, cp * sr, cp * cr),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


class LegOdometry:
    """The trunk's forward speed from the encoders, the IMU and the feet in contact (module docstring).

    Args:
        num_envs: Number of envs (E).
        device: Torch device.
    """

    def __init__(self, num_envs: int, *, device: torch.device | str):
        self.geometry = torch.as_tensor(leg_geometry(), dtype=torch.float32, device=device)
        """:func:`leg_geometry`, ``(4, 4, 3)`` [m]."""
        self.speed = torch.zeros(num_envs, device=device)
        """Forward speed estimate [m/s], ``(E,)``."""

    def feet(self, imu: torch.Tensor, joint_angles: torch.Tensor, *, frames=None) -> torch.Tensor:
        """The toe-sphere centres relative to the trunk in the level frame of its heading, ``(E, 4, 3)`` [m].

        ``frames``: :meth:`frames` of these readings, if taken already.
        """
        rotation, feet = self.frames(imu, joint_angles) if frames is None else frames
        return torch.einsum("eij,efj->efi", rotation, feet)

    def frames(self, imu: torch.Tensor, joint_angles: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The rotation to the level frame ``(E, 3, 3)`` and the feet in the trunk frame ``(E, 4, 3)`` [m].

        What :meth:`feet` and :meth:`trunk_velocity` both take from a reading.
        """
        return level_rotation(imu[:, 0], imu[:, 1]), foot_positions(joint_angles, self.geometry)

    def trunk_velocity(
        self, imu: torch.Tensor, joint_angles: torch.Tensor, joint_velocities: torch.Tensor, *, frames=None
    ) -> torch.Tensor:
        """The trunk's velocity in the level frame were each foot standing still, ``(E, 4, 3)`` [m/s].

        ``frames``: :meth:`frames` of these readings, if taken already.
        """
        step = _VELOCITY_STEP
        rotation, feet = self.frames(imu, joint_angles) if frames is None else frames
        ahead = foot_positions(joint_angles + step * joint_velocities, self.geometry)
        behind = foot_positions(joint_angles - step * joint_velocities, self.geometry)
        relative = (ahead - behind) / (2.0 * step)  # the feet's velocity in the trunk frame
        omega = imu[:, None, 2:5].expand_as(feet)
        body = torch.linalg.cross(omega, feet) + relative
        return -torch.einsum("eij,efj->efi", rotation, body)

    def update(
        self,
        imu: torch.Tensor,
        joint_angles: torch.Tensor,
        joint_velocities: torch.Tensor,
        contact: torch.Tensor,
        mask: torch.Tensor | None = None,
        *,
        frames=None,
    ) -> torch.Tensor:
        """Take one reading into :attr:`speed` (of the envs in ``mask``; default all) and return it.

        Args:
            imu: IMU readings ``(E, 5)``.
            joint_angles: Motor angles ``(E, 12)`` [rad].
            joint_velocities: Motor velocities ``(E, 12)`` [rad/s].
            contact: Feet in contact ``(E, 4)`` bool; with none, the estimate holds.
            mask: ``(E,)`` bool, the envs whose reading is new.
            frames: :meth:`frames` of these readings, if taken already.
        """
        forward = self.trunk_velocity(imu, joint_angles, joint_velocities, frames=frames)[..., 0]
        stance = contact.float()
        count = stance.sum(dim=1)
        mean = (forward * stance).sum(dim=1) / count.clamp(min=1.0)
        new = count > 0
        if mask is not None:
            new = new & mask
        self.speed.copy_(torch.where(new, torch.nan_to_num(mean), self.speed))
        return self.speed

    def reset(self, mask: torch.Tensor) -> None:
        """At rest again, in the envs of ``mask``."""
        self.speed.masked_fill_(mask, 0.0)


class Sensors:
    """The sensor model: fills a :class:`SensorView` from the simulator after every physics step.

    Args:
        joint_q: The sim's joint coordinates, ``(E, 19)`` (a torch view); read: the trunk's
            orientation (for the IMU) and the motor angles.
        joint_qd: The sim's joint velocities, ``(E, 18)``; read: the trunk's angular velocity and
            the motor velocities.
        foot_force: The sim's contact forces on the feet, ``(E, 4, 3)`` [N]
            (:attr:`agile_newton.sim.A1Sim.foot_force` as torch).
        depth: The LiDAR's depths, ``(E, 400)`` (:attr:`agile_newton.lidar.Lidar.depth` as torch).
        tg_phase: The PMTG's phase ``(E,)``, which the view shares (the PMTG updates it in place).
        last_action: The env's previous action ``(E, 15)``, which the view shares (likewise).
        edge: The LiDAR edge estimator (:class:`~agile_newton.edge_sensing.LidarEdge`).
        dt: Policy step [s] (the odometry's travel per step).
    """

    def __init__(
        self,
        *,
        joint_q: torch.Tensor,
        joint_qd: torch.Tensor,
        foot_force: torch.Tensor,
        depth: torch.Tensor,
        tg_phase: torch.Tensor,
        last_action: torch.Tensor,
        edge,
        dt: float,
    ):
        e, dev = joint_q.shape[0], joint_q.device
        self._q, self._qd, self._force = joint_q, joint_qd, foot_force
        self.edge = edge
        """The LiDAR edge estimator whose distance the view holds."""
        self.odometry = LegOdometry(e, device=dev)
        """The leg odometry whose speed the view holds."""
        self.dt = dt
        self.view = SensorView(
            lidar=depth,
            imu=torch.zeros(e, IMU_WIDTH, device=dev),
            joint_angles=torch.zeros(e, MOTOR_COUNT, device=dev),
            joint_velocities=torch.zeros(e, MOTOR_COUNT, device=dev),
            foot_positions=torch.zeros(e, 4, 3, device=dev),
            foot_force=torch.zeros(e, 4, device=dev),
            foot_contact=torch.zeros(e, 4, dtype=torch.bool, device=dev),
            tg_phase=tg_phase,
            last_action=last_action,
            speed=torch.zeros(e, device=dev),
            edge_distance=torch.full((e,), math.inf, device=dev),
            far_edge_distance=torch.full((e,), math.inf, device=dev),
        )
        """The readings, filled in place by :meth:`read` and :meth:`scan`."""

    def read(self, mask: torch.Tensor | None = None) -> None:
        """Read the body's sensors after a physics step (or, with ``mask``, of the envs just reset).

        The IMU, the encoders and the foot forces (the TG phase and the last action are the env's
        own tensors); the odometry's speed; and, after a step (no ``mask``), the edge's distance
        moved by the odometry's travel.
        """
        q, qd = self._q, self._qd
        quat = q[:, 3:7]
        roll, pitch = quat_to_roll_pitch(quat)
        omega = quat_rotate_inverse(quat, qd[:, 3:6])
        readings = {
            "imu": torch.stack((roll, pitch, omega[:, 0], omega[:, 1], omega[:, 2]), dim=1),
            "joint_angles": q[:, BASE_COORD_COUNT:],
            "joint_velocities": qd[:, BASE_DOF_COUNT:],
            # a reset env's sensor has measured nothing of its new episode yet
            "foot_force": torch.linalg.vector_norm(self._force, dim=-1) * (1.0 if mask is None else 0.0),
        }
        view = self.view
        for name, value in readings.items():
            value = torch.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0)
            target = getattr(view, name)
            target.copy_(value if mask is None else torch.where(_rows(mask, value), value, target))
        frames = self.odometry.frames(view.imu, view.joint_angles)
        feet = self.odometry.feet(view.imu, view.joint_angles, frames=frames)
        view.foot_positions.copy_(
            feet if mask is None else torch.where(mask[:, None, None], feet, view.foot_positions)
        )
        contact = view.foot_force > FOOT_CONTACT_FORCE
        view.foot_contact.copy_(
            contact if mask is None else torch.where(mask[:, None], contact, view.foot_contact)
        )
        if mask is not None:
            self.odometry.reset(mask)
        readings = (view.imu, view.joint_angles, view.joint_velocities, view.foot_contact)
        self.odometry.update(*readings, mask, frames=frames)
        speed = self._speed()
        # the edges' distances from the last scan, carried to the trunk's position now
        travel = 0.0 if mask is not None else speed * self.dt
        self._set(mask, speed=speed, edge_distance=self.edge.distance - travel,
                  far_edge_distance=self.edge.far_distance - travel)

    def scan(self, mask: torch.Tensor | None = None) -> None:
        """Take the LiDAR's new scan into the edges' distances and the speed.

        Only the envs in ``mask`` take it (default: all).
        """
        view = self.view
        self.edge.update(view.imu, view.lidar, self.odometry.speed * self.dt, mask)
        self._set(mask, speed=self._speed(), edge_distance=self.edge.distance,
                  far_edge_distance=self.edge.far_distance)

    def _set(self, mask: torch.Tensor | None, **values: torch.Tensor) -> None:
        """Copy ``values`` into the view's fields of those names (the rows of ``mask``; default all)."""
        for name, value in values.items():
            target = getattr(self.view, name)
            target.copy_(value if mask is None else torch.where(mask, value, target))

    def _speed(self) -> torch.Tensor:
        """The forward speed.

        The LiDAR's range rate of a face ahead where it has one, else the leg odometry's.
        """
        face = self.edge.face_speed
        return torch.where(torch.isfinite(face), face, self.odometry.speed)

    def reset(self, mask: torch.Tensor) -> None:
        """Forget what the envs of ``mask`` saw: the edge and the odometry start again."""
        self.edge.reset(mask)
        self.odometry.reset(mask)


def _rows(mask: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """``mask`` ``(E,)`` shaped to broadcast against ``value`` ``(E, ...)``."""
    return mask.view(-1, *([1] * (value.dim() - 1)))
