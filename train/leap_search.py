"""Open-loop leap search: a batched cross-entropy search over leap programs for the stage-1 task.

A leap program (:mod:`agile_newton.leap_program`) modulates a gait program (``--gait``, by
default the bound of ``results/gait/best.json``) over the gap: approach offsets in the run-up,
then a spline of ``--family.knot-count`` knots from a searched trigger distance to the near edge,
with the feedback laws that ``--sync-phase``, ``--landing-phase``, ``--attitude-feedback`` and
``--speed-feedback`` add. No policy: the action is zero.

Each generation, ``--population`` programs run from rest, each from ``--starts`` perturbed starts
(:class:`agile_newton.search.starts.StartPerturbation`: joint-angle noise, a push, a yaw rate, a
friction coefficient) over the gap layouts of ``--gap-starts`` x ``--gap-sizes`` (cycled over the
starts), all in one batched :class:`~agile_newton.env.MentorEnv`
(:class:`agile_newton.search.leap_runner.LeapRunner`). A start scores how far its trunk got past
the far edge (at most :data:`~agile_newton.task.CLEAR_MARGIN`), plus ``--clear-bonus`` when it
cleared the gap (trunk ``CLEAR_MARGIN`` past the far edge and upright ``--settle-seconds`` later),
minus ``--fall-cost`` when it fell (into the gap, or over), and on the hurdle course minus
``--hurdle-touch-cost`` when a toe touched the hurdle's top, plus ``--flight-bonus`` times its
longest flight. A program's fitness is its mean score over the starts. The cross-entropy method
(:mod:`agile_newton.search.cem`; ``--algorithm cma`` for CMA-ES) keeps the ``--elite-fraction``
best and draws the next generation from their mean and std (of the numbers ``--searched`` names,
or of all; the others stay as the start has them); the best program so far, by its mean fitness
over every generation that ran it (:class:`~agile_newton.search.algorithm.ProgramArchive`), is
carried over unchanged and scored again. The search's state is saved after every generation
(:mod:`train.search_state`) and ``--resume`` goes on from it. At the end the
``--final-candidates`` best distinct programs run again from ``population * starts /
final_candidates`` new starts each, and the best by that run is written to ``OUT/best.json``
(program, decoded knots, PMTG settings, the options, env steps, wall time) beside
``OUT/generations.csv``::

    python -m train.leap_search --gap-sizes 0.7 --out runs/leap_search
    python -m train.leap_search --gap-sizes 0.7 --out runs/leap_search --resume   # after a stop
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

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
import warp as wp
from tqdm import tqdm

from agile_newton.course import HURDLE_THICKNESS
from agile_newton.errors import UserError
from agile_newton.leap_program import (
    FEEDBACK_LAYOUT,
    FEEDBACK_TERMS,
    SPEED_LAYOUT,
    LeapFamily,
    describe,
    with_attitude_feedback,
    with_frequency_scale,
    with_landing_reset,
    with_phase_sync,
    with_speed_feedback,
)
from agile_newton.pmtg import PMTGConfig
from agile_newton.search import mentor_checkpoint as mentor_search
from agile_newton.search.algorithm import ALGORITHMS, SearchAlgorithm, make_algorithm
from agile_newton.search.leap_runner import (
    EPISODE_SECONDS,
    LeapRunner,
    check_layout,
    layouts,
    phase_spread,
    summary,
)
from agile_newton.search.program_file import (
    leap_data,
    load_leap,
    load_program,
    pmtg_data,
    prior_config,
    with_ranges,
)
from agile_newton.search.starts import StartPerturbation
from agile_newton.task import CourseName
from train import checkpoint as ckpt
from train import search_state
from train.errors import INPUT_ERRORS, OutputError, exit_on_error

__all__ = [  # the library's names the other tools and tests import from here too
    "Args", "Evaluation", "LeapRunner", "evaluate", "layouts", "load_leap", "main", "phase_spread",
    "prepare_evaluation", "prior_config", "search", "with_ranges",
]


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the leap search."""

    out: Path = Path("runs/leap_search")
    """Directory of ``best.json``, ``generations.csv`` and the search's state
    (``search_state.json``); one that holds a search already is refused without ``--resume``."""
    resume: bool = False
    """Go on with the search saved in ``--out`` (the same options) from its last finished
    generation; on a finished search, report its result and run nothing."""
    algorithm: Literal["cem", "cma"] = "cem"
    """Search algorithm: ``cem``, the cross-entropy method, or ``cma``, CMA-ES (the ``cma``
    library; its own population is ``--population`` - 1 beside the carried program)."""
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
    speed_feedback: bool = False
    """Turn the speed feedback (:attr:`agile_newton.leap_program.LeapFamily.speed_feedback`) on, with
    zero gains, in the first generation's centre: the search then also tunes a reference speed and
    the gains of a linear law on the run-up's speed error (the trigger distance and the delta)."""
    speed_init_std: float = 0.3
    """Initial std of the numbers that ``--speed-feedback`` adds."""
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
    flight_bonus: float = 0.0
    """Score per second of the episode's longest flight [m/s]: pays a leap for its time in the air."""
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
    mentor_checkpoint: bool = False
    """Add the mentor's checkpoint's bonus to the score, the mentors searched in groups as stage 1's PBT
    does (``--mentor.*``, :mod:`agile_newton.search.mentor_checkpoint`); the result is chosen unshaped."""
    mentor: mentor_search.MentorCheckpointConfig = mentor_search.MentorCheckpointConfig()
    """The mentor groups of ``--mentor-checkpoint``."""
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
        scores = ("clear_bonus", "fall_cost", "flight_bonus", "hurdle_touch_cost")
        for name in ("init_std", "feedback_init_std", "speed_init_std", "min_std", "settle_seconds", *scores):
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
                check_layout(g_x, g_s, self.family)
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
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"--algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        if self.algorithm == "cma" and self.population < 3:
            raise ValueError(f"--algorithm cma needs a --population of at least 3, got {self.population}")
        mentor_search.check_options(self)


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


def _new_algorithm(args: Args) -> tuple[SearchAlgorithm, PMTGConfig, LeapFamily]:
    """A new search's algorithm, gait and family: centred on the plain gait or on ``--start``."""
    if args.start is None:
        gait, family, mean = load_program(args.gait), args.family, None
    else:
        gait, family, mean, _ = load_leap(args.start)
    gait, mean = _with_range_options(args, gait, family, mean)
    mean = np.zeros(family.dim) if mean is None else mean
    family, mean = _with_phase_options(args, family, mean)
    had = set(family.layout())
    if args.attitude_feedback:
        family, mean = with_attitude_feedback(family, mean, args.feedback_terms)
    if args.speed_feedback:
        family, mean = with_speed_feedback(family, mean)
    added = dict.fromkeys(FEEDBACK_TERMS, args.feedback_init_std)
    added |= dict.fromkeys(SPEED_LAYOUT, args.speed_init_std)
    std = np.array([args.init_std if name in had else added[name] for name in family.layout()])
    algorithm = make_algorithm(
        args.algorithm,
        mean,
        std,
        population=args.population,
        elite_count=max(1, round(args.elite_fraction * args.population)),
        min_std=args.min_std,
        searched=_searched(args, family),
        rng=np.random.default_rng(args.seed),
        first=np.clip(mean, -1.0, 1.0),
        rngs={"layouts": np.random.default_rng([args.seed, 1])},  # apart from the starts' draws
    )
    if args.mentor_checkpoint:  # the population in groups, each with its own mentor and search
        algorithm = mentor_search.mentor_groups(algorithm, args.mentor, args.elite_fraction, args.seed)
    return algorithm, gait, family


def search(args: Args, *, on_generation=None) -> dict:
    """Run the search (with ``args.resume``, go on with the one saved in ``args.out``).

    Args:
        args: The options.
        on_generation: Called with the algorithm after each generation, once its state is saved.

    Returns:
        The result, also written to ``args.out`` (a finished search's saved one with ``args.resume``).
    """
    args.validate()
    options = search_state.options_of(args)
    defaults = search_state.options_of(type(args)())
    with search_state.hold(args.out, resume=args.resume, options=options, defaults=defaults) as saved:
        if saved is not None and saved.finished:
            print(f"{args.out}: the search is finished; its result is {args.out / 'best.json'}", flush=True)
            return saved.result
        return _search(args, options, saved, on_generation)


def _search(args: Args, options: dict, saved: search_state.Saved | None, on_generation) -> dict:
    start = time.perf_counter() - (0.0 if saved is None else saved.wall_s)
    algorithm, gait, family = _new_algorithm(args)  # the gait and family a saved search had too
    if saved is not None:
        algorithm = saved.algorithm
    searched = algorithm.searched
    runner = LeapRunner(args.population * args.starts, args, gait, family)
    runner.env_steps = 0 if saved is None else saved.env_steps
    rng, layout_rng = algorithm.rng, algorithm.rngs["layouts"]
    elite_count = algorithm.elite_count
    first, total = algorithm.generation, args.generations
    bar = tqdm(range(first, total), desc="leap search", unit="gen", file=sys.stderr, dynamic_ncols=True,
               initial=first, total=total)  # fmt: skip
    for generation in bar:
        layout = _layouts(args, args.starts, layout_rng)  # new gap starts with --gap-start-range
        run = mentor_search.run_generation(algorithm, runner, layout, rng, seed=args.seed + generation)
        result, fitness, order = run  # the fitness and order unshaped (the mentor groups learn shaped)
        wall = time.perf_counter() - start
        std = algorithm.std[searched]
        row = _fitness_row(generation, runner, wall, result, fitness, order, elite_count, std)
        row.update(mentor_search.generation_columns(algorithm))  # none without the mentor
        algorithm.rows.append(row)
        search_state.save(args.out, algorithm, options=options, env_steps=runner.env_steps, wall_s=wall)
        bar.set_postfix(best=f"{row['best_fitness']:.2f}", cleared=f"{row['best_cleared']:.0%}")
        tqdm.write(
            f"gen {generation:3d}  best {row['best_fitness']:5.2f} (cleared {row['best_cleared']:.0%}, "
            f"success {row['best_success']:.0%}, crossed {row['best_crossed']:.0%}, "
            f"{row['best_max_x']:+.2f} m past the far edge)  "
            f"elite {row['elite_fitness']:5.2f}  mean {row['mean_fitness']:5.2f}  std {row['std']:.3f}  "
            f"{row['wall_s'] / 60:.1f} min{mentor_search.generation_line(algorithm)}",
            file=sys.stdout,
        )
        if on_generation is not None:
            on_generation(algorithm)
    bar.close()
    candidates = algorithm.archive.distinct_best(args.final_candidates)
    final_layout = _layouts(args, args.population * args.starts // len(candidates), layout_rng)
    final = runner.run(candidates, final_layout, rng, seed=args.seed + args.generations)
    summaries = [summary(final, i) for i in range(len(candidates))]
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
        "pmtg": pmtg_data(gait),
        "leap": leap_data(family, candidates[best]),
        "gait_program": str(args.gait if args.start is None else args.start),
        "final_starts": int(final_layout.shape[0]),
        "final_layouts": final_layout.tolist(),
        **summaries[best],
        "env_steps": runner.env_steps,
        "wall_s": time.perf_counter() - start,
        "search": options,
        **mentor_search.result_fields(algorithm),
    }
    ckpt.save_json(result, args.out / "best.json")
    steps, wall = runner.env_steps, result["wall_s"]
    search_state.save(args.out, algorithm, options=options, env_steps=steps, wall_s=wall, finished=True)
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
        **summary(r, 0),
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
        "pmtg": pmtg_data(episodes.gait),
        "leap": leap_data(family, theta),
        "search": search_state.options_of(args),
    }


def main(argv: list[str] | None = None, *, on_generation=None) -> None:
    """Command line: search leap programs, or evaluate one (``--evaluate``); optionally write JSON.

    Ctrl-C (or a SIGTERM) stops a search after its last finished generation, whose state is saved,
    and prints the command line that resumes it (exit status 130). ``on_generation`` is
    :func:`search`'s.
    """
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    resume = "train.leap_search" if args.evaluate is None else None
    with exit_on_error(catch=(*INPUT_ERRORS, UserError), resume=resume, argv=argv):
        if args.evaluate is None:
            result = search(args, on_generation=on_generation)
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
