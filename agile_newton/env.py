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

Envs are split into ``population`` groups of equal size (group ``p`` owns envs
``[p E/P, (p+1) E/P)``), each with its own mentor ``M1..M5``: one batched world trains a
whole stage population.
"""

from __future__ import annotations

import math

import newton
import numpy as np
import torch
import warp as wp

from .course import COURSE_LENGTH, CourseState, read_course, scene_path
from .lidar import Lidar
from .pmtg import ACTION_DIM, PMTG, TG_STATE_DIM, PMTGConfig
from .robot import BASE_COORD_COUNT, MOTOR_COUNT, TRUNK_BODY
from .seeding import MemberStreams
from .sim import A1Sim, SimConfig
from .task import CHECKPOINT_WALKING_HEIGHT, DEFAULT_MENTOR, TaskConfig

OBS_LAYOUT: dict[str, tuple[int, int]] = {}
_start = 0
for _name, _size in (
    ("goal", 3),
    ("imu", 5),
    ("joints", MOTOR_COUNT),
    ("lidar", 400),
    ("prev_action", ACTION_DIM),
    ("tg", TG_STATE_DIM),
):
    OBS_LAYOUT[_name] = (_start, _start + _size)
    _start += _size
OBS_DIM = _start
"""Observation size per env."""
GOAL_DUMMY = (0.0, 0.0, 0.0)
"""Values that replace the goal vector when the mentor observation is dropped out."""
TRACK_END_HEIGHT = CHECKPOINT_WALKING_HEIGHT
"""Height of the end-of-track target [m]."""


def _quat_to_rpy(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    x, y, z, w = quat.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _rotate_inverse(quat: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate world vectors ``v`` into the frame of ``quat`` (xyzw)."""
    q_vec = -quat[:, :3]
    w = quat[:, 3:4]
    t = 2.0 * torch.cross(q_vec, v, dim=1)
    return v + w * t + torch.cross(q_vec, t, dim=1)


class MentorEnv:
    """Vector environment of the gap (or hurdle) task with a mentor's checkpoint.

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
        self.max_episode_steps = max(1, round(task.episode_seconds / self.dt))
        self.streams = MemberStreams(
            seed, range(first_member, first_member + population), purpose="course", device=self.device
        )
        """Per-member streams of the gap layouts and the mentor dropout."""
        self.pmtg = PMTG(num_envs, device=self.device, config=pmtg_config)
        self.progress = 0.0
        self.total_env_steps = 0
        """Env steps simulated since construction (``num_envs`` per :meth:`step`)."""

        # zero-copy views of the simulation
        self._q = wp.to_torch(self.sim.joint_q)
        self._qd = wp.to_torch(self.sim.joint_qd)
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
        self._mask_wp = wp.zeros(num_envs, dtype=bool, device=self.sim.device)
        self._mask = wp.to_torch(self._mask_wp)

        self.set_mentors(DEFAULT_MENTOR if mentors is None else mentors)
        e = num_envs
        dev = self.device
        self.episode_step = torch.zeros(e, dtype=torch.int64, device=dev)
        self.collected = torch.zeros(e, dtype=torch.bool, device=dev)
        """Whether each env has reached its checkpoint in the current episode."""
        self.target = torch.zeros(e, 3, device=dev)
        """Current target position per env (checkpoint or track end) [m]."""
        self.prev_distance = torch.zeros(e, device=dev)
        self.prev_action = torch.zeros(e, ACTION_DIM, device=dev)
        self.episode_return = torch.zeros(e, device=dev)
        self._track_end = torch.tensor([COURSE_LENGTH, 0.0, TRACK_END_HEIGHT], device=dev)
        self._goal_dummy = torch.tensor(GOAL_DUMMY, device=dev)

    # ------------------------------------------------------------------ configuration
    def set_mentors(self, mentors) -> None:
        """Set the mentor of every group, ``(P, 5)`` or ``(5,)`` for all groups."""
        m = torch.as_tensor(np.asarray(mentors, dtype=np.float32), device=self.device)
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

    def checkpoint(self) -> torch.Tensor:
        """Checkpoint position per env from its mentor and gap: ``(E, 3)`` [m]."""
        m = self._env_mentor
        cx = self._gap_start + self._gap_size * m[:, 0] + m[:, 1]
        cz = CHECKPOINT_WALKING_HEIGHT + self._gap_size * m[:, 2] + m[:, 3]
        return torch.stack((cx, torch.zeros_like(cx), cz), dim=1)

    # ------------------------------------------------------------------ episode control
    def reset(self, *, seed: int | None = None) -> torch.Tensor:
        """Reset every env and return the first observations ``(E, 437)``."""
        if seed is not None:
            self.streams.reseed(seed)
        self._mask.fill_(True)
        self._reset_masked()
        self._write_observations()
        return self.obs

    def step(self, actions: torch.Tensor):
        """Apply ``actions`` ``(E, 15)`` for one policy step (10 ms).

        Returns:
            ``(obs, reward, terminated, truncated, info)``; ``info`` holds per-env tensors
            ``final_obs`` (last observation before an auto-reset), ``success``,
            ``fell_into_gap``, ``fell_over``, ``nonfinite``, ``nonfinite_action`` (the action
            held a NaN or an infinity: NaNs act as 0, infinities as +-1), ``checkpoint_reached``,
            ``episode_return`` and ``episode_length`` (valid where done),
            ``forward_velocity`` [m/s] and ``trunk_x`` [m] (trunk position along the course at
            the end of the step, before an auto-reset).
        """
        if actions.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {tuple(actions.shape)}"
            )
        action = actions.to(self.device, torch.float32)
        nonfinite_action = ~torch.isfinite(action).all(dim=1)
        action = torch.nan_to_num(action, nan=0.0).clamp_(-1.0, 1.0)
        self.pmtg.step(action, self.dt, self._target_q)
        self.prev_action.copy_(action)
        self.sim.step()
        self.total_env_steps += self.num_envs
        self.episode_step += 1

        q, qd = self._q, self._qd
        finite = torch.isfinite(q).all(dim=1) & torch.isfinite(qd).all(dim=1)
        pos = torch.nan_to_num(q[:, :3])
        quat = torch.nan_to_num(q[:, 3:7])

        distance = torch.linalg.vector_norm(self.target - pos, dim=1)
        reward = self.prev_distance - distance
        radius = self._env_mentor[:, 4]
        reached = (~self.collected) & (distance <= radius) & self.task.use_mentor
        reward = reward + self.task.checkpoint_bonus * reached
        self.collected |= reached
        self.target = torch.where(self.collected[:, None], self._track_end, self.target)
        self.prev_distance = torch.where(
            reached, torch.linalg.vector_norm(self.target - pos, dim=1), distance
        )

        x, z = pos[:, 0], pos[:, 2]
        up_z = 1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2)
        tilt = torch.acos(up_z.clamp(-1.0, 1.0))
        over_gap = (x >= self._gap_start) & (x <= self._gap_start + self._gap_size)
        # tipping over with the trunk above the gap is the start of a fall into it
        fell_into_gap = finite & ((z < self.task.fall_height) | (over_gap & (tilt > self.task.max_tilt)))
        fell_over = (
            finite & ~fell_into_gap & ((tilt > self.task.max_tilt) | ((z < self.task.min_height) & ~over_gap))
        )
        success = finite & ~fell_into_gap & ~fell_over & (x >= COURSE_LENGTH)
        terminated = fell_into_gap | fell_over | success | ~finite
        truncated = ~terminated & (self.episode_step >= self.max_episode_steps)
        reward = torch.where(finite, reward, torch.zeros_like(reward))
        self.episode_return += reward

        self._write_observations()
        done = terminated | truncated
        info = {
            "final_obs": torch.nan_to_num(self.obs.clone(), nan=0.0, posinf=0.0, neginf=0.0),
            "success": success,
            "fell_into_gap": fell_into_gap,
            "fell_over": fell_over,
            "nonfinite": ~finite,
            "nonfinite_action": nonfinite_action,
            "checkpoint_reached": reached,
            "episode_return": self.episode_return.clone(),
            "episode_length": self.episode_step.clone(),
            "forward_velocity": torch.nan_to_num(qd[:, 0]),
            "trunk_x": x.clone(),
        }
        self._mask.copy_(done)
        self._reset_masked()
        self._write_observations(scan_mask=self._mask_wp)
        return self.obs, reward, terminated, truncated, info

    def _reset_masked(self) -> None:
        """Reset the envs in ``self._mask``: robot, course layout, task state."""
        mask = self._mask
        self.sim.reset_envs(self._mask_wp)
        cur = self.curriculum
        u = self.streams.rand(2, self.num_envs // self.population).transpose(0, 1).reshape(2, self.num_envs)
        self._new_gap_start.copy_(
            cur["gap_start_low"] + u[0] * (cur["gap_start_high"] - cur["gap_start_low"])
        )
        self._new_gap_size.copy_(cur["gap_size_low"] + u[1] * (cur["gap_size_high"] - cur["gap_size_low"]))
        self.course.apply(
            self._new_gap_start_wp, self._new_gap_size_wp, env_mask=self._mask_wp, validate=False
        )
        self.sim.solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)
        self.pmtg.reset(mask)
        self.episode_step.masked_fill_(mask, 0)
        self.episode_return.masked_fill_(mask, 0.0)
        self.prev_action.masked_fill_(mask[:, None], 0.0)
        self.collected.masked_fill_(mask, not self.task.use_mentor)
        start_target = self.checkpoint() if self.task.use_mentor else self._track_end.expand(self.num_envs, 3)
        self.target = torch.where(mask[:, None], start_target, self.target)
        pos = self._q[:, :3]
        self.prev_distance = torch.where(
            mask, torch.linalg.vector_norm(self.target - pos, dim=1), self.prev_distance
        )

    def _write_observations(self, *, scan_mask: wp.array | None = None) -> None:
        """Fill :attr:`obs` from the current state; the LiDAR scans the ``scan_mask`` envs (default all)."""
        self.lidar.compute(self.sim.state.body_q, env_mask=scan_mask)
        q, qd = self._q, self._qd
        pos, quat = q[:, :3], q[:, 3:7]
        roll, pitch, yaw = _quat_to_rpy(quat)
        omega_body = _rotate_inverse(quat, qd[:, 3:6])
        delta = self.target - pos
        heading = torch.atan2(delta[:, 1], delta[:, 0]) - yaw
        heading = torch.remainder(heading + math.pi, 2.0 * math.pi) - math.pi
        goal = torch.stack((torch.linalg.vector_norm(delta, dim=1), heading, delta[:, 2]), dim=1)
        p_drop = self.curriculum["dropout"]
        dropped = self.streams.rand(self.num_envs // self.population).reshape(self.num_envs) < p_drop
        goal = torch.where(dropped[:, None], self._goal_dummy, goal)

        obs, lay = self.obs, OBS_LAYOUT
        obs[:, slice(*lay["goal"])] = goal
        obs[:, slice(*lay["imu"])] = torch.stack(
            (roll, pitch, omega_body[:, 0], omega_body[:, 1], omega_body[:, 2]), 1
        )
        obs[:, slice(*lay["joints"])] = q[:, BASE_COORD_COUNT:]
        obs[:, slice(*lay["lidar"])] = self._depth
        obs[:, slice(*lay["prev_action"])] = self.prev_action
        obs[:, slice(*lay["tg"])] = self.pmtg.observation()
        torch.nan_to_num_(obs, nan=0.0, posinf=0.0, neginf=0.0)
