"""Analysis of a recorded episode: centre of mass, feet, flight phases, motor power, cost of transport.

NumPy arrays of a recorded episode (:class:`~agile_newton.episode_record.EpisodeRecord`) in, NumPy
arrays and plain numbers out. Definitions:

* centre of mass: the mass-weighted mean of the body CoMs, from the body poses and
  ``model.body_mass`` / ``model.body_com``;
* foot: the centre of the toe sphere (the collision sphere of each lower-leg body);
* contact: a foot whose sphere is within a clearance of the course surface below it (the
  ground, the hurdle top; nothing over the gap), the env's rule
  (:func:`agile_newton.feet.foot_contacts`); flight: no foot in contact;
* cost of transport: ``sum_motors max(P_mech, 0) / (m g v)``: the positive part of each motor's
  mechanical output power (torque x joint speed; negative, braking power is not recovered),
  summed, over the robot's weight times its forward speed ``v`` (undefined where ``v <= 0``).
  Motor records are those of the last 1 ms physics step of each 10 ms policy step.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import torch

from .feet import foot_contacts
from .robot import toe_spheres
from .rotation import transform_points

if TYPE_CHECKING:
    from .episode_record import EpisodeRecord

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2]."""
COT_SPEED_THRESHOLD = 1.0
"""The cost of transport range is taken once the forward speed first exceeds this [m/s] (as in the paper)."""


# ---------------------------------------------------------------------------------------------- kinematics
def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float64))


def world_points(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World positions [m] of points ``local`` (..., 3) given in frames ``pose`` (..., 7).

    A pose is a position [m], then an orientation xyzw; :func:`agile_newton.rotation.transform_points`
    maps the points, broadcasting ``pose`` against ``local``.
    """
    return transform_points(_tensor(pose), _tensor(local)).numpy()


def robot_com(body_q: np.ndarray, body_mass: np.ndarray, body_com: np.ndarray) -> np.ndarray:
    """Whole-robot centre of mass.

    Args:
        body_q: Body poses ``(T, B, 7)``.
        body_mass: Body masses ``(B,)`` [kg].
        body_com: Body CoMs in the body frames ``(B, 3)`` [m].

    Returns:
        CoM positions ``(T, 3)`` [m].
    """
    com = world_points(body_q, body_com[None])
    return (com * body_mass[None, :, None]).sum(axis=1) / body_mass.sum()


@dataclasses.dataclass(frozen=True)
class RobotGeometry:
    """Mass properties and feet of the robot's bodies (one env's, from the model).

    Attributes:
        body_mass: ``(B,)`` [kg].
        body_com: ``(B, 3)``, in the body frames [m].
        foot_names: Leg of each foot (``FR``, ``FL``, ``RR``, ``RL``).
        foot_body: Body index of each foot ``(F,)``.
        foot_offset: Toe sphere centre in its body's frame ``(F, 3)`` [m].
        foot_radius: Toe sphere radius ``(F,)`` [m].
    """

    body_mass: np.ndarray
    body_com: np.ndarray
    foot_names: tuple[str, ...]
    foot_body: np.ndarray
    foot_offset: np.ndarray
    foot_radius: np.ndarray

    @property
    def mass(self) -> float:
        """Total mass [kg]."""
        return float(self.body_mass.sum())

    @classmethod
    def from_model(cls, model, bodies: int) -> RobotGeometry:
        """Read the first ``bodies`` bodies of a Newton model; feet are their sphere shapes.

        Raises:
            ValueError: A body has more than one sphere shape, or none has any.
        """
        feet_bodies, offsets, radii = toe_spheres(model, bodies)
        labels = [model.body_label[b].rsplit("/", 1)[-1] for b in feet_bodies]
        return cls(
            body_mass=model.body_mass.numpy()[:bodies].astype(np.float64),
            body_com=model.body_com.numpy()[:bodies].astype(np.float64),
            foot_names=tuple(label.split("_", 1)[0] for label in labels),
            foot_body=feet_bodies,
            foot_offset=offsets.astype(np.float64),
            foot_radius=radii.astype(np.float64),
        )

    def feet(self, body_q: np.ndarray) -> np.ndarray:
        """Foot (toe sphere centre) positions ``(T, F, 3)`` from body poses ``(T, B, 7)``."""
        return world_points(body_q[:, self.foot_body], self.foot_offset[None])


# ---------------------------------------------------------------------------------------------- flight
def flight_phases(flight: np.ndarray, time: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """Intervals of consecutive flight samples.

    Args:
        flight: ``(T,)`` bool, true where no foot is in contact.
        time: Sample times ``(T,)`` [s], ``dt`` apart.
        dt: Sample spacing [s].

    Returns:
        ``(start, end)`` per phase [s]: the first flight sample's time and the time of the first
        contact sample after it (``last flight sample + dt``), so ``end - start`` is the number
        of flight samples times ``dt``.
    """
    f = np.concatenate(([False], np.asarray(flight, dtype=bool), [False])).astype(np.int8)
    starts = np.flatnonzero(np.diff(f) == 1)
    ends = np.flatnonzero(np.diff(f) == -1)
    return [(float(time[s]), float(time[e - 1] + dt)) for s, e in zip(starts, ends, strict=True)]


# ---------------------------------------------------------------------------------------------- energy
def positive_mechanical_power(power: np.ndarray) -> np.ndarray:
    """Sum over motors of the positive part of each motor's power: ``(T, M) -> (T,)`` [W]."""
    return np.clip(power, 0.0, None).sum(axis=-1)


def cost_of_transport(
    power: np.ndarray, speed: np.ndarray, mass: float, *, gravity: float = GRAVITY
) -> np.ndarray:
    """Cost of transport ``sum_m max(P_m, 0) / (m g v)`` per sample (NaN where ``v <= 0``).

    Args:
        power: Mechanical output power per motor ``(T, M)`` [W].
        speed: Forward speed ``(T,)`` [m/s].
        mass: Robot mass [kg].
        gravity: Gravitational acceleration [m/s^2].

    Returns:
        ``(T,)``, dimensionless (J / (N m)).
    """
    speed = np.asarray(speed, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = positive_mechanical_power(power) / (mass * gravity * speed)
    return np.where(speed > 0.0, cot, np.nan)


def range_once_faster(values: np.ndarray, speed: np.ndarray, threshold: float) -> tuple[float, float] | None:
    """``(min, max)`` of the finite ``values`` from the first sample with ``speed > threshold`` on.

    Returns ``None`` if the speed never exceeds the threshold or no value after it is finite.
    """
    above = np.flatnonzero(np.asarray(speed) > threshold)
    if above.size == 0:
        return None
    rest = np.asarray(values)[above[0] :]
    rest = rest[np.isfinite(rest)]
    return (float(rest.min()), float(rest.max())) if rest.size else None


# ---------------------------------------------------------------------------------------------- one episode
@dataclasses.dataclass(frozen=True)
class EpisodeAnalysis:
    """Derived quantities of one recorded episode.

    Times are those of :class:`~agile_newton.episode_record.EpisodeRecord`.

    Attributes:
        record: The episode.
        com: Robot CoM at the pose times ``(L, 3)`` [m].
        feet: Foot positions at the pose times ``(L, F, 3)`` [m].
        contacts: Foot contacts at the pose times ``(L, F)``.
        flight: No foot in contact, ``(L,)``.
        phases: Flight phases ``(start, end)`` [s] after the first touchdown.
        cot: Cost of transport at the step times ``(L,)``.
    """

    record: EpisodeRecord
    com: np.ndarray
    feet: np.ndarray
    contacts: np.ndarray
    flight: np.ndarray
    phases: list[tuple[float, float]]
    cot: np.ndarray


def analyze_episode(
    record: EpisodeRecord, robot: RobotGeometry, *, contact_threshold: float
) -> EpisodeAnalysis:
    """Compute CoM, feet, contacts, flight phases and cost of transport of an episode."""
    feet = robot.feet(record.body_q)
    contacts = foot_contacts(
        _tensor(feet),
        _tensor(robot.foot_radius),
        gap_start=record.gap_start,
        gap_size=record.gap_size,
        hurdle_height=record.hurdle_height,
        clearance=contact_threshold,
    ).numpy()
    flight = ~contacts.any(axis=1)
    # the robot starts in the air above its standing height: that drop is no flight phase of the gait
    phases = [p for p in flight_phases(flight, record.pose_time, record.dt) if p[0] > 0.0]
    return EpisodeAnalysis(
        record=record,
        com=robot_com(record.body_q, robot.body_mass, robot.body_com),
        feet=feet,
        contacts=contacts,
        flight=flight,
        phases=phases,
        cot=cost_of_transport(record.mechanical_power, record.forward_velocity, robot.mass),
    )


def _span(values) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def episode_summary(a: EpisodeAnalysis, robot: RobotGeometry) -> dict:
    """The paper's figures of one episode.

    Returns:
        ``course``, ``gap_start``, ``gap_size``, ``hurdle_height``, ``outcome``,
        ``episode_return``, ``duration`` [s]; ``peak_forward_speed`` [m/s];
        ``com_peak_height`` and ``com_peak_height_over_gap`` (while the CoM is above the gap;
        over the hurdle on the hurdle course; ``None`` if it never gets there) [m];
        ``front_feet_peak_height`` [m]; ``mean_motor_torque_range`` (min and max over time of the
        mean of ``|tau|`` over the 12 motors) and ``max_motor_torque`` [N m]; ``max_joint_speed``
        [rad/s]; ``peak_positive_power`` [W]; ``cot_range`` once the speed exceeds
        :data:`COT_SPEED_THRESHOLD`; ``flight_phases`` and ``longest_flight`` (``start``, ``end``,
        ``duration`` [s] and ``mean_positive_power`` [W] during it, ``None`` without flight).
    """
    r = a.record
    over_gap = (a.com[:, 0] >= r.gap_start) & (a.com[:, 0] <= r.gap_start + r.gap_size)
    front = [i for i, name in enumerate(robot.foot_names) if name.startswith("F")]
    abs_torque = np.abs(r.motor_torque)
    mean_torque = abs_torque.mean(axis=1)
    power = positive_mechanical_power(r.mechanical_power)
    longest = None
    if a.phases:
        start, end = max(a.phases, key=lambda p: p[1] - p[0])
        during = (r.step_time > start) & (r.step_time <= end)
        longest = {
            "start": start,
            "end": end,
            "duration": end - start,
            "mean_positive_power": float(power[during].mean()),
        }
    return {
        "course": r.course,
        "gap_start": r.gap_start,
        "gap_size": r.gap_size,
        "hurdle_height": r.hurdle_height,
        "outcome": r.outcome,
        "episode_return": r.episode_return,
        "duration": r.length * r.dt,
        "peak_forward_speed": float(r.forward_velocity.max()),
        "com_peak_height": float(a.com[:, 2].max()),
        "com_peak_height_over_gap": float(a.com[over_gap, 2].max()) if over_gap.any() else None,
        "front_feet_peak_height": float(a.feet[:, front, 2].max()),
        "mean_motor_torque_range": [float(mean_torque.min()), float(mean_torque.max())],
        "max_motor_torque": float(abs_torque.max()),
        "max_joint_speed": float(np.abs(r.motor_speed).max()),
        "peak_positive_power": float(power.max()),
        "cot_range": _span(range_once_faster(a.cot, r.forward_velocity, COT_SPEED_THRESHOLD)),
        "flight_phases": [list(p) for p in a.phases],
        "longest_flight": longest,
    }
