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

import itertools
import math

import newton
import numpy as np
import torch
import warp as wp

from .course import COURSE_LENGTH, CourseState, read_course, scene_path
from .edge_sensing import LidarEdge
from .episode_statistics import EpisodeStatistics
from .feet import far_side_contacts, foot_contacts, surface_height
from .leap_controller import LeapController
from .lidar import AZIMUTH_COUNT, ELEVATION_COUNT, Lidar
from .physics_draws import PhysicsDraws
from .pmtg import ACTION_DIM, ACTION_LAYOUT, PMTG, TG_STATE_DIM, PMTGConfig
from .replay_starts import ReplayStarts
from .robot import MOTOR_COUNT, TRUNK_BODY, toe_spheres
from .rotation import quat_to_yaw, transform_points
from .seeding import MemberStreams
from .sensors import Sensors, SensorView
from .sim import A1Sim, SimConfig
from .state_bank import StateBank
from .task import DEFAULT_MENTOR, WALKING_HEIGHT, TaskConfig
from .terminations import Trunk, check_termination, read_trunk

_SIZES = {"goal": 3, "imu": 5, "joints": MOTOR_COUNT, "lidar": AZIMUTH_COUNT * ELEVATION_COUNT,
          "prev_action": ACTION_DIM, "tg": TG_STATE_DIM}  # fmt: skip
_ENDS = list(itertools.accumulate(_SIZES.values()))
OBS_LAYOUT: dict[str, tuple[int, int]] = {
    name: (end - size, end) for (name, size), end in zip(_SIZES.items(), _ENDS, strict=True)
}
"""Slice ``(start, end)`` of each part of the observation."""
OBS_DIM = _ENDS[-1]
"""Observation size per env."""
GOAL_DUMMY = (0.0, 0.0, 0.0)
"""Values that replace the goal vector when the mentor observation is dropped out."""
TRACK_END_HEIGHT = WALKING_HEIGHT
"""Height of the end-of-track target [m]."""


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
        self.physics = PhysicsDraws(self.sim, task.randomization, self.physics_streams, population)
        """Each env's friction and trunk mass, drawn at its resets with ``task.randomization``."""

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
        self.gap_level = torch.zeros(e, dtype=torch.int64, device=dev)
        """Level of each env in the ``levels`` gap curriculum (:class:`~agile_newton.task.GapLevels`)."""
        course = dict(gap_start=self._gap_start, gap_size=self._gap_size)
        self.statistics = EpisodeStatistics(population, task, **course, dt=self.dt, device=dev)
        """Each env's episode figures and each member's tallies (:meth:`episode_statistics`)."""
        self.replay: ReplayStarts | None = None
        """The replayed starts of ``task.replay_starts`` (none when it is 0)."""
        if task.replay_starts > 0.0:
            self.replay = ReplayStarts(
                task,
                population,
                sim=self.sim,
                pmtg=self.pmtg,
                prev_action=self.prev_action,
                episode_step=self.episode_step,
                edge=self.leap_edge,
                gap_start=self._gap_start,
            )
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
    def friction(self) -> torch.Tensor:
        """Sliding friction of each env's shapes [-], ``(E,)``: :attr:`physics`'s."""
        return self.physics.friction

    @property
    def trunk_mass(self) -> torch.Tensor:
        """Trunk mass of each env [kg], ``(E,)``: :attr:`physics`'s."""
        return self.physics.trunk_mass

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
        """The robot's centre of mass per env in the world frame, ``(E, 3)`` [m].

        Ground truth, for statistics.
        """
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

    @property
    def replay_bank(self) -> StateBank | None:
        """Each member's stored states for ``task.replay_starts`` (none when it is 0)."""
        return None if self.replay is None else self.replay.bank

    def episode_statistics(self) -> dict[str, np.ndarray]:
        """Per-member figures of the episodes finished since the last call (then cleared).

        ``(P,)`` arrays, NaN where a member finished no episode: the rates of the episodes that
        cleared the gap, reached the mentor target or the near edge, the edge speed, the longest
        flight, the gap sizes and the levels; the keys are
        :meth:`~agile_newton.episode_statistics.EpisodeStatistics.report`'s.
        """
        return self.statistics.report(self.gap_level)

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
            ``cleared_gap`` (the trunk got :data:`~agile_newton.task.CLEAR_MARGIN` past the far edge,
            no fall), ``edge_speed`` (at the near edge [m/s], NaN if not reached) and
            ``longest_flight`` (the longest span without foot contact that ended on the ground [s]).
        """
        action, nonfinite_action = self._clean_action(actions)
        dropped = self._draw_dropout()
        self._act(action)
        self._simulate()
        trunk = self._trunk()
        self._sense_leap(dropped, trunk)
        reward, reached = self._compute_reward(trunk)
        ending = check_termination(trunk, self.task, timed_out=self.episode_step >= self.max_episode_steps)
        self.episode_return += reward
        cleared, longest_flight = self.statistics.update(trunk, ending, self._in_flight())
        self._write_observations(dropped)
        done = ending.terminated | ending.truncated
        if self.replay is not None:
            self.replay.store(trunk, done, self.leap)
        self.statistics.tally(done, cleared, longest_flight, self.collected, overflow=ending.overflow)
        self._move_gap_levels(done, cleared, ending.fell_into_gap)
        info = {
            "final_obs": self.obs.clone(),  # finite: the observations are written so
            **ending.info(),
            "nonfinite_action": nonfinite_action,
            "mentor_target_reached": reached,
            **self._episode_info(trunk, cleared, longest_flight),
        }
        self._reset_done(done, dropped)
        return self.obs, reward, ending.terminated, ending.truncated, info

    # ------------------------------------------------------------------ parts of a step
    def _act(self, action: torch.Tensor) -> None:
        """Set the joint targets of ``action``: the leap's :meth:`LeapController.act` (if any), the PMTG's."""
        executed = action if self.leap is None else self.leap.act(self.pmtg, action, self.sensor_view)
        self.pmtg.step(executed, self.dt, self._target_q)
        self.prev_action.copy_(action)

    def _simulate(self) -> None:
        """One policy step of physics, counted, and the sensors read after it."""
        self.sim.step()
        self.total_env_steps += self.num_envs
        self.episode_step += 1
        self.sensors.read()

    def _sense_leap(self, dropped: torch.Tensor, trunk: Trunk) -> None:
        """The leap programs' :meth:`LeapController.sense` after the physics (nothing without them).

        They read the edges' distances ahead from the LiDAR (the :attr:`sensor_view`) where the
        mentor is dropped out, and everywhere for programs that read only the LiDAR; from the
        course elsewhere (where the mentor is observed).
        """
        if self.leap is None:
            return
        view = self.sensor_view
        near, far = view.edge_distance, view.far_edge_distance
        if not self._leap_reads_lidar:
            course_near = self._gap_start - trunk.x
            near = torch.where(dropped, near, course_near)
            far = torch.where(dropped, far, course_near + self._gap_size)
        self.leap.sense(view, self.pmtg.phase, edge_distance=near, far_edge_distance=far)

    def _reset_done(self, done: torch.Tensor, dropped: torch.Tensor) -> None:
        """Reset the envs whose episode is ``done``; their observations become their next episodes' first."""
        self._mask.copy_(done)
        if self._reset_masked():
            self.sensors.read(self._mask)
            self._write_observations(dropped, reset_only=True)

    def _episode_info(self, trunk: Trunk, cleared: torch.Tensor, longest_flight: torch.Tensor) -> dict:
        """The step info's figures of the episodes (copies: the auto-reset does not change them)."""
        return {
            "episode_return": self.episode_return.clone(),
            "episode_length": self.episode_step.clone(),
            "forward_velocity": trunk.forward_velocity,
            "trunk_x": trunk.x.clone(),
            "cleared_gap": cleared,
            "edge_speed": self.statistics.edge_speed.clone(),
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

    def _trunk(self) -> Trunk:
        """The trunk after the physics step (:func:`~agile_newton.terminations.read_trunk`)."""
        course = dict(gap_start=self._gap_start, gap_size=self._gap_size)
        return read_trunk(self._q, self._qd, self._overflow, **course)

    def _compute_reward(self, trunk: Trunk) -> tuple[torch.Tensor, torch.Tensor]:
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

    def _move_gap_levels(
        self, done: torch.Tensor, cleared: torch.Tensor, fell_into_gap: torch.Tensor
    ) -> None:
        """Move the gap level of every env whose episode ends (:class:`~agile_newton.task.GapLevels`).

        One past the top level stands for "a random level", drawn at the reset. Nothing without
        the ``levels`` gap curriculum.
        """
        if self.task.gap_curriculum != "levels":
            return
        short = fell_into_gap
        if self.task.gap_levels.demote == "short":
            short = short | ~(self.statistics.max_x >= self._gap_start)
        step = torch.where(cleared, 1, torch.where(short, -1, 0))
        self.gap_level = torch.where(done, (self.gap_level + step).clamp(min=0), self.gap_level)

    def _reset_masked(self) -> bool:
        """Reset the envs in ``self._mask``: course layout, robot, task state; whether it held one.

        The draws are made in every step (every stream moves on alike); with no env, nothing else.
        """
        mask = self._mask
        cur = self.curriculum
        task = self.task
        replay_draw = 5 if task.running_start > 0.0 else 2
        draws = replay_draw + (ReplayStarts.DRAWS if self.replay is not None else 0)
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
        if not bool(mask.any()):
            return False
        starts = None
        if self.replay is None:
            self.sim.reset_envs(self._mask_wp)
        else:
            starts = self.replay.draw(mask, u[replay_draw:])
            self.replay.reset_robots(self._mask_wp, starts, self._new_gap_start)
        self.course.apply(
            self._new_gap_start_wp, self._new_gap_size_wp, env_mask=self._mask_wp, validate=False
        )
        flags = newton.ModelFlags.SHAPE_PROPERTIES
        if task.randomization.enabled:
            flags |= self.physics.draw(mask)
        self.sim.solver.notify_model_changed(flags)
        self.pmtg.reset(mask)
        if self.leap is not None:
            self.leap.reset(mask)
        self.sensors.reset(mask)
        self.episode_step.masked_fill_(mask, 0)
        self.statistics.start(mask)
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
        if starts is not None:
            self.replay.continue_episodes(mask, starts, self.leap)
        return True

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
        yaw = quat_to_yaw(quat)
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
