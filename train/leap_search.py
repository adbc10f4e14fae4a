"""Open-loop leap search: a batched cross-entropy search over leap programs for the stage-1 task.

A leap program (:mod:`agile_newton.leap_program`) modulates a gait program (``--gait``, by
default the bound of ``results/gait/best.json``) over the gap: approach offsets of the TG
actions in the run-up, and from the moment the trunk comes within a searched trigger distance
of the near edge, a piecewise-linear spline of ``--family.knot-count`` knots (TG actions, the
constant hip and knee residuals of each leg pair, and a scale of the gait's phase-locked
residuals) through the last strides, the flight and the landing. No policy and no feedback
but the trigger.

Each generation, ``--population`` programs run from rest, each from ``--starts`` perturbed
starts (:class:`train.gait_search.StartPerturbation`: joint-angle noise, a push, a yaw rate, a
friction coefficient) over the gap layouts of ``--gap-starts`` x ``--gap-sizes`` (cycled over
the starts), all in one batched :class:`~agile_newton.env.MentorEnv`. A start scores how far
its trunk got past the far edge (at most :data:`~agile_newton.task.CLEAR_MARGIN`), plus
``--clear-bonus`` when it cleared the gap (trunk ``CLEAR_MARGIN`` past the far edge and upright
``--settle-seconds`` later), minus ``--fall-cost`` when it fell (into the gap, or over), and on
the hurdle course minus ``--hurdle-touch-cost`` when a toe touched the hurdle's top. A
program's fitness is its mean score over the starts. The cross-entropy method keeps the
``--elite-fraction`` best and draws the next generation from their mean and std (of the numbers
``--searched`` names, or of all; the others stay as the start has them); the best
program so far, by its mean fitness over every generation that ran it
(:class:`~train.gait_search.ProgramArchive`), is carried over unchanged and scored again. At the
end the ``--final-candidates`` best distinct programs run again from ``population * starts /
final_candidates`` new starts each, and the best by that run is written to ``OUT/best.json``
(program, decoded knots, PMTG settings, the options, env steps, wall time) beside
``OUT/generations.csv``::

    python -m train.leap_search --gap-sizes 0.7 --out results/leap_search
    python -m train.leap_search --evaluate results/leap_search/best.json --gap-size 0.9 --json eval.json
    python -m train.leap_search --course hurdle --gap-sizes 0.45 --gap-size 0.45 --out runs/hurdle

``--evaluate`` runs a program file from rest over ``--evaluation-starts`` perturbed starts at
``--gap-start`` / ``--gap-size`` for a whole evaluation episode (4 s, or to the track end), and
reports the cleared rate (the env's rule: 0.5 m past the far edge, no fall), the crossed rate
(trunk past the far edge), the edge speed, the longest flight, and the motors: joint speeds and
how often the PD asked for more torque than the AK80-6 gives (sampled once per policy step),
over the episode and over the program's window.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import tyro
import warp as wp
from tqdm import tqdm

from agile_newton.course import COURSE_LENGTH, HURDLE_THICKNESS, check_gap
from agile_newton.leap_program import (
    FEEDBACK_LAYOUT,
    FEEDBACK_TERMS,
    LeapController,
    LeapFamily,
    LeapPrior,
    describe,
    with_attitude_feedback,
    with_frequency_scale,
    with_landing_reset,
    with_phase_sync,
)
from agile_newton.pmtg import PMTGConfig
from agile_newton.task import CLEAR_MARGIN, CourseName, UniformCurriculum, fixed, make_task
from train import checkpoint as ckpt
from train import gait_search
from train.errors import INPUT_ERRORS, OutputError, exit_on_error
from train.gait_search import PerturbedStarts, ProgramArchive, StartPerturbation

EPISODE_SECONDS = 4.0
"""Length of an evaluation episode, the task's time limit [s]."""
JOINT_TYPES = ("abduction", "hip", "knee")


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the leap search."""

    out: Path = Path("runs/leap_search")
    """Directory of ``best.json`` and ``generations.csv``."""
    evaluate: Path | None = None
    """Evaluate this program file (a ``best.json``) instead of searching."""
    json: Path | None = None
    """Also write the evaluation (or the search's result) to this JSON file."""
    gait: Path = Path("results/gait/best.json")
    """Gait program file (``train.gait_search``'s ``best.json``) the leap programs modulate."""
    start: Path | None = None
    """Centre the first generation on this leap program file (a ``best.json`` of this search, whose
    gait and family it takes) instead of on the plain gait. Its knots keep their numbers, in action
    units of the ranges in use (but for its frequency offsets under ``--frequency``)."""
    family: LeapFamily = LeapFamily()
    """The program family: knots and ranges."""
    residual: float | None = None
    """Largest PMTG residual [rad] instead of the gait file's (0.4); the gait's residual numbers
    are rescaled so that its joint targets stay the same where they were not clipped
    (:func:`with_ranges`)."""
    sync_max_offset: float | None = None
    """Largest frequency offset of the phase sync [Hz]
    (:attr:`agile_newton.leap_program.LeapFamily.sync_max_offset`) instead of the ``--start`` or
    ``--evaluate`` program's (or ``--family``'s)."""
    sync_bias: float | None = None
    """Frequency offset the phase sync prefers [Hz]
    (:attr:`agile_newton.leap_program.LeapFamily.sync_bias`) instead of the ``--start`` or
    ``--evaluate`` program's (or ``--family``'s)."""
    sync_phase: float | None = None
    """Turn the phase sync (:attr:`agile_newton.leap_program.LeapFamily.phase_sync`) on, at this
    trigger phase [rad, 0-2 pi]: of the first generation's centre (the ``--start`` program, or the
    plain gait), or of the ``--evaluate`` program."""
    landing_phase: float | None = None
    """Turn the landing reset (:attr:`agile_newton.leap_program.LeapFamily.landing_reset`) on, at this
    landing phase [rad, 0-2 pi]: of the first generation's centre (the ``--start`` program, or the
    plain gait), or of the ``--evaluate`` program. At its landing (a front toe on the ground past the
    far edge) the gait phase is set to it."""
    attitude_feedback: bool = False
    """Turn the attitude feedback (:attr:`agile_newton.leap_program.LeapFamily.attitude_feedback`)
    on, with zero gains, in the first generation's centre (the ``--start`` program, or the plain
    gait): the search then also tunes the gains of a linear law on the trunk's roll and pitch."""
    feedback_terms: tuple[str, ...] = FEEDBACK_LAYOUT
    """With ``--attitude-feedback``: the gains the feedback is to have (names of
    :data:`agile_newton.leap_program.FEEDBACK_TERMS`). The start program keeps the gains it has; the
    terms it lacks are added at zero gain."""
    feedback_init_std: float = 0.3
    """Initial std of the gains that ``--attitude-feedback`` adds (the other numbers start at
    ``--init-std``)."""
    height: tuple[float, float] | None = None
    """PMTG walking-height range [rad of knee] instead of the gait file's ((-0.4, 0.2)); the gait's
    height number is moved so that its height stays the same."""
    frequency: tuple[float, float] | None = None
    """PMTG frequency range [Hz] instead of the gait file's ((1.5, 4.5)), for the search's
    programs or the ``--evaluate`` program: the gait's frequency number is moved so that its
    frequency stays the same, and a ``--start`` or ``--evaluate`` program's frequency offsets are
    scaled so that they keep their hertz (:func:`with_ranges`). A wider range gives the run-up, the
    knots and the phase sync room above a gait near the top of the old one."""
    course: CourseName = "gap"
    """Course of the search and of ``--evaluate``: ``gap``, or ``hurdle`` (the hurdle at the
    centre of each gap, e.g. ``--gap-sizes 0.45 --gap-size 0.45``, the paper's)."""
    hurdle_height: float | None = None
    """Hurdle height [m] of the hurdle course, in the search and in ``--evaluate``, instead of the
    task's (:data:`agile_newton.course.HURDLE_HEIGHT`, 0.2 m): a lower hurdle, for a search that
    raises it in steps (each one started from the last one's program)."""
    gap_starts: tuple[float, ...] = (2.0, 2.2, 2.5)
    """Gap starts of the search's layouts [m]."""
    gap_sizes: tuple[float, ...] = (0.9,)
    """Gap sizes of the search's layouts [m]."""
    gap_start_range: tuple[float, float] | None = None
    """Draw the gap starts uniformly from ``[low, high]`` [m] instead of ``--gap-starts`` (the
    search: each generation's starts, shared by its programs) and of ``--gap-start``
    (``--evaluate``: one per evaluation start), as stages 2 and 3 draw them."""
    population: int = 64
    """Programs per generation."""
    starts: int = 6
    """Perturbed starts per program and generation, over the layouts in turn."""
    generations: int = 12
    """Generations of the search."""
    elite_fraction: float = 0.15
    """Fraction of each generation the next one is drawn around."""
    init_std: float = 0.5
    """Initial std of every number of the search distribution (programs are clipped to [-1, 1])."""
    min_std: float = 0.05
    """Floor of the search distribution's std."""
    searched: tuple[str, ...] | None = None
    """Names of the program's numbers the search varies (of its family's layout, as ``best.json``'s
    ``leap.layout`` lists them, after the phase and feedback options); the others keep the values of
    the first generation's centre. Default: all of them."""
    seconds: float = 3.6
    """Longest run of a search episode from rest [s]."""
    settle_seconds: float = 1.0
    """Time a search episode must stay upright after the trunk passed the clearing line [s] (or
    until it reaches the track end): an evaluation episode has to run on to the end."""
    clear_bonus: float = 1.0
    """Score of a cleared gap on top of the distance past the far edge [m]."""
    score_success: bool = False
    """Score the task's success instead of the clear: run each search episode as an evaluation
    episode (to a fall, the track end or ``--evaluation-seconds``), and give ``--clear-bonus`` only
    where the trunk reaches the track end upright in time (``train.eval``'s success), so that a
    program that clears the gap and then slows down earns no bonus."""
    fall_cost: float = 0.5
    """Score a fall costs [m]."""
    hurdle_touch_cost: float = 0.0
    """Score it costs [m] that a toe touched the hurdle's top in the episode (``--course hurdle``):
    a search that asks the crossing to clear the hurdle, not to step on it."""
    final_candidates: int = 8
    """Best distinct programs run again at the end, from ``population * starts / final_candidates``
    starts each."""
    evaluation_starts: int = 32
    """Perturbed starts of ``--evaluate``."""
    evaluation_seconds: float = EPISODE_SECONDS
    """Longest evaluation episode [s] (the task's time limit)."""
    gap_start: float = 2.0
    """Gap start of ``--evaluate`` [m] (stage 1)."""
    gap_size: float = 0.9
    """Gap size of ``--evaluate`` [m] (the task's gap)."""
    perturbation: StartPerturbation = StartPerturbation()
    """Perturbation of the starts."""
    lidar_edge: bool = False
    """The programs find the near edge with the LiDAR (:class:`agile_newton.edge_sensing.LidarEdge`,
    from about 2.3 m before it), as they do in stage 3 and its evaluation where the mentor is
    dropped, instead of reading it from the course."""
    action_noise: float = 0.0
    """Std of Gaussian noise on the action in every step (action units; the program runs at a zero
    action), drawn from the run's seed: like a policy's exploration noise over the program
    (``train.eval --action-noise``), so that a search scores how a program holds up under it."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    seed: int = 0
    """Seed of the search and of the starts."""

    def validate(self) -> None:
        """Raise :class:`ValueError` for options that cannot work."""
        positive = ("population", "starts", "generations", "final_candidates", "evaluation_starts")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if not 0.0 < self.elite_fraction <= 1.0:
            raise ValueError(f"--elite-fraction must be in (0, 1], got {self.elite_fraction}")
        for name in ("seconds", "evaluation_seconds"):
            if not 0.0 < getattr(self, name) <= EPISODE_SECONDS:
                flag = "--" + name.replace("_", "-")
                raise ValueError(f"{flag} must be in (0, {EPISODE_SECONDS:g}], got {getattr(self, name)}")
        stds = ("init_std", "feedback_init_std", "min_std")
        for name in (*stds, "settle_seconds", "clear_bonus", "fall_cost", "hurdle_touch_cost"):
            if not getattr(self, name) >= 0.0:
                flag = "--" + name.replace("_", "-")
                raise ValueError(f"{flag} must be non-negative, got {getattr(self, name)}")
        if (self.population * self.starts) % self.final_candidates:
            raise ValueError(
                f"--final-candidates ({self.final_candidates}) must divide --population x --starts "
                f"({self.population * self.starts})"
            )
        if not self.gap_starts or not self.gap_sizes:
            raise ValueError("--gap-starts and --gap-sizes need at least one value each")
        if self.gap_start_range is not None and not self.gap_start_range[0] <= self.gap_start_range[1]:
            raise ValueError(f"--gap-start-range must be low <= high, got {self.gap_start_range}")
        for g_x in (*self.gap_starts, self.gap_start, *(self.gap_start_range or ())):
            for g_s in (*self.gap_sizes, self.gap_size):
                _check_layout(g_x, g_s, self.family)
                if self.course == "hurdle" and g_s <= HURDLE_THICKNESS:
                    raise ValueError(
                        f"gap size {g_s:g} m: the hurdle course needs a gap wider than its "
                        f"{HURDLE_THICKNESS:g} m hurdle"
                    )
        if self.hurdle_touch_cost > 0.0 and self.course != "hurdle":
            raise ValueError("--hurdle-touch-cost needs --course hurdle")
        if self.hurdle_height is not None:
            if self.course != "hurdle":
                raise ValueError("--hurdle-height needs --course hurdle")
            if not (math.isfinite(self.hurdle_height) and self.hurdle_height > 0.0):
                raise ValueError(f"--hurdle-height must be a positive height [m], got {self.hurdle_height}")
        unknown = sorted(set(self.feedback_terms) - set(FEEDBACK_TERMS))
        if unknown:
            raise ValueError(f"--feedback-terms: unknown {unknown}; the terms are {list(FEEDBACK_TERMS)}")
        if self.sync_max_offset is not None and not self.sync_max_offset >= 0.0:
            raise ValueError(f"--sync-max-offset must be non-negative, got {self.sync_max_offset}")
        if self.sync_bias is not None and not math.isfinite(self.sync_bias):
            raise ValueError(f"--sync-bias must be finite, got {self.sync_bias}")
        for name in ("sync_phase", "landing_phase"):
            phase = getattr(self, name)
            if phase is not None and not 0.0 <= phase <= 2.0 * math.pi:
                raise ValueError(f"--{name.replace('_', '-')} must be in [0, 2 pi] rad, got {phase}")
        if not (math.isfinite(self.action_noise) and self.action_noise >= 0.0):
            raise ValueError(f"--action-noise must be a finite std >= 0, got {self.action_noise}")
        lo, hi = self.perturbation.friction
        if not 0.0 < lo <= hi:
            raise ValueError(f"--perturbation.friction must be 0 < low <= high, got {lo} {hi}")


def _check_layout(gap_start: float, gap_size: float, family: LeapFamily) -> None:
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


def _layouts(args: Args, count: int, rng: np.random.Generator, *, evaluation: bool = False) -> np.ndarray:
    """The layouts of a search generation, or with ``evaluation`` of ``--evaluate``, ``(count, 2)``.

    With ``--gap-start-range`` the starts are drawn from ``rng``, uniformly; otherwise they are
    ``--gap-starts`` cycled (``--gap-start`` in an evaluation).
    """
    if args.gap_start_range is None:
        if evaluation:
            return np.tile([[args.gap_start, args.gap_size]], (count, 1))
        return layouts(args.gap_starts, args.gap_sizes, count)
    lo, hi = args.gap_start_range
    sizes = np.resize(np.asarray([args.gap_size] if evaluation else args.gap_sizes, dtype=np.float64), count)
    return np.stack((rng.uniform(lo, hi, count), sizes), axis=1)


class LeapRunner:
    """Runs leap programs open loop from perturbed starts on gap layouts, in one batched world.

    The world is a :class:`~agile_newton.env.MentorEnv` of the stage-1 task on ``args.course``;
    each env's gap is laid out after every reset, and each start is perturbed as
    :class:`~train.gait_search.StartPerturbation` describes.

    Args:
        num_envs: Envs of the world (programs x starts per call).
        args: Options (perturbation, scoring, device, seed).
        gait: The gait program the leap programs modulate (leg offsets and ``gait``).
        family: The program family.
    """

    def __init__(self, num_envs: int, args: Args, gait: PMTGConfig, family: LeapFamily):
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
        sim = self.env.sim
        self.starts = PerturbedStarts(self.env, args.perturbation)
        self._torque = wp.to_torch(sim.drive.torque)
        self._demand = wp.to_torch(sim.drive.tau_demand)
        self._speed = wp.to_torch(sim.drive.speed)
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
        control = LeapController(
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
        for _ in range(horizon):
            first.keep(control, alive)
            program_time = control.program_time()
            action = self._zero
            if noise is not None:
                action = args.action_noise * torch.randn(action.shape, generator=noise, device=dev)
            _, _, terminated, truncated, info = env.step(action)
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
        result = {key: v.cpu().numpy().reshape(k, starts) for key, v in out.items()}
        if motors is not None:
            result["motors"] = motors.summary()
        return result


class _FirstProgram:
    """What each env's program did in its first episode: triggered, and the phases at the trigger and landing."""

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


def with_ranges(
    gait: PMTGConfig,
    *,
    residual: float | None,
    height: tuple[float, float] | None,
    frequency: tuple[float, float] | None = None,
) -> PMTGConfig:
    """``gait`` with other PMTG ranges and its program moved so that its joint targets stay the same.

    The residual numbers scale by ``old / new`` residual, the height and the frequency numbers map
    the same height and frequency into the new ranges; the program's other numbers keep their
    values. The targets stay the same wherever the gait's residual sums ``c + a cos + b sin`` were
    within [-1, 1]; where the old range clipped them, the wider one lets more through.

    Raises:
        ValueError: A range does not hold the gait's value (the numbers would leave [-1, 1]).
    """
    program = np.asarray(gait.gait, dtype=np.float64)
    changes = {}
    if frequency is not None:
        (lo, hi), (new_lo, new_hi) = gait.frequency, frequency
        f = lo + 0.5 * (program[0] + 1.0) * (hi - lo)
        if not new_lo <= f <= new_hi or not 0.0 < new_lo < new_hi:
            raise ValueError(
                f"--frequency must hold the gait's frequency {f:.3f} Hz, got {new_lo:g} {new_hi:g}"
            )
        program[0] = 2.0 * (f - new_lo) / (new_hi - new_lo) - 1.0
        changes["frequency"] = (float(new_lo), float(new_hi))
    if residual is not None:
        if not residual >= gait.residual:
            raise ValueError(
                f"--residual must be at least the gait's {gait.residual:g} rad, got {residual:g}"
            )
        program[3:] *= gait.residual / residual
        changes["residual"] = residual
    if height is not None:
        (lo, hi), (new_lo, new_hi) = gait.height, height
        h = lo + 0.5 * (program[2] + 1.0) * (hi - lo)
        if not new_lo <= h <= new_hi or not new_lo < new_hi:
            raise ValueError(f"--height must hold the gait's height {h:.3f}, got {new_lo:g} {new_hi:g}")
        program[2] = 2.0 * (h - new_lo) / (new_hi - new_lo) - 1.0
        changes["height"] = (float(new_lo), float(new_hi))
    return dataclasses.replace(gait, gait=tuple(float(v) for v in program), **changes)


def _pmtg_data(gait: PMTGConfig) -> dict:
    return {
        "leg_offsets": list(gait.leg_offsets),
        "gait": [float(v) for v in gait.gait],
        "residual": gait.residual,
        "height": list(gait.height),
        "frequency": list(gait.frequency),
    }


def _leap_data(family: LeapFamily, theta: np.ndarray) -> dict:
    return {
        "family": dataclasses.asdict(family),
        "layout": family.layout(),
        "theta": [float(v) for v in theta],
        "program": describe(family, theta),
    }


def _with_range_options(
    args: Args, gait: PMTGConfig, family: LeapFamily, theta: np.ndarray | None
) -> tuple[PMTGConfig, np.ndarray | None]:
    """``gait`` with the range options applied, and program ``theta`` kept in hertz.

    ``--residual``, ``--height`` and ``--frequency`` move the gait (:func:`with_ranges`); under
    ``--frequency`` the frequency offsets of ``theta`` (``None``: no program) are scaled so that
    they offset the gait by the same hertz (:func:`~agile_newton.leap_program.with_frequency_scale`).
    """
    wide = with_ranges(gait, residual=args.residual, height=args.height, frequency=args.frequency)
    if theta is not None and args.frequency is not None:
        (lo, hi), (new_lo, new_hi) = gait.frequency, wide.frequency
        theta = with_frequency_scale(family, theta, (hi - lo) / (new_hi - new_lo))
    return wide, theta


def load_leap(path: Path) -> tuple[PMTGConfig, LeapFamily, np.ndarray, dict]:
    """The gait, the family and the program of a leap program file (``best.json`` of this search).

    Returns:
        ``(gait, family, theta, data)``: the file's whole content last.

    Raises:
        CheckpointError: The file is missing or is not a leap program file.
    """
    gait = gait_search.load_program(path)
    try:
        data = json.loads(Path(path).read_text())
        pmtg = data["pmtg"]
        gait = dataclasses.replace(
            gait,
            residual=float(pmtg.get("residual", gait.residual)),
            height=tuple(pmtg.get("height", gait.height)),
            frequency=tuple(pmtg.get("frequency", gait.frequency)),
        )
        leap = data["leap"]
        family = LeapFamily(**{k: tuple(v) if isinstance(v, list) else v for k, v in leap["family"].items()})
        theta = np.asarray(leap["theta"], dtype=np.float64)
        family.decode(theta)
    except (ValueError, KeyError, TypeError) as exc:
        raise ckpt.CheckpointError(f"{path} is not a leap program file ({exc})") from None
    return gait, family, theta, data


def prior_config(path: Path) -> PMTGConfig:
    """The PMTG settings that run the leap program of file ``path`` under a policy.

    The file's gait, PMTG ranges and leg offsets, with the program as
    :attr:`~agile_newton.pmtg.PMTGConfig.leap`: in a :class:`~agile_newton.env.MentorEnv` of these
    settings a zero action runs the program as this search runs it: a program searched on the
    LiDAR's edge (``--lidar-edge``) reads it there too
    (:attr:`~agile_newton.leap_program.LeapPrior.lidar_edge`).

    Raises:
        CheckpointError: The file is missing or is not a leap program file.
    """
    gait, family, theta, data = load_leap(path)
    lidar_edge = bool(data.get("search", {}).get("lidar_edge", False))
    prior = LeapPrior(family=family, theta=tuple(float(v) for v in theta), lidar_edge=lidar_edge)
    return dataclasses.replace(gait, leap=prior)


def _fitness_row(generation: int, runner: LeapRunner, wall: float, result: dict, fitness, order, elite, std):
    best = order[0]
    return {
        "generation": generation,
        "env_steps": runner.env_steps,
        "wall_s": wall,
        "best_fitness": float(fitness[best]),
        "elite_fitness": float(fitness[order[:elite]].mean()),
        "mean_fitness": float(fitness.mean()),
        "best_cleared": float(result["cleared"][best].mean()),
        "best_success": float(result["success"][best].mean()),
        "best_crossed": float(result["crossed"][best].mean()),
        "best_max_x": float(result["max_x"][best].mean()),
        "best_trigger_phase_spread": phase_spread(result["trigger_phase"][best])["trigger_phase_spread"],
        "cleared": float(result["cleared"].mean()),
        "std": float(std.mean()),
    }


def _summary(result: dict, index: int) -> dict:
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


def _with_phase_options(args: Args, family: LeapFamily, theta: np.ndarray) -> tuple[LeapFamily, np.ndarray]:
    """``family`` and program ``theta`` with the sync options and ``--landing-phase``.

    The sync options: ``--sync-phase``, ``--sync-max-offset`` and ``--sync-bias``.
    """
    if args.sync_phase is not None:
        family, theta = with_phase_sync(family, theta, args.sync_phase)
    if args.landing_phase is not None:
        family, theta = with_landing_reset(family, theta, args.landing_phase)
    if args.sync_max_offset is not None:
        family = dataclasses.replace(family, sync_max_offset=args.sync_max_offset)
    if args.sync_bias is not None:
        family = dataclasses.replace(family, sync_bias=args.sync_bias)
    return family, theta


def _searched(args: Args, family: LeapFamily) -> np.ndarray:
    """Which of ``family``'s numbers the search varies (``--searched``), ``(dim,)`` bool.

    Raises:
        ValueError: ``--searched`` names none, or a number the family's programs do not have.
    """
    layout = family.layout()
    if args.searched is None:
        return np.ones(len(layout), dtype=bool)
    if not args.searched:
        raise ValueError("--searched needs the name of at least one number")
    unknown = sorted(set(args.searched) - set(layout))
    if unknown:
        raise ValueError(f"--searched: unknown {unknown}; the program's numbers are {layout}")
    return np.isin(layout, args.searched)


def search(args: Args) -> dict:
    """Run the search; the result (also written to ``args.out``)."""
    args.validate()
    ckpt.check_writable(args.out)
    start = time.perf_counter()
    if args.start is None:
        gait, family, mean = gait_search.load_program(args.gait), args.family, None
    else:
        gait, family, mean, _ = load_leap(args.start)
    gait, mean = _with_range_options(args, gait, family, mean)
    mean = np.zeros(family.dim) if mean is None else mean
    family, mean = _with_phase_options(args, family, mean)
    std = np.full(family.dim, args.init_std)
    if args.attitude_feedback:
        family, mean = with_attitude_feedback(family, mean, args.feedback_terms)
        std = np.append(std, np.full(family.dim - len(std), args.feedback_init_std))
    searched = _searched(args, family)
    std = np.where(searched, std, 0.0)
    runner = LeapRunner(args.population * args.starts, args, gait, family)
    rng = np.random.default_rng(args.seed)
    elite_count = max(1, round(args.elite_fraction * args.population))
    layout_rng = np.random.default_rng([args.seed, 1])  # apart from the starts' draws
    layout = _layouts(args, args.starts, layout_rng)
    archive = ProgramArchive()
    rows = []
    bar = tqdm(range(args.generations), desc="leap search", unit="gen", file=sys.stderr, dynamic_ncols=True)
    for generation in bar:
        programs = np.clip(mean + std * rng.standard_normal((args.population, family.dim)), -1.0, 1.0)
        programs[0] = archive.best() if len(archive) else np.clip(mean, -1.0, 1.0)
        if args.gap_start_range is not None and generation > 0:
            layout = _layouts(args, args.starts, layout_rng)
        result = runner.run(programs, layout, rng, seed=args.seed + generation)
        fitness = result["score"].mean(1)
        order = np.argsort(-fitness)
        elite = programs[order[:elite_count]]
        mean, std = elite.mean(0), np.where(searched, np.maximum(elite.std(0), args.min_std), 0.0)
        for i in {0, *order[:elite_count].tolist()}:  # the carried program is scored again each time
            archive.add(fitness[i], programs[i])
        wall = time.perf_counter() - start
        row = _fitness_row(generation, runner, wall, result, fitness, order, elite_count, std[searched])
        rows.append(row)
        bar.set_postfix(best=f"{row['best_fitness']:.2f}", cleared=f"{row['best_cleared']:.0%}")
        tqdm.write(
            f"gen {generation:3d}  best {row['best_fitness']:5.2f} (cleared {row['best_cleared']:.0%}, "
            f"success {row['best_success']:.0%}, crossed {row['best_crossed']:.0%}, "
            f"{row['best_max_x']:+.2f} m past the far edge)  "
            f"elite {row['elite_fitness']:5.2f}  mean {row['mean_fitness']:5.2f}  std {row['std']:.3f}  "
            f"{row['wall_s'] / 60:.1f} min",
            file=sys.stdout,
        )
    bar.close()
    candidates = archive.distinct_best(args.final_candidates)
    final_layout = _layouts(args, args.population * args.starts // len(candidates), layout_rng)
    final = runner.run(candidates, final_layout, rng, seed=args.seed + args.generations)
    summaries = [_summary(final, i) for i in range(len(candidates))]
    best = int(np.argmax([s["score"] for s in summaries]))
    for rank, i in enumerate(np.argsort([-s["score"] for s in summaries])):
        s = summaries[i]
        print(
            f"final {rank}: score {s['score']:5.2f}  cleared {s['cleared_rate']:.0%}  success "
            f"{s['success_rate']:.0%}  crossed "
            f"{s['crossed_rate']:.0%}  edge speed {s['edge_speed']:.2f} m/s  "
            f"flight {s['longest_flight']:.2f} s",
            flush=True,
        )
    result = {
        "pmtg": _pmtg_data(gait),
        "leap": _leap_data(family, candidates[best]),
        "gait_program": str(args.gait if args.start is None else args.start),
        "final_starts": int(final_layout.shape[0]),
        "final_layouts": final_layout.tolist(),
        **summaries[best],
        "env_steps": runner.env_steps,
        "wall_s": time.perf_counter() - start,
        "search": _plain(args),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "generations.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    ckpt.save_json(result, args.out / "best.json")
    print(f"best program: {args.out / 'best.json'}", flush=True)
    return result


@dataclasses.dataclass
class Evaluation:
    """The episodes of ``--evaluate``, ready to run: the program as it runs and its world.

    Attributes:
        args: The options, with the program's family (phase options applied).
        gait: The gait, with the range options applied.
        theta: The program ``(dim,)``.
        layout: The gap layout of each episode, ``(starts, 2)``: ``(start, size)`` [m].
        runner: The world, one env per episode.
    """

    args: Args
    gait: PMTGConfig
    theta: np.ndarray
    layout: np.ndarray
    runner: LeapRunner

    def run(self) -> dict[str, np.ndarray]:
        """Run the episodes (:meth:`LeapRunner.run` of the one program, seeded by ``args.seed``)."""
        seed = self.args.seed
        rng = np.random.default_rng(seed)
        return self.runner.run(self.theta[None], self.layout, rng, seed=seed, episode=True)


def prepare_evaluation(args: Args) -> Evaluation:
    """The episodes of ``--evaluate``, not yet run.

    The program file ``args.evaluate`` with the range and phase options applied, over
    ``args.evaluation_starts`` perturbed starts.
    """
    gait, family, theta, _ = load_leap(args.evaluate)
    gait, theta = _with_range_options(args, gait, family, theta)
    family, theta = _with_phase_options(args, family, theta)
    args = dataclasses.replace(args, family=family)
    args.validate()
    layout = _layouts(args, args.evaluation_starts, np.random.default_rng([args.seed, 1]), evaluation=True)
    return Evaluation(args, gait, theta, layout, LeapRunner(args.evaluation_starts, args, gait, family))


def evaluate(args: Args) -> dict:
    """Run the program file ``args.evaluate`` over ``args.evaluation_starts`` perturbed starts.

    The result is itself a program file of the program as it ran (its ``"pmtg"``, ``"leap"`` and
    options), with ``--frequency`` and the phase options applied: ``--evaluate``, ``--start`` and
    :func:`prior_config` take it as they take a search's ``best.json``.
    """
    start = time.perf_counter()
    episodes = prepare_evaluation(args)
    args, theta, layout, runner = episodes.args, episodes.theta, episodes.layout, episodes.runner
    family = args.family
    r = episodes.run()
    actuator = runner.env.sim.drive.actuator
    program = describe(family, theta)
    by_start = ("cleared", "success", "crossed", "fell", "fell_into_gap", "touched_hurdle", "max_x")
    by_start += ("edge_speed", "longest_flight", "trigger_phase", "landing_phase", "fall_roll", "fall_pitch")
    return {
        "program": str(args.evaluate),
        "sync_trigger_phase": program.get("trigger_phase"),
        "landing_reset_phase": program.get("landing_phase"),
        "course": args.course,
        "gap_start": args.gap_start if args.gap_start_range is None else None,
        "gap_start_range": args.gap_start_range,
        "gap_size": args.gap_size,
        "starts": args.evaluation_starts,
        **_summary(r, 0),
        "by_start": {"gap_start": layout[:, 0].tolist(), **{key: r[key][0].tolist() for key in by_start}},
        "motors": r["motors"],
        "actuator": {
            "peak_torque": actuator.peak_torque,
            "rated_speed": actuator.rated_speed,
            "zero_torque_speed": actuator.zero_torque_speed,
        },
        "trigger_distance": program["trigger_distance"],
        "program_duration": program["duration"],
        "perturbation": dataclasses.asdict(args.perturbation),
        "action_noise": args.action_noise,
        "lidar_edge": args.lidar_edge,
        "env_steps": runner.env_steps,
        "wall_s": time.perf_counter() - start,
        "pmtg": _pmtg_data(episodes.gait),
        "leap": _leap_data(family, theta),
        "search": _plain(args),
    }


def _plain(args: Args) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def main(argv: list[str] | None = None) -> None:
    """Command line: search leap programs, or evaluate one (``--evaluate``); optionally write JSON."""
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    with exit_on_error(catch=INPUT_ERRORS):
        if args.evaluate is None:
            result = search(args)
        else:
            result = evaluate(args)
            lo_hi = args.gap_start_range
            where = f"{args.gap_start:g}" if lo_hi is None else f"U({lo_hi[0]:g}, {lo_hi[1]:g})"
            print(
                f"{args.evaluate}: {args.course} course, gap {result['gap_size']:g} m at "
                f"{where} m: cleared "
                f"{result['cleared_rate']:.0%} (success {result['success_rate']:.0%}), crossed "
                f"{result['crossed_rate']:.0%} of {result['starts']} "
                f"starts; fell over forward {result['fell_forward_rate']:.0%}, sideways "
                f"{result['fell_sideways_rate']:.0%}; edge speed {result['edge_speed']:.2f} m/s, longest "
                f"flight {result['longest_flight']:.2f} s",
                flush=True,
            )
    if args.json is not None:
        with exit_on_error(catch=INPUT_ERRORS):
            try:
                ckpt.save_json(result, args.json)
            except OSError as exc:
                raise OutputError(f"cannot write {args.json}: {exc.strerror or exc}") from None


if __name__ == "__main__":
    sys.exit(main())
