"""Leap programs run open loop from perturbed starts on gap layouts, in one batched world.

:class:`LeapRunner` runs a batch of leap programs (:mod:`agile_newton.leap_program`) over a gait
program, each from several perturbed starts (:mod:`agile_newton.search.starts`) on its gap (or
hurdle) layout, in one :class:`~agile_newton.env.MentorEnv` of the stage-1 task, and scores how far
the trunk got past the far edge, whether it cleared the gap, fell or touched the hurdle's top (see
:meth:`LeapRunner.run`). Observers (``observers``) see every step, and ``controller`` makes the
programs' controller, so that a probe can record or change an episode without patching the runner.
Given each program's mentor, a run also tells which starts' trunks passed the mentor's checkpoint
(:mod:`agile_newton.search.mentor_checkpoint`). :func:`summary` reduces one program's starts to
rates and means.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import torch
import warp as wp

from agile_newton.course import COURSE_LENGTH, check_gap
from agile_newton.leap_controller import LeapController
from agile_newton.leap_program import LeapFamily
from agile_newton.pmtg import PMTGConfig
from agile_newton.search.mentor_checkpoint import CheckpointTally
from agile_newton.search.starts import PerturbedStarts, StartPerturbation
from agile_newton.task import CLEAR_MARGIN, CourseName, UniformCurriculum, fixed, make_task

__all__ = [
    "EPISODE_SECONDS",
    "JOINT_TYPES",
    "LeapRunOptions",
    "LeapRunner",
    "Observer",
    "check_layout",
    "layouts",
    "phase_spread",
    "summary",
]

EPISODE_SECONDS = 4.0
"""Length of an evaluation episode, the task's time limit [s]."""
JOINT_TYPES = ("abduction", "hip", "knee")

Observer = Callable[..., None]
"""Called after every step of :meth:`LeapRunner.run` as ``observer(env, info, alive, done)``: the
env after the step (before the runner reads it), the step's info, the envs still in their first
episode before the step, ``(E,)`` bool, and the envs whose episode ended in the step (terminated
or truncated), ``(E,)`` bool. It may read the env and change it (a gait phase, say) before the
next step."""


class LeapRunOptions(Protocol):
    """What :class:`LeapRunner` reads of its options (``train.leap_search.Args`` has them)."""

    course: CourseName
    """Course: ``gap`` or ``hurdle``."""
    hurdle_height: float | None
    """Hurdle height [m] of the hurdle course (``None``: the task's)."""
    perturbation: StartPerturbation
    """Perturbation of the starts."""
    lidar_edge: bool
    """The programs find the near edge with the LiDAR instead of reading it from the course."""
    action_noise: float
    """Std of Gaussian noise on the action in every step (0: none)."""
    seconds: float
    """Longest search episode [s]."""
    settle_seconds: float
    """Time a search episode must stay upright past the clearing line [s]."""
    evaluation_seconds: float
    """Longest evaluation episode [s]."""
    score_success: bool
    """Run search episodes on as evaluation episodes and score the task's success."""
    clear_bonus: float
    """Score of a cleared gap (or a success) on top of the distance past the far edge [m]."""
    fall_cost: float
    """Score a fall costs [m]."""
    flight_bonus: float
    """Score per second of the longest flight [m/s]."""
    hurdle_touch_cost: float
    """Score a toe on the hurdle's top costs [m]."""
    device: str
    """Device: cpu or cuda:N."""
    seed: int
    """Seed of the env."""


class LeapRunner:
    """Runs leap programs open loop from perturbed starts on gap layouts, in one batched world.

    The world is a :class:`~agile_newton.env.MentorEnv` of the stage-1 task on ``args.course``;
    each env's gap is laid out after every reset, and each start is perturbed as
    :class:`~agile_newton.search.starts.StartPerturbation` describes.

    Args:
        num_envs: Envs of the world (programs x starts per call).
        args: Options (course, perturbation, scoring, device, seed): :class:`LeapRunOptions`.
        gait: The gait program the leap programs modulate (leg offsets and ``gait``).
        family: The program family.
        observers: Called after every step (:data:`Observer`); the list :attr:`observers` may
            be changed between runs.
        controller: Makes the programs' controller, called as
            :class:`~agile_newton.leap_controller.LeapController` is (a subclass of it, say).
    """

    def __init__(
        self,
        num_envs: int,
        args: LeapRunOptions,
        gait: PMTGConfig,
        family: LeapFamily,
        *,
        observers: Sequence[Observer] = (),
        controller: Callable[..., LeapController] = LeapController,
    ):
        from agile_newton.env import OBS_LAYOUT, MentorEnv

        task = dataclasses.replace(make_task("1", args.course), episode_seconds=EPISODE_SECONDS)
        self.env = MentorEnv(
            num_envs,
            task=dataclasses.replace(task, gap_size=UniformCurriculum(low=0.9, high=fixed(0.9))),
            device=args.device,
            seed=args.seed,
            pmtg_config=dataclasses.replace(gait, gait=()),
        )
        self.args = args
        self.gait = gait
        self.family = family
        self.env_steps = 0
        self.observers = list(observers)
        self.controller = controller
        sim = self.env.sim
        self.starts = PerturbedStarts(self.env, args.perturbation)
        self._torque = wp.to_torch(sim.drive.torque)
        self._demand = wp.to_torch(sim.drive.tau_demand)
        self._speed = wp.to_torch(sim.drive.speed)
        self._trunk = wp.to_torch(sim.joint_q)[:, :3]  # the trunk's position, after each step
        self._zero = torch.zeros(num_envs, self.env.action_dim, device=self.env.device)
        self._imu = slice(*OBS_LAYOUT["imu"])

    def _lay_out(self, gap_start: torch.Tensor, gap_size: torch.Tensor) -> None:
        course = self.env.course
        course.apply_and_notify(
            self.env.sim.solver,
            wp.from_torch(gap_start),
            wp.from_torch(gap_size),
            hurdle_height=self.args.hurdle_height,
            validate=False,
        )

    @torch.no_grad()
    def run(
        self,
        programs: np.ndarray,
        layout: np.ndarray,
        rng: np.random.Generator,
        *,
        seed: int,
        episode: bool = False,
        mentors: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Run ``programs`` ``(K, dim)``, each from ``len(layout)`` new perturbed starts.

        Args:
            programs: Leap programs in [-1, 1].
            layout: Gap ``(start, size)`` [m] of each start, ``(starts, 2)``; ``num_envs`` must be
                ``K * starts``.
            rng: Draws the perturbed starts.
            seed: Seed of the env's reset.
            episode: Run evaluation episodes (to a fall, the track end or the time limit, at most
                ``--evaluation-seconds``) and record the motors; otherwise search episodes (to a
                fall or ``--settle-seconds`` past the clearing line, at most ``--seconds``; with
                ``--score-success`` as evaluation episodes, without the motors).
            mentors: Each program's mentor ``(K, 5)`` (``M1..M5``); the result then also holds
                ``checkpoint``: whether the trunk came within ``M5`` of the mentor's target after
                a step of the start's first episode, but the step that ended it
                (:class:`~agile_newton.search.mentor_checkpoint.CheckpointTally`). The run is the
                same with or without them.

        Returns:
            ``(K, starts)`` arrays: ``score``, ``cleared``, ``success`` (the track end reached
            upright within the episode, as ``train.eval`` counts it), ``crossed``, ``fell``,
            ``fell_into_gap``, ``touched_hurdle`` (a toe on the hurdle's top), ``overflow`` (ended by a
            solver buffer overflow), ``max_x`` [m] past
            the far edge, ``edge_speed`` and ``peak_speed`` [m/s], ``longest_flight`` [s],
            ``triggered``, ``trigger_phase`` (the gait phase at the trigger [rad], NaN untriggered),
            ``landing_phase`` (the gait phase at the landing, a front toe on the ground past the far
            edge after the trigger, before a landing reset [rad]; NaN where it did not land),
            ``fall_roll`` and ``fall_pitch`` (the trunk's in the last observation of a fall [rad],
            pitch positive nose down; NaN without a fall);
            with ``episode`` also ``motors``, the motor figures of all the envs
            (:meth:`_MotorTally.summary`).
        """
        env, args, k, starts = self.env, self.args, len(programs), len(layout)
        if k * starts != env.num_envs:
            raise ValueError(f"{k} programs x {starts} starts do not fill {env.num_envs} envs")
        dev = env.device
        gap_start = torch.as_tensor(np.tile(layout[:, 0], k), dtype=torch.float32, device=dev)
        gap_size = torch.as_tensor(np.tile(layout[:, 1], k), dtype=torch.float32, device=dev)
        far = gap_start + gap_size
        control = self.controller(
            self.family,
            self.gait.gait,
            np.repeat(programs, starts, axis=0),
            dt=env.dt,
            device=dev,
            frequency_range=self.gait.frequency,
        )
        env.use_leap(control, lidar_edge=args.lidar_edge)
        self.starts.draw(rng)
        env.reset(seed=seed)
        self._lay_out(gap_start, gap_size)
        if env.leap_edge is not None:
            env.leap_edge.reset()  # the reset's scans saw the layout before this one
        before = env.total_env_steps
        n = env.num_envs
        alive = torch.ones(n, dtype=torch.bool, device=dev)
        zeros = torch.zeros(n, device=dev)
        fell, fell_in, overflow, success, touched = (
            torch.zeros(n, dtype=torch.bool, device=dev) for _ in range(5)
        )
        env_cleared = torch.zeros(n, dtype=torch.bool, device=dev)
        max_x = torch.full((n,), -math.inf, device=dev)
        edge_speed = torch.full((n,), math.nan, device=dev)
        peak_speed, flight, settled = zeros.clone(), zeros.clone(), zeros.clone()
        fall_attitude = torch.full((n, 2), math.nan, device=dev)  # roll, pitch at the fall
        motors = _MotorTally(env.sim.drive.actuator, dev) if episode else None
        settle_steps = round(args.settle_seconds / env.dt)
        to_end = episode or args.score_success  # run on to a fall, the track end or the time limit
        seconds = args.evaluation_seconds if to_end else args.seconds
        horizon = max(1, round(seconds / env.dt))
        noise = torch.Generator(device=dev).manual_seed(seed) if args.action_noise > 0.0 else None
        first = _FirstProgram(n, dev)  # an auto-reset restarts an env's program: keep the first's
        checkpoint = None
        if mentors is not None:
            each = torch.as_tensor(np.repeat(mentors, starts, axis=0), dtype=torch.float32, device=dev)
            checkpoint = CheckpointTally(each, gap_start, gap_size)
        for _ in range(horizon):
            first.keep(control, alive)
            program_time = control.program_time()
            action = self._zero
            if noise is not None:
                action = args.action_noise * torch.randn(action.shape, generator=noise, device=dev)
            _, _, terminated, truncated, info = env.step(action)
            for observer in self.observers:
                observer(env, info, alive, terminated | truncated)
            x = info["trunk_x"]
            touched |= env.hurdle_touch() & alive
            if motors is not None:
                window = (program_time >= 0.0) & (program_time <= control.duration)
                motors.add(alive, window, self._torque, self._demand, self._speed)
            done = alive & (terminated | truncated)
            max_x = torch.where(alive, torch.maximum(max_x, x), max_x)
            edge_speed = torch.where(alive, info["edge_speed"], edge_speed)
            peak_speed = torch.where(alive, torch.maximum(peak_speed, info["forward_velocity"]), peak_speed)
            flight = torch.where(alive, info["longest_flight"], flight)
            over = info.get("overflow", torch.zeros_like(done))
            fall = info["fell_over"] | info["fell_into_gap"] | info["nonfinite"]
            fell |= done & fall & ~over
            attitude = info["final_obs"][:, self._imu][:, :2]
            fall_attitude = torch.where((done & fall & ~over)[:, None], attitude, fall_attitude)
            fell_in |= done & info["fell_into_gap"] & ~over
            overflow |= done & over
            env_cleared |= done & info["cleared_gap"]
            success |= done & info["success"]
            alive &= ~done
            if checkpoint is not None:  # the trunk after the step, of the episodes that go on
                checkpoint.update(self._trunk, alive)
            settled = torch.where(alive & (max_x >= far + CLEAR_MARGIN), settled + 1.0, settled)
            if not alive.any() or (not to_end and bool(((~alive) | (settled >= settle_steps)).all())):
                break
        first.keep(control, alive)
        self.env_steps += env.total_env_steps - before
        past = max_x >= far + CLEAR_MARGIN
        # an ended episode has the env's verdict; one still running has cleared once it got past the
        # line (and, in a search, stayed upright --settle-seconds after)
        cleared = env_cleared | (alive & past & (settled >= (0 if to_end else settle_steps)))
        beyond = max_x - far
        score = (
            beyond.clamp(max=CLEAR_MARGIN)
            + args.clear_bonus * (success if args.score_success else cleared).float()
            - args.fall_cost * (fell | overflow).float()
            - args.hurdle_touch_cost * touched.float()
            + args.flight_bonus * flight
        )
        out = {
            "score": score,
            "cleared": cleared,
            "success": success,
            "crossed": max_x >= far,
            "fell": fell,
            "fell_into_gap": fell_in,
            "touched_hurdle": touched,
            "overflow": overflow,
            "max_x": beyond,
            "edge_speed": edge_speed,
            "peak_speed": peak_speed,
            "longest_flight": flight,
            "triggered": first.triggered,
            "trigger_phase": first.trigger_phase,
            "landing_phase": first.landing_phase,
            "fall_roll": fall_attitude[:, 0],
            "fall_pitch": fall_attitude[:, 1],
        }
        if checkpoint is not None:
            out["checkpoint"] = checkpoint.reached
        result = {key: v.cpu().numpy().reshape(k, starts) for key, v in out.items()}
        if motors is not None:
            result["motors"] = motors.summary()
        return result


class _FirstProgram:
    """What each env's program did in its first episode: triggered, the phases at the trigger and landing."""

    def __init__(self, num_envs: int, device: torch.device):
        self.triggered = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self.trigger_phase = torch.full((num_envs,), math.nan, device=device)
        self.landing_phase = torch.full((num_envs,), math.nan, device=device)

    def keep(self, control: LeapController, alive: torch.Tensor) -> None:
        """Take ``control``'s figures of the envs still in their first episode (``alive``)."""
        self.triggered = torch.where(alive, control.trigger_step >= 0, self.triggered)
        self.trigger_phase = torch.where(alive, control.fired_phase, self.trigger_phase)
        self.landing_phase = torch.where(alive, control.landed_phase, self.landing_phase)


class _MotorTally:
    """Motor figures of the envs' first episodes, per joint type, sampled once per policy step.

    Rows: the whole episode, and the program's window (program time 0 to its end).
    """

    def __init__(self, actuator, device: torch.device):
        self.actuator = actuator
        self.samples, self.saturated, self.fast, self.torque, self.speed = (
            torch.zeros(2, 3, device=device) for _ in range(5)
        )

    def add(self, alive, window, torque, demand, speed) -> None:
        """Count one step of the ``alive`` envs (and of those in their ``window``)."""
        a = self.actuator
        w = speed.abs()
        scale = ((a.zero_torque_speed - w) / (a.zero_torque_speed - a.rated_speed)).clamp(0.0, 1.0)
        available = a.torque_constant * a.current_limit * scale
        for row, mask in enumerate((alive, alive & window)):
            m = mask[:, None].expand(-1, 12).reshape(-1, 4, 3)
            self.samples[row] += m.sum((0, 1))
            self.saturated[row] += (m & (demand.abs() >= 0.99 * available).view(-1, 4, 3)).sum((0, 1))
            self.fast[row] += (m & (w > a.rated_speed).view(-1, 4, 3)).sum((0, 1))
            zero = torch.zeros_like(w).view(-1, 4, 3)
            self.torque[row] = torch.maximum(
                self.torque[row], torch.where(m, torque.abs().view(-1, 4, 3), zero).amax((0, 1))
            )
            self.speed[row] = torch.maximum(
                self.speed[row], torch.where(m, w.view(-1, 4, 3), zero).amax((0, 1))
            )

    def summary(self) -> dict:
        """The figures per row and joint type.

        ``saturated_share`` (the PD asked for at least the torque the motor gives at its speed),
        ``over_rated_speed_share`` (faster than the rated speed), ``max_torque`` [N m] and
        ``max_speed`` [rad/s].
        """
        n = self.samples.clamp(min=1.0)
        return {
            row: {
                joint: {
                    "saturated_share": float(self.saturated[r, j] / n[r, j]),
                    "over_rated_speed_share": float(self.fast[r, j] / n[r, j]),
                    "max_torque": float(self.torque[r, j]),
                    "max_speed": float(self.speed[r, j]),
                }
                for j, joint in enumerate(JOINT_TYPES)
            }
            for r, row in enumerate(("episode", "program_window"))
        }


def check_layout(gap_start: float, gap_size: float, family: LeapFamily) -> None:
    """Raise :class:`ValueError` for a gap layout [m] that ``family``'s programs cannot be scored on."""
    check_gap(gap_start, gap_size)
    if gap_start + gap_size + CLEAR_MARGIN > COURSE_LENGTH:
        raise ValueError(
            f"a gap at {gap_start:g} m of {gap_size:g} m leaves no room to clear it ({CLEAR_MARGIN:g} m "
            f"past its far edge within the {COURSE_LENGTH:g} m course)"
        )
    if gap_start - family.trigger_distance[1] <= 0.0:
        raise ValueError(
            f"a gap at {gap_start:g} m is nearer the start than the largest trigger distance "
            f"({family.trigger_distance[1]:g} m)"
        )


def layouts(gap_starts, gap_sizes, count: int) -> np.ndarray:
    """``count`` gap layouts ``(count, 2)``: ``(start, size)`` over ``gap_starts x gap_sizes``, cycled."""
    grid = [(g_x, g_s) for g_s in gap_sizes for g_x in gap_starts]
    return np.asarray([grid[i % len(grid)] for i in range(count)], dtype=np.float64)


def summary(result: dict, index: int) -> dict:
    """Rates and means of one program's starts."""

    def mean(key):
        values = result[key][index]
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else math.nan

    flights = result["longest_flight"][index][result["cleared"][index]]
    over = result["fell"][index] & ~result["fell_into_gap"][index]  # fell over, on either side
    roll, pitch = np.abs(result["fall_roll"][index]), result["fall_pitch"][index]
    return {
        **phase_spread(result["trigger_phase"][index]),
        "score": mean("score"),
        "cleared_rate": float(result["cleared"][index].mean()),
        "success_rate": float(result["success"][index].mean()),
        "crossed_rate": float(result["crossed"][index].mean()),
        "fell_rate": float(result["fell"][index].mean()),
        "fell_into_gap_rate": float(result["fell_into_gap"][index].mean()),
        "touched_hurdle_rate": float(result["touched_hurdle"][index].mean()),
        "fell_forward_rate": float((over & (pitch > roll)).mean()),
        "fell_sideways_rate": float((over & (roll >= np.abs(pitch))).mean()),
        "overflow_rate": float(result["overflow"][index].mean()),
        "triggered_rate": float(result["triggered"][index].mean()),
        "max_x_past_far_edge": mean("max_x"),
        "edge_speed": mean("edge_speed"),
        "peak_speed": mean("peak_speed"),
        "longest_flight": mean("longest_flight"),
        "longest_flight_cleared": float(flights.mean()) if len(flights) else math.nan,
    }


def phase_spread(phases: np.ndarray) -> dict:
    """Circular mean and spread of the gait phases at the trigger (NaNs, untriggered starts, left out).

    Returns:
        ``trigger_phase_mean`` [rad, 0-2 pi] and ``trigger_phase_spread``, the circular standard
        deviation ``sqrt(-2 ln R)`` [rad] (0: one phase; about 1.5 or more: spread over the cycle);
        NaN without phases.
    """
    phases = np.asarray(phases, dtype=np.float64)
    phases = phases[np.isfinite(phases)]
    if not len(phases):
        return {"trigger_phase_mean": math.nan, "trigger_phase_spread": math.nan}
    z = np.exp(1j * phases).mean()
    length = min(abs(z), 1.0)
    spread = math.sqrt(-2.0 * math.log(length)) if length > 0.0 else math.inf
    return {"trigger_phase_mean": float(np.angle(z) % (2.0 * math.pi)), "trigger_phase_spread": spread}
