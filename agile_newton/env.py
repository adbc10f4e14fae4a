"""The mentor task as a batched environment: ``num_envs`` A1 robots on randomised courses.

Physics, actuators, course layout and LiDAR run in Warp kernels; the task logic (PMTG,
goal, reward, termination, resets) runs as batched torch operations on zero-copy views of
the Warp arrays (:func:`warp.to_torch`). There is no Python loop over envs.

Observation layout (``obs_layout``, 437 values per env):

============  =====  ==========================================================
name          size   content
============  =====  ==========================================================
goal          3      distance [m], relative heading [rad], relative height [m]
                     to the current target (the mentor part; dummies ``0`` when
                     dropped out)
imu           5      roll, pitch [rad], roll rate, pitch rate, yaw rate [rad/s]
joints        12     motor angles [rad]
lidar         400    normalised LiDAR depths in [0, 1]
prev_action   15     previous action, clipped to [-1, 1]
tg            2      trajectory-generator phase ``((cos+1)/2, (sin+1)/2)``
============  =====  ==========================================================

The observation's IMU, joints, LiDAR, previous action and TG parts are the robot's sensors
(:attr:`MentorEnv.sensor_view`, :class:`~agile_newton.sensors.SensorView`), which a leap program
reads too; the trunk's true pose and velocity and the course's layout (the goal vector) are the
ground truth that the rewards, terminations, statistics and the mentor read.

Envs are split into ``population`` groups of equal size (group ``p`` owns envs
``[p E/P, (p+1) E/P)``), each with its own mentor ``M1..M5``: one batched world trains a
whole stage population.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import newton
import numpy as np
import torch
import warp as wp

from .contact import effective_friction
from .course import COURSE_LENGTH, CourseState, read_course, scene_path
from .edge_sensing import LidarEdge
from .feet import far_side_contacts, foot_contacts, surface_height
from .leap_program import LeapController
from .lidar import AZIMUTH_COUNT, ELEVATION_COUNT, Lidar
from .pmtg import ACTION_DIM, ACTION_LAYOUT, PMTG, TG_STATE_DIM, PMTGConfig
from .robot import BASE_COORD_COUNT, MOTOR_COUNT, TRUNK_BODY, toe_spheres
from .rotation import quat_to_rpy, transform_points
from .seeding import MemberStreams
from .sensors import Sensors, SensorView
from .sim import A1Sim, SimConfig
from .state_bank import StateBank
from .task import CLEAR_MARGIN, DEFAULT_MENTOR, GAP_SIZE_BINS, LEVEL_QUANTILES, WALKING_HEIGHT, TaskConfig

OBS_LAYOUT: dict[str, tuple[int, int]] = {}
_start = 0
for _name, _size in (
    ("goal", 3),
    ("imu", 5),
    ("joints", MOTOR_COUNT),
    ("lidar", AZIMUTH_COUNT * ELEVATION_COUNT),
    ("prev_action", ACTION_DIM),
    ("tg", TG_STATE_DIM),
):
    OBS_LAYOUT[_name] = (_start, _start + _size)
    _start += _size
OBS_DIM = _start
"""Observation size per env."""
GOAL_DUMMY = (0.0, 0.0, 0.0)
"""Values that replace the goal vector when the mentor observation is dropped out."""
TRACK_END_HEIGHT = WALKING_HEIGHT
"""Height of the end-of-track target [m]."""


def _column_slices(columns: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    """The slice of each named column in a row of columns of these widths, in order."""
    ends = np.cumsum([width for _, width in columns])
    return {name: slice(int(end) - width, int(end)) for (name, width), end in zip(columns, ends, strict=True)}


_REPLAY = _column_slices((
    ("q", BASE_COORD_COUNT + MOTOR_COUNT),
    ("qd", BASE_COORD_COUNT - 1 + MOTOR_COUNT),
    ("current", MOTOR_COUNT),
    ("phase", 1),
    ("prev_action", ACTION_DIM),
    ("episode_step", 1),
    ("edge", 1),
    ("run_up", LeapController.RUN_UP_WIDTH),
))
"""Columns of a stored state (``TaskConfig.replay_starts``): joint coordinates (the trunk's x
relative to the near edge), joint velocities, motor currents, PMTG phase, previous action, episode
step, the LiDAR edge's distance ahead of the trunk, and with a leap program the program's run-up."""
REPLAY_WIDTH = _REPLAY["run_up"].stop
"""Floats per stored state."""


class _Trunk(NamedTuple):
    """The trunk's state after a physics step, ``(E,)`` per field (``pos`` ``(E, 3)``)."""

    finite: torch.Tensor
    """Whether the env's coordinates and velocities are finite."""
    overflow: torch.Tensor
    """Whether a solver buffer overflowed in the step (:attr:`~agile_newton.sim.A1Sim.overflow`):
    the state came from physics steps with constraint rows or contacts left out."""
    pos: torch.Tensor
    """Trunk position [m]."""
    x: torch.Tensor
    """Position along the course [m]."""
    z: torch.Tensor
    """Height over the course surface [m]."""
    tilt: torch.Tensor
    """Angle of the trunk's up axis from the vertical [rad]."""
    over_gap: torch.Tensor
    """Whether the trunk is above the gap."""
    forward_velocity: torch.Tensor
    """Forward trunk speed [m/s]."""

    @property
    def sound(self) -> torch.Tensor:
        """Whether the physics step is one to go on from: finite, and no buffer overflowed."""
        return self.finite & ~self.overflow


class _Ending(NamedTuple):
    """How each episode ends in a step, ``(E,)`` bool per field."""

    success: torch.Tensor
    fell_into_gap: torch.Tensor
    fell_over: torch.Tensor
    nonfinite: torch.Tensor
    overflow: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor

    def info(self) -> dict[str, torch.Tensor]:
        """The step info's ending flags."""
        return {
            "success": self.success,
            "fell_into_gap": self.fell_into_gap,
            "fell_over": self.fell_over,
            "nonfinite": self.nonfinite,
            "overflow": self.overflow,
        }


class MentorEnv:
    """Vector environment of the gap (or hurdle) task with a mentor's target (the paper's checkpoint).

    ``reset()`` and ``step(actions)`` return torch tensors on the sim's device; the
    observation tensor is a view of a Warp array. Done envs reset automatically, alone.

    Args:
        num_envs: Number of envs (E); must be positive and divisible by ``population``.
        population: Number of groups (P) with their own mentor.
        task: Course, curricula, mentor use and episode rules.
        device: Warp device name (``"cpu"``, ``"cuda:0"``).
        seed: Seed of the env's random draws (gap layout, dropout); each member's envs draw from a
            stream of their own (:class:`~agile_newton.seeding.MemberStreams`).
        first_member: Index of this env's group 0 in the whole population, so that a population
            split over several envs draws the layouts it would draw in one.
        mentors: Mentor parameters per group, shape ``(P, 5)`` or ``(5,)`` for all;
            ``None`` uses :data:`~agile_newton.task.DEFAULT_MENTOR`.
        sim_config: Simulation settings.
        pmtg_config: Trajectory-generator ranges.
    """

    obs_layout = OBS_LAYOUT
    obs_dim = OBS_DIM
    action_dim = ACTION_DIM
    action_layout = ACTION_LAYOUT

    def __init__(
        self,
        num_envs: int,
        *,
        population: int = 1,
        task: TaskConfig = TaskConfig(),
        device: str = "cpu",
        seed: int = 0,
        first_member: int = 0,
        mentors: np.ndarray | None = None,
        sim_config: SimConfig = SimConfig(),
        pmtg_config: PMTGConfig = PMTGConfig(),
    ):
        if not isinstance(num_envs, int) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not isinstance(population, int) or population <= 0:
            raise ValueError(f"population must be a positive integer, got {population!r}")
        if num_envs % population:
            raise ValueError(f"population ({population}) must divide num_envs ({num_envs})")
        self.num_envs = num_envs
        self.population = population
        self.first_member = first_member
        self.task = task
        self.spec = read_course(scene_path(task.course))
        self.sim = A1Sim(num_envs, device=device, config=sim_config, course=self.spec)
        self.course = CourseState(self.sim.model, self.spec, self.sim.course_shape_ids)
        self.lidar = Lidar(self.sim.model, self.course.shape_ids, sensor_body=TRUNK_BODY)
        self.device = wp.device_to_torch(self.sim.device)
        if self.sim.device.is_cuda:
            wp.set_stream(
                wp.stream_from_torch(torch.cuda.current_stream(self.device)), device=self.sim.device
            )
        self.dt = self.sim.policy_dt
        seconds = (
            task.episode_seconds if task.training_episode_seconds is None else task.training_episode_seconds
        )
        self.max_episode_steps = max(1, round(seconds / self.dt))
        self.streams = MemberStreams(
            seed, range(first_member, first_member + population), purpose="course", device=self.device
        )
        """Per-member streams of the gap layouts and the mentor dropout."""
        self.physics_streams = MemberStreams(
            seed, range(first_member, first_member + population), purpose="physics", device=self.device
        )
        """Per-member streams of the physics drawn at resets (``task.randomization``)."""
        self.pmtg = PMTG(num_envs, device=self.device, config=pmtg_config)
        self.leap: LeapController | None = None
        """The controller of ``pmtg_config.leap``, which sets the PMTG's gait program every step
        (and, with an attitude feedback, adds its offsets to the action, from the IMU the step acts
        on). It reads :attr:`sensor_view` only, but for the edge's distance where the step's mentor
        observation is given: the course's there (the mentor's checkpoint holds the same), the
        LiDAR's where it is dropped (or everywhere, with ``pmtg_config.leap.lidar_edge``)."""
        self.leap_edge = LidarEdge(self.lidar, num_envs, dt=self.dt, device=self.device)
        """The near edge located with the LiDAR, whose distance ahead :attr:`sensor_view` holds."""
        self._leap_reads_lidar = False
        if pmtg_config.leap.theta:
            self.use_leap(
                LeapController(
                    pmtg_config.leap.family,
                    pmtg_config.gait,
                    np.tile(pmtg_config.leap.theta, (num_envs, 1)),
                    dt=self.dt,
                    device=self.device,
                    frequency_range=pmtg_config.frequency,
                ),
                lidar_edge=pmtg_config.leap.lidar_edge,
            )
        self.progress = 0.0
        self.total_env_steps = 0
        """Env steps simulated since construction (``num_envs`` per :meth:`step`)."""

        # zero-copy views of the simulation
        self._q = wp.to_torch(self.sim.joint_q)
        self._initial_q = wp.to_torch(self.sim.initial_q)
        self._initial_qd = wp.to_torch(self.sim.initial_qd)
        self._standing_start_x = self._initial_q[:, 0].clone()
        self._current = wp.to_torch(self.sim.drive.current)
        self._qd = wp.to_torch(self.sim.joint_qd)
        self._overflow = wp.to_torch(self.sim.overflow)
        self._target_q = wp.to_torch(self.sim.drive.target_q)
        self._depth = wp.to_torch(self.lidar.depth)
        self._obs_wp = wp.zeros((num_envs, OBS_DIM), dtype=float, device=self.sim.device)
        self.obs = wp.to_torch(self._obs_wp)
        """Current observations, ``(E, 437)``; shares memory with a Warp array."""
        self._new_gap_start_wp = wp.zeros(num_envs, dtype=float, device=self.sim.device)
        self._new_gap_size_wp = wp.zeros(num_envs, dtype=float, device=self.sim.device)
        self._new_gap_start = wp.to_torch(self._new_gap_start_wp)
        self._new_gap_size = wp.to_torch(self._new_gap_size_wp)
        self._gap_start = wp.to_torch(self.course.gap_start)
        self._gap_size = wp.to_torch(self.course.gap_size)
        self._hurdle_height = wp.to_torch(self.course.hurdle_height)
        self._mask_wp = wp.zeros(num_envs, dtype=bool, device=self.sim.device)
        self._mask = wp.to_torch(self._mask_wp)
        self._init_randomization()

        self.set_mentors(DEFAULT_MENTOR if mentors is None else mentors)
        e = num_envs
        dev = self.device
        self.episode_step = torch.zeros(e, dtype=torch.int64, device=dev)
        self.collected = torch.zeros(e, dtype=torch.bool, device=dev)
        """Whether each env has reached its mentor target in the current episode."""
        self.target = torch.zeros(e, 3, device=dev)
        """Current target position per env (mentor target or track end) [m]."""
        self.prev_distance = torch.zeros(e, device=dev)
        self.prev_action = torch.zeros(e, ACTION_DIM, device=dev)
        self.sensors = Sensors(
            joint_q=self._q,
            joint_qd=self._qd,
            foot_force=wp.to_torch(self.sim.foot_force),
            depth=self._depth,
            tg_phase=self.pmtg.phase,
            last_action=self.prev_action,
            edge=self.leap_edge,
            dt=self.dt,
        )
        """The sensor model that fills :attr:`sensor_view` after every physics step."""
        self.episode_return = torch.zeros(e, device=dev)
        self._track_end = torch.tensor([COURSE_LENGTH, 0.0, TRACK_END_HEIGHT], device=dev)
        self._body_q = wp.to_torch(self.sim.body_q)
        foot_body, foot_offset, foot_radius = toe_spheres(self.sim.model, self.sim.bodies_per_env)
        self._foot_body = torch.as_tensor(foot_body, dtype=torch.long, device=dev)
        self._foot_offset = torch.as_tensor(foot_offset, device=dev)
        self.toe_radius = torch.as_tensor(foot_radius, device=dev)
        """Toe-sphere radius per foot, ``(F,)`` [m], feet in the order of :meth:`toe_positions`."""
        self._max_x = torch.zeros(e, device=dev)
        self._edge_speed = torch.full((e,), math.nan, device=dev)
        self._flight_steps = torch.zeros(e, device=dev)
        self._longest_flight_steps = torch.zeros(e, device=dev)
        self._landed = torch.zeros(e, dtype=torch.bool, device=dev)
        self.gap_level = torch.zeros(e, dtype=torch.int64, device=dev)
        """Level of each env in the ``levels`` gap curriculum (:class:`~agile_newton.task.GapLevels`)."""
        self.replay_bank: StateBank | None = None
        """Each member's stored states for ``task.replay_starts`` (none when it is 0)."""
        if task.replay_starts > 0.0:
            self.replay_bank = StateBank(population, REPLAY_WIDTH, device=dev)
        self._passed_replay_point = torch.zeros(e, dtype=torch.bool, device=dev)
        self._member = torch.arange(e, device=dev) // (e // population)
        self._bin_edges = torch.tensor(GAP_SIZE_BINS[1:], device=dev)
        self._reset_episode_statistics()
        self._goal_dummy = torch.tensor(GOAL_DUMMY, device=dev)

    # ------------------------------------------------------------------ configuration
    def use_leap(self, controller: LeapController | None, *, lidar_edge: bool = False) -> None:
        """Run ``controller``'s programs in every step from now on (``None``: no leap program).

        The step hands its leap work to the controller (:meth:`LeapController.act` before the
        physics, :meth:`LeapController.sense` after it), and each reset restarts the programs of the
        envs it resets.

        Args:
            controller: One program per env (``controller.trigger_step`` of length ``num_envs``).
            lidar_edge: The programs read the near edge only from the LiDAR
                (:class:`~agile_newton.edge_sensing.LidarEdge`, the :attr:`sensor_view`'s
                ``edge_distance``); otherwise from the course where the mentor is observed and from
                the LiDAR where it is dropped out.
        """
        if controller is not None and controller.trigger_step.shape != (self.num_envs,):
            raise ValueError(
                f"a leap controller of {controller.trigger_step.shape[0]} envs for {self.num_envs} envs"
            )
        self.leap = controller
        self._leap_reads_lidar = lidar_edge

    @property
    def sensor_view(self) -> SensorView:
        """What the robot's sensors read after the last step (:class:`~agile_newton.sensors.SensorView`)."""
        return self.sensors.view

    def set_mentors(self, mentors) -> None:
        """Set the mentor of every group, ``(P, 5)`` or ``(5,)`` for all groups."""
        m = torch.as_tensor(np.array(mentors, dtype=np.float32), device=self.device)  # a copy: ours, writable
        if m.shape == (5,):
            m = m.expand(self.population, 5)
        if m.shape != (self.population, 5) or not torch.isfinite(m).all():
            raise ValueError(
                f"mentors must be finite with shape ({self.population}, 5) or (5,), got {tuple(m.shape)}"
            )
        if (m[:, 4] <= 0).any():
            raise ValueError("mentor radius M5 must be positive")
        self.mentors = m.clone()
        """Mentor parameters per group, ``(P, 5)``."""
        self._env_mentor = m.repeat_interleave(self.num_envs // self.population, dim=0)

    def set_progress(self, progress: float) -> None:
        """Set the training progress in [0, 1] that drives the curricula (takes effect at resets)."""
        if not 0.0 <= float(progress) <= 1.0:
            raise ValueError(f"progress must be in [0, 1], got {progress}")
        self.progress = float(progress)

    @property
    def curriculum(self) -> dict[str, float]:
        """Curriculum values at the current progress."""
        return self.task.curriculum_at(self.progress)

    def mentor_target(self) -> torch.Tensor:
        """Mentor target position per env from its mentor and gap: ``(E, 3)`` [m]."""
        m = self._env_mentor
        cx = self._gap_start + self._gap_size * m[:, 0] + m[:, 1]
        cz = WALKING_HEIGHT + self._gap_size * m[:, 2] + m[:, 3]
        return torch.stack((cx, torch.zeros_like(cx), cz), dim=1)

    def com_position(self) -> torch.Tensor:
        """The robot's centre of mass per env in the world frame, ``(E, 3)`` [m] (ground truth, for statistics)."""
        if not hasattr(self, "_body_com"):
            model, b = self.sim.model, self.sim.bodies_per_env
            self._body_com = wp.to_torch(model.body_com).view(self.num_envs, b, 3)
            self._body_mass_view = wp.to_torch(model.body_mass).view(self.num_envs, b)
        mass = self._body_mass_view
        points = transform_points(self._body_q, self._body_com)
        return (points * mass[..., None]).sum(dim=1) / mass.sum(dim=1, keepdim=True)

    def toe_positions(self) -> torch.Tensor:
        """Toe-sphere centres per env in the world frame, ``(E, F, 3)`` [m] (FR, FL, RR, RL)."""
        return transform_points(self._body_q[:, self._foot_body], self._foot_offset)

    def far_side_touch(self) -> torch.Tensor:
        """``(E,)`` bool: a front toe touches the ground past the gap's far edge (ground truth).

        Where a leap lands (:func:`~agile_newton.feet.far_side_contacts`), for statistics; a leap
        program's landing reset senses the landing with the feet's force sensors instead.
        """
        feet = self.toe_positions()[:, :2]
        touching = far_side_contacts(
            feet, self.toe_radius[:2], gap_start=self._gap_start[:, None], gap_size=self._gap_size[:, None]
        )
        return touching.any(dim=1)

    def hurdle_touch(self) -> torch.Tensor:
        """``(E,)`` bool: a toe touches the hurdle's top; never on the gap course.

        A toe in contact (:func:`~agile_newton.feet.foot_contacts`) where the surface below it is the
        hurdle's.
        """
        feet = self.toe_positions()
        shape = dict(
            gap_start=self._gap_start[:, None],
            gap_size=self._gap_size[:, None],
            hurdle_height=self._hurdle_height[:, None],
        )
        on_top = foot_contacts(feet, self.toe_radius, **shape) & (surface_height(feet[..., 0], **shape) > 0.0)
        return on_top.any(dim=1)

    def _in_flight(self) -> torch.Tensor:
        """``(E,)`` bool: no toe sphere touches the course (:func:`~agile_newton.feet.foot_contacts`)."""
        touching = foot_contacts(
            self.toe_positions(),
            self.toe_radius,
            gap_start=self._gap_start[:, None],
            gap_size=self._gap_size[:, None],
            hurdle_height=self._hurdle_height[:, None],
        )
        return ~touching.any(dim=1)

    def _reset_episode_statistics(self) -> None:
        p, bins, dev = self.population, len(GAP_SIZE_BINS), self.device
        self._tally = {
            "episodes": torch.zeros(p, device=dev),
            "cleared": torch.zeros(p, device=dev),
            "bin_episodes": torch.zeros(p, bins, device=dev),
            "bin_cleared": torch.zeros(p, bins, device=dev),
            "collected": torch.zeros(p, device=dev),
            "edge_count": torch.zeros(p, device=dev),
            "edge_speed_sum": torch.zeros(p, device=dev),
            "longest_flight": torch.zeros(p, device=dev),
            "gap_size_sum": torch.zeros(p, device=dev),
            "cleared_size_max": torch.zeros(p, device=dev),
            "overflow": torch.zeros(p, device=dev),
        }

    def _tally_finished(
        self,
        done: torch.Tensor,
        cleared: torch.Tensor,
        longest_flight: torch.Tensor,
        overflow: torch.Tensor | None = None,
    ) -> None:
        """Add the episodes ending in this step to their members' tallies.

        ``overflow`` marks the envs whose episode a buffer overflow ended (``None``: none).
        """
        t, p = self._tally, self.population
        d = done.view(p, -1).float()
        t["episodes"] += d.sum(1)
        if overflow is not None:
            t["overflow"] += (d * overflow.view(p, -1)).sum(1)
        t["cleared"] += (d * cleared.view(p, -1)).sum(1)
        bins = torch.bucketize(self._gap_size, self._bin_edges, right=True)
        one_hot = (
            torch.nn.functional.one_hot(bins, len(GAP_SIZE_BINS)).float().view(p, -1, len(GAP_SIZE_BINS))
        )
        t["bin_episodes"] += (d[..., None] * one_hot).sum(1)
        t["bin_cleared"] += ((d * cleared.view(p, -1))[..., None] * one_hot).sum(1)
        if self.task.use_mentor:
            t["collected"] += (d * self.collected.view(p, -1)).sum(1)
        reached = d * torch.isfinite(self._edge_speed).view(p, -1)
        t["edge_count"] += reached.sum(1)
        t["edge_speed_sum"] += (reached * torch.nan_to_num(self._edge_speed).view(p, -1)).sum(1)
        t["longest_flight"] = torch.maximum(t["longest_flight"], (d * longest_flight.view(p, -1)).amax(1))
        size = self._gap_size.view(p, -1)
        t["gap_size_sum"] += (d * size).sum(1)
        cleared_size = (d * cleared.view(p, -1) * size).amax(1)
        t["cleared_size_max"] = torch.maximum(t["cleared_size_max"], cleared_size)

    def episode_statistics(self) -> dict[str, np.ndarray]:
        """Per-member figures of the episodes finished since the last call (then cleared).

        Returns:
            ``(P,)`` arrays (NaN where a member finished no episode): ``episodes``,
            ``cleared_gap_rate`` (trunk :data:`CLEAR_MARGIN` past the far edge, no fall),
            ``mentor_target_rate`` (mentor target reached; NaN without a mentor),
            ``reached_gap_rate`` (the trunk got to the near edge), ``edge_speed`` (mean forward
            trunk speed [m/s] when the trunk reached the near edge, over the episodes that did)
            and ``longest_flight`` (the longest span without foot contact that ended on the
            ground, of any of them [s]), ``gap_size_mean`` (their mean gap size [m]) and
            ``cleared_size_max`` (the largest gap one of them cleared [m], NaN if none did),
            ``overflow_rate`` (ended by a solver buffer overflow, the step info's ``overflow``);
            ``level_gap_p<q>`` for ``q`` in :data:`LEVEL_QUANTILES`, the percentiles over the
            member's envs of the value of their level now, a gap size or start [m] (NaN without the
            levels curriculum; an env sent to a random level counts at the top);
            and ``cleared_gap_rate_by_size``, ``(P, bins)`` over :data:`GAP_SIZE_BINS`.
        """
        t = {key: value.cpu().numpy().astype(np.float64) for key, value in self._tally.items()}
        self._reset_episode_statistics()
        levels = self._level_gap_percentiles()
        with np.errstate(invalid="ignore", divide="ignore"):
            episodes = np.where(t["episodes"] > 0, t["episodes"], np.nan)
            return {
                "episodes": t["episodes"],
                "cleared_gap_rate": t["cleared"] / episodes,
                "cleared_gap_rate_by_size": np.where(
                    t["bin_episodes"] > 0, t["bin_cleared"] / np.maximum(t["bin_episodes"], 1.0), np.nan
                ),
                "mentor_target_rate": t["collected"] / episodes
                if self.task.use_mentor
                else np.full_like(episodes, np.nan),
                "reached_gap_rate": t["edge_count"] / episodes,
                "edge_speed": np.where(
                    t["edge_count"] > 0, t["edge_speed_sum"] / np.maximum(t["edge_count"], 1.0), np.nan
                ),
                "longest_flight": np.where(t["episodes"] > 0, t["longest_flight"], np.nan),
                "gap_size_mean": t["gap_size_sum"] / episodes,
                "cleared_size_max": np.where(t["cleared_size_max"] > 0, t["cleared_size_max"], np.nan),
                "overflow_rate": t["overflow"] / episodes,
                **levels,
            }

    def _level_gap_percentiles(self) -> dict[str, np.ndarray]:
        """``level_gap_p<q>``: per member, percentiles of its envs' level values (gap sizes or starts) [m]."""
        p = self.population
        if self.task.gap_curriculum != "levels":
            return {f"level_gap_p{q}": np.full(p, np.nan) for q in LEVEL_QUANTILES}
        levels = self.task.gap_levels
        leveled = levels.value(self.gap_level.clamp(max=levels.count - 1).float()).view(p, -1)
        fractions = torch.tensor([q / 100.0 for q in LEVEL_QUANTILES], device=leveled.device)
        values = torch.quantile(leveled, fractions, dim=1).cpu().numpy().astype(np.float64)
        return {f"level_gap_p{q}": values[i] for i, q in enumerate(LEVEL_QUANTILES)}

    # ------------------------------------------------------------------ episode control
    def reset(self, *, seed: int | None = None) -> torch.Tensor:
        """Reset every env and return the first observations ``(E, 437)``."""
        if seed is not None:
            self.streams.reseed(seed)
            self.physics_streams.reseed(seed)
        self._mask.fill_(True)
        self._reset_masked()
        self.sensors.read(self._mask)
        self._write_observations(self._draw_dropout())
        return self.obs

    def step(self, actions: torch.Tensor):
        """Apply ``actions`` ``(E, 15)`` for one policy step (10 ms).

        Returns:
            ``(obs, reward, terminated, truncated, info)``; ``info`` holds per-env tensors:
            ``final_obs`` (the last observation before an auto-reset), ``success``, ``fell_into_gap``,
            ``fell_over``, ``nonfinite``, ``overflow`` (a solver buffer overflowed in the step,
            :attr:`~agile_newton.sim.A1Sim.overflow`: a physics fault that ends the episode as a
            non-finite state does), ``nonfinite_action`` (NaNs acted as 0, infinities as
            +-1), ``mentor_target_reached``, ``forward_velocity`` [m/s], ``trunk_x`` [m] (before an
            auto-reset) and, valid where done, ``episode_return``, ``episode_length``,
            ``cleared_gap`` (the trunk got :data:`CLEAR_MARGIN` past the far edge, no fall),
            ``edge_speed`` (at the near edge [m/s], NaN if not reached) and ``longest_flight``
            (the longest span without foot contact that ended on the ground [s]).
        """
        action, nonfinite_action = self._clean_action(actions)
        dropped = self._draw_dropout()
        executed = action
        if self.leap is not None:
            executed = self.leap.act(self.pmtg, action, self.sensor_view)
        self.pmtg.step(executed, self.dt, self._target_q)
        self.prev_action.copy_(action)
        self.sim.step()
        self.total_env_steps += self.num_envs
        self.episode_step += 1
        self.sensors.read()

        trunk = self._trunk()
        if self.leap is not None:
            near, far = self._leap_edge_reading(dropped, trunk)
            self.leap.sense(self.sensor_view, self.pmtg.phase, edge_distance=near, far_edge_distance=far)
        reward, reached = self._compute_reward(trunk)
        ending = self._check_termination(trunk)
        self.episode_return += reward
        cleared, longest_flight = self._update_episode_statistics(trunk, ending)
        self._write_observations(dropped)
        done = ending.terminated | ending.truncated
        if self.replay_bank is not None:
            self._store_replay_states(trunk, done)
        self._tally_finished(done, cleared, longest_flight, ending.overflow)
        if self.task.gap_curriculum == "levels":
            self._move_gap_levels(done, cleared, ending.fell_into_gap)
        info = {
            "final_obs": torch.nan_to_num(self.obs.clone(), nan=0.0, posinf=0.0, neginf=0.0),
            **ending.info(),
            "nonfinite_action": nonfinite_action,
            "mentor_target_reached": reached,
            **self._episode_info(trunk, cleared, longest_flight),
        }
        self._mask.copy_(done)
        self._reset_masked()
        self.sensors.read(self._mask)
        self._write_observations(dropped, reset_only=True)
        return self.obs, reward, ending.terminated, ending.truncated, info

    # ------------------------------------------------------------------ parts of a step
    def _leap_edge_reading(self, dropped: torch.Tensor, trunk: _Trunk) -> tuple[torch.Tensor, torch.Tensor]:
        """The near and the far edge's distances ahead that the leap programs read this step [m], ``(E,)`` each.

        The LiDAR's (the :attr:`sensor_view`'s) where the mentor is dropped out, and everywhere for
        programs that read only the LiDAR; the course's elsewhere (where the mentor is observed).
        """
        view = self.sensor_view
        if self._leap_reads_lidar:
            return view.edge_distance, view.far_edge_distance
        near = self._gap_start - trunk.x
        far = near + self._gap_size
        return torch.where(dropped, view.edge_distance, near), torch.where(dropped, view.far_edge_distance, far)

    def _episode_info(self, trunk: _Trunk, cleared: torch.Tensor, longest_flight: torch.Tensor) -> dict:
        """The step info's figures of the episodes (copies: the auto-reset does not change them)."""
        return {
            "episode_return": self.episode_return.clone(),
            "episode_length": self.episode_step.clone(),
            "forward_velocity": trunk.forward_velocity,
            "trunk_x": trunk.x.clone(),
            "cleared_gap": cleared,
            "edge_speed": self._edge_speed.clone(),
            "longest_flight": longest_flight,
        }

    def _clean_action(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Check the actions: moved to the env's device, NaNs set to 0, clipped to [-1, 1].

        Returns:
            ``(actions, nonfinite)``: the checked actions, and ``(E,)`` bool, whether each env's
            action held a NaN or an infinity.
        """
        if actions.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {tuple(actions.shape)}"
            )
        action = actions.to(self.device, torch.float32)
        nonfinite = ~torch.isfinite(action).all(dim=1)
        return torch.nan_to_num(action, nan=0.0).clamp_(-1.0, 1.0), nonfinite

    def _trunk(self) -> _Trunk:
        """The trunk after the physics step (non-finite coordinates read as 0)."""
        q, qd = self._q, self._qd
        pos = torch.nan_to_num(q[:, :3])
        quat = torch.nan_to_num(q[:, 3:7])
        up_z = 1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2)
        x = pos[:, 0]
        return _Trunk(
            finite=torch.isfinite(q).all(dim=1) & torch.isfinite(qd).all(dim=1),
            overflow=self._overflow.clone(),
            pos=pos,
            x=x,
            z=pos[:, 2],
            tilt=torch.acos(up_z.clamp(-1.0, 1.0)),
            over_gap=(x >= self._gap_start) & (x <= self._gap_start + self._gap_size),
            forward_velocity=torch.nan_to_num(qd[:, 0]),
        )

    def _compute_reward(self, trunk: _Trunk) -> tuple[torch.Tensor, torch.Tensor]:
        """The paper's reward: progress toward the target, plus a bonus where the mentor target is reached.

        Once the mentor target is reached, the target is the track end. A physics fault (a
        non-finite state or a buffer overflow) is rewarded 0.

        Returns:
            ``(reward, reached)``, ``(E,)`` each; ``reached`` marks the envs that reached their
            mentor target in this step.
        """
        pos = trunk.pos
        distance = torch.linalg.vector_norm(self.target - pos, dim=1)
        reward = self.prev_distance - distance
        radius = self._env_mentor[:, 4]
        reached = (~self.collected) & (distance <= radius) & self.task.use_mentor
        reward = reward + self.task.mentor_target_bonus * reached
        self.collected |= reached
        self.target = torch.where(self.collected[:, None], self._track_end, self.target)
        self.prev_distance = torch.where(
            reached, torch.linalg.vector_norm(self.target - pos, dim=1), distance
        )
        return torch.where(trunk.sound, reward, torch.zeros_like(reward)), reached

    def _check_termination(self, trunk: _Trunk) -> _Ending:
        """How each episode ends in this step, if it does.

        A physics fault, a non-finite state or a buffer overflow (an env may show both), ends
        the episode and is no fall and no success.
        """
        task, sound = self.task, trunk.sound
        # tipping over with the trunk above the gap is the start of a fall into it
        fell_into_gap = sound & (
            (trunk.z < task.fall_height) | (trunk.over_gap & (trunk.tilt > task.max_tilt))
        )
        fell_over = (
            sound
            & ~fell_into_gap
            & ((trunk.tilt > task.max_tilt) | ((trunk.z < task.min_height) & ~trunk.over_gap))
        )
        success = sound & ~fell_into_gap & ~fell_over & (trunk.x >= COURSE_LENGTH)
        terminated = fell_into_gap | fell_over | success | ~sound
        return _Ending(
            success=success,
            fell_into_gap=fell_into_gap,
            fell_over=fell_over,
            nonfinite=~trunk.finite,
            overflow=trunk.overflow,
            terminated=terminated,
            truncated=~terminated & (self.episode_step >= self.max_episode_steps),
        )

    def _move_gap_levels(
        self, done: torch.Tensor, cleared: torch.Tensor, fell_into_gap: torch.Tensor
    ) -> None:
        """Move the gap level of every env whose episode ends (:class:`~agile_newton.task.GapLevels`).

        One past the top level stands for "a random level", drawn at the reset.
        """
        short = fell_into_gap
        if self.task.gap_levels.demote == "short":
            short = short | ~(self._max_x >= self._gap_start)
        step = torch.where(cleared, 1, torch.where(short, -1, 0))
        self.gap_level = torch.where(done, (self.gap_level + step).clamp(min=0), self.gap_level)

    def _update_episode_statistics(self, trunk: _Trunk, ending: _Ending) -> tuple[torch.Tensor, torch.Tensor]:
        """Carry the per-episode figures (edge speed, furthest x, flight) one step on.

        Returns:
            ``(cleared, longest_flight)``, ``(E,)`` each: whether the episode has cleared the gap
            (valid where it ends) and its longest flight so far [s].
        """
        x, sound = trunk.x, trunk.sound
        first_at_edge = (x >= self._gap_start) & torch.isnan(self._edge_speed)
        self._edge_speed = torch.where(first_at_edge, trunk.forward_velocity, self._edge_speed)
        torch.maximum(self._max_x, torch.where(sound, x, self._max_x), out=self._max_x)
        airborne = self._in_flight()
        self._landed |= ~airborne
        flying = airborne & sound & self._landed  # the drop at the start of an episode is no flight
        # a flight counts once it ends with a foot on the ground: a fall into the gap is no flight
        landing = ~airborne & (self._flight_steps > 0)
        landed = torch.where(landing, self._flight_steps, torch.zeros_like(self._flight_steps))
        torch.maximum(self._longest_flight_steps, landed, out=self._longest_flight_steps)
        self._flight_steps = torch.where(
            flying, self._flight_steps + 1.0, torch.zeros_like(self._flight_steps)
        )
        fell = ending.fell_into_gap | ending.fell_over | ending.nonfinite | ending.overflow
        cleared = ~fell & (self._max_x >= self._gap_start + self._gap_size + CLEAR_MARGIN)
        return cleared, self._longest_flight_steps * self.dt

    def _reset_masked(self) -> None:
        """Reset the envs in ``self._mask``: course layout, robot, task state."""
        mask = self._mask
        cur = self.curriculum
        task = self.task
        replay_draw = 5 if task.running_start > 0.0 else 2
        draws = replay_draw + (2 if self.replay_bank is not None else 0)
        u = self.streams.rand(draws, self.num_envs // self.population).transpose(0, 1).reshape(draws, -1)
        self._new_gap_start.copy_(
            cur["gap_start_low"] + u[0] * (cur["gap_start_high"] - cur["gap_start_low"])
        )
        self._new_gap_size.copy_(cur["gap_size_low"] + u[1] * (cur["gap_size_high"] - cur["gap_size_low"]))
        if task.gap_curriculum == "levels":
            levels = task.gap_levels
            beyond_top = self.gap_level >= levels.count
            self.gap_level = torch.where(beyond_top, (u[1] * levels.count).long(), self.gap_level)
            leveled = self._new_gap_size if levels.quantity == "size" else self._new_gap_start
            leveled.copy_(levels.value(self.gap_level.float()))
        if task.running_start > 0.0:
            (d_lo, d_hi), (v_lo, v_hi) = task.running_start_distance, task.running_start_speed
            running = mask & (u[2] < task.running_start)
            start_x = self._new_gap_start - (d_lo + u[3] * (d_hi - d_lo))
            self._initial_q[:, 0] = torch.where(running, start_x, self._standing_start_x)
            self._initial_qd[:, 0] = torch.where(running, v_lo + u[4] * (v_hi - v_lo), 0.0)
        replayed = None
        if self.replay_bank is not None:
            rows, stored = self.replay_bank.sample(self._member, u[replay_draw + 1])
            replayed = mask & stored & (u[replay_draw] < task.replay_starts)
        kept = None  # the sim's initial state, kept for the other resets: a stored start is this one's
        if replayed is not None and replayed.any():
            kept = self._initial_q.clone(), self._initial_qd.clone()
            q = rows[:, _REPLAY["q"]].clone()
            q[:, 0] += self._new_gap_start  # stored relative to the near edge
            self._initial_q.copy_(torch.where(replayed[:, None], q, kept[0]))
            self._initial_qd.copy_(torch.where(replayed[:, None], rows[:, _REPLAY["qd"]], kept[1]))
        self.sim.reset_envs(self._mask_wp)
        if kept is not None:
            self._initial_q.copy_(kept[0])
            self._initial_qd.copy_(kept[1])
        self.course.apply(
            self._new_gap_start_wp, self._new_gap_size_wp, env_mask=self._mask_wp, validate=False
        )
        flags = newton.ModelFlags.SHAPE_PROPERTIES
        if task.randomization.enabled and bool(mask.any()):
            flags |= self._draw_physics(mask)
        self.sim.solver.notify_model_changed(flags)
        self.pmtg.reset(mask)
        if self.leap is not None:
            self.leap.reset(mask)
        self.sensors.reset(mask)
        self.episode_step.masked_fill_(mask, 0)
        self._max_x.masked_fill_(mask, -math.inf)
        self._edge_speed.masked_fill_(mask, math.nan)
        self._flight_steps.masked_fill_(mask, 0.0)
        self._longest_flight_steps.masked_fill_(mask, 0.0)
        self._landed.masked_fill_(mask, False)
        self.episode_return.masked_fill_(mask, 0.0)
        self.prev_action.masked_fill_(mask[:, None], 0.0)
        self.collected.masked_fill_(mask, not self.task.use_mentor)
        track_end = self._track_end.expand(self.num_envs, 3)
        start_target = self.mentor_target() if self.task.use_mentor else track_end
        self.target = torch.where(mask[:, None], start_target, self.target)
        pos = self._q[:, :3]
        self.prev_distance = torch.where(
            mask, torch.linalg.vector_norm(self.target - pos, dim=1), self.prev_distance
        )
        self._passed_replay_point.masked_fill_(mask, False)
        if replayed is not None:
            self._continue_replayed(replayed, rows)

    def _init_randomization(self) -> None:
        """Views of the model's friction and trunk inertia, and their values as built (``task.randomization``)."""
        model = self.sim.model
        self._shape_mu = wp.to_torch(model.shape_material_mu)
        world = wp.to_torch(model.shape_world).long()
        self._shape_env = world.clamp(min=0)
        self._env_shapes = world >= 0
        starts = model.body_world_start.numpy()[: self.num_envs]
        self._trunk_body = torch.as_tensor(starts + TRUNK_BODY, dtype=torch.long, device=self.device)
        self._body_mass = wp.to_torch(model.body_mass)
        self._body_inv_mass = wp.to_torch(model.body_inv_mass)
        self._body_inertia = wp.to_torch(model.body_inertia)
        self._body_inv_inertia = wp.to_torch(model.body_inv_inertia)
        self._trunk_mass0 = self._body_mass[self._trunk_body].clone()
        self._trunk_inertia0 = self._body_inertia[self._trunk_body].clone()
        config = self.sim.config
        self.friction = torch.full(
            (self.num_envs,), effective_friction(config.robot_contact, config.course_contact), device=self.device
        )
        """Sliding friction of each env's shapes [-], ``(E,)``: the simulation's, or the last draw of
        ``task.randomization.friction``."""
        self.trunk_mass = self._trunk_mass0.clone()
        """Trunk mass of each env [kg], ``(E,)``: the model's, or with the last ``trunk_mass`` draw."""

    def _draw_physics(self, mask: torch.Tensor) -> int:
        """Draw the physics of ``task.randomization`` for the envs in ``mask`` into the model.

        Returns:
            The :class:`newton.ModelFlags` of what changed, for the solver's notification.
        """
        r = self.task.randomization
        u = self.physics_streams.rand(2, self.num_envs // self.population).transpose(0, 1).reshape(2, -1)
        flags = 0
        if r.friction is not None:
            lo, hi = r.friction
            self.friction = torch.where(mask, lo + u[0] * (hi - lo), self.friction)
            shapes = self._env_shapes & mask[self._shape_env]
            self._shape_mu.copy_(torch.where(shapes, self.friction[self._shape_env], self._shape_mu))
            flags |= newton.ModelFlags.SHAPE_PROPERTIES
        if r.trunk_mass is not None:
            lo, hi = r.trunk_mass
            mass = self._trunk_mass0 + lo + u[1] * (hi - lo)
            if (mass <= 0.0).any():
                raise ValueError(f"randomization.trunk_mass {r.trunk_mass} leaves the trunk without mass")
            self.trunk_mass = torch.where(mask, mass, self.trunk_mass)
            inertia = self._trunk_inertia0 * (self.trunk_mass / self._trunk_mass0)[:, None, None]
            body = self._trunk_body
            self._body_mass[body] = self.trunk_mass
            self._body_inv_mass[body] = 1.0 / self.trunk_mass
            self._body_inertia[body] = inertia
            self._body_inv_inertia[body] = torch.linalg.inv(inertia)
            flags |= newton.ModelFlags.BODY_INERTIAL_PROPERTIES
        return flags

    def _store_replay_states(self, trunk: _Trunk, done: torch.Tensor) -> None:
        """Store the state of each episode that has just come near its gap in its member's bank.

        An episode still running, within ``task.replay_start_distance`` of its near edge for the
        first time, and with its leap program (if any) not fired: its row has the trunk's x
        relative to the edge.
        """
        passed = trunk.x >= self._gap_start - self.task.replay_start_distance
        store = passed & ~self._passed_replay_point & ~done & trunk.sound
        self._passed_replay_point |= passed
        if self.leap is not None:
            store &= self.leap.trigger_step < 0
        if not store.any():
            return
        q = self._q.clone()
        q[:, 0] -= self._gap_start
        columns = {
            "q": q,
            "qd": self._qd,
            "current": self._current,
            "phase": self.pmtg.phase[:, None],
            "prev_action": self.prev_action,
            "episode_step": self.episode_step[:, None].float(),
        }
        columns["edge"] = self.leap_edge.distance[:, None]
        if self.leap is not None:
            columns["run_up"] = self.leap.run_up_state()
        row = torch.zeros(self.num_envs, REPLAY_WIDTH, device=self.device)
        for name, value in columns.items():
            row[:, _REPLAY[name]] = value
        self.replay_bank.add(self._member[store], row[store])

    def _continue_replayed(self, replayed: torch.Tensor, rows: torch.Tensor) -> None:
        """Give the envs in ``replayed``, just reset to their stored robot state, the rest of it."""
        where = replayed[:, None]
        self._current.copy_(torch.where(where, rows[:, _REPLAY["current"]], self._current))
        self.pmtg.phase.copy_(torch.where(replayed, rows[:, _REPLAY["phase"]][:, 0], self.pmtg.phase))
        self.prev_action.copy_(torch.where(where, rows[:, _REPLAY["prev_action"]], self.prev_action))
        step = rows[:, _REPLAY["episode_step"]][:, 0].round().long()
        self.episode_step.copy_(torch.where(replayed, step, self.episode_step))
        self._passed_replay_point |= replayed
        if self.leap is not None:
            self.leap.start_run_up(replayed, rows[:, _REPLAY["run_up"]])
        distance = self.leap_edge.distance
        distance.copy_(torch.where(replayed, rows[:, _REPLAY["edge"]][:, 0], distance))

    def _draw_dropout(self) -> torch.Tensor:
        """Draw the envs whose goal vector reads :data:`GOAL_DUMMY` in this step's observations.

        One draw per env and step, true with probability the curriculum's ``dropout``.

        Returns:
            ``(E,)`` bool, true where the goal vector is dropped.
        """
        p_drop = self.curriculum["dropout"]
        return self.streams.rand(self.num_envs // self.population).reshape(self.num_envs) < p_drop

    def _write_observations(self, dropped: torch.Tensor, *, reset_only: bool = False) -> None:
        """Fill :attr:`obs` from the current state, the goal vector dropped out where ``dropped``.

        Every env's row, or with ``reset_only`` only those of the envs in ``self._mask`` (reset
        after the step's observations were written; the LiDAR scans only them): an env's row is
        written once per step, and twice only in the step that resets it (its episode's last and
        its next episode's first observation, under the step's one dropout draw).
        """
        self.lidar.compute(self.sim.state.body_q, env_mask=self._mask_wp if reset_only else None)
        self.sensors.scan(self._mask if reset_only else None)
        view = self.sensors.view
        # the goal vector (the mentor's) from the ground truth
        pos, quat = self._q[:, :3], self._q[:, 3:7]
        _, _, yaw = quat_to_rpy(quat)
        delta = self.target - pos
        heading = torch.atan2(delta[:, 1], delta[:, 0]) - yaw
        heading = torch.remainder(heading + math.pi, 2.0 * math.pi) - math.pi
        goal = torch.stack((torch.linalg.vector_norm(delta, dim=1), heading, delta[:, 2]), dim=1)
        goal = torch.where(dropped[:, None], self._goal_dummy, goal)

        obs, lay = (torch.empty_like(self.obs) if reset_only else self.obs), OBS_LAYOUT
        obs[:, slice(*lay["goal"])] = goal
        obs[:, slice(*lay["imu"])] = view.imu
        obs[:, slice(*lay["joints"])] = view.joint_angles
        obs[:, slice(*lay["lidar"])] = view.lidar
        obs[:, slice(*lay["prev_action"])] = view.last_action
        obs[:, slice(*lay["tg"])] = self.pmtg.observation()
        torch.nan_to_num_(obs, nan=0.0, posinf=0.0, neginf=0.0)
        if reset_only:
            self.obs.copy_(torch.where(self._mask[:, None], obs, self.obs))
