"""The jump tasks, registered by name: each one's plan from nothing to an evaluated stage 3.

A :class:`JumpTask` holds what differs between obstacles (the course, the gap, the run-up's
curriculum of gap sizes and the program family's options); :meth:`JumpTask.plan` turns it, with
a seed, into the declared :class:`~train.plan.Step` list that ``python -m train.jump`` runs:

1. ``gait``: the open-loop gait search from the zero program (:mod:`train.gait_search`);
2. ``leap_<g>``: leap searches (:mod:`train.leap_search`) over the task's gap sizes in turn, each
   from the last one's program, from fixed gap starts, with the phase sync in the wide frequency
   range (the first one twice as long as the others: it starts from the bare gait);
3. ``leap_gx``: random gap starts, the LiDAR's edge and the attitude feedback added;
4. ``leap_round``: the same search again from the last one's program, repeated (``leap_round_2``,
   ..., each from the best round so far by its check) until an evaluation of its program over
   :data:`CHECK_STARTS` fresh random gap starts (``leap_round_check``, ``leap_round_2_check``, ...)
   succeeds in :data:`ROUND_GOAL`, at most :data:`MOST_ROUNDS` times, and no more once
   :data:`ROUND_PATIENCE` rounds in a row have checked no better than the best before them;
5. ``leap_closed``: the closed-loop numbers only (the feedback gains and the phases), scored on the
   task's success (the track end in time) instead of the clear;
6. ``leap_floors``: on floors of every friction in :data:`FLOOR_FRICTION`, with the speed feedback
   added (the run-up's speed error into the trigger and the delta: a grippier floor slows the gait),
   repeated once if an evaluation over :data:`CHECK_STARTS` fresh starts on those floors
   (``leap_floors_check``) gives it under :data:`ROUND_GOAL`;
7. ``stage_1`` .. ``stage_3``: the paper's stages over the program (:mod:`train.stage`);
8. ``eval``: stage 3 over 100 random gap starts without the mentor (:mod:`train.eval`), and under
   the other floors of :data:`EVALUATION_FRICTIONS` and under :data:`EVALUATION_NOISE` on each floor
   (``eval_friction_1.0``, ``eval_noise_0.03``, ``eval_friction_1.0_noise_0.03``, ...), and the program
   alone (the zero action, ``train.eval --program-alone``) beside it under each
   (``eval_program``, ...);
9. ``analysis``: :mod:`train.analyze`'s paths and motors.

The gait and the fixed-start searches start from perturbed starts (the searches' default: joint
offsets, pushes, floors of friction U(0.4, 0.6)); from ``leap_gx`` on, the searches start from
rest (:data:`FROM_REST`), the gap start the only draw, as the hand-steered chains of ``results/``
searched: on the simulation's floor (:data:`NOMINAL_FLOOR`), then in ``leap_floors`` on every
floor. The settings are the ones those chains and ``results/floors_search`` found, written once
here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from agile_newton.leap_program import FEEDBACK_TERMS
from agile_newton.task import CourseName
from train.plan import Output, Repeat, Step

FROM_REST = (
    "--perturbation.joint-noise", "0", "--perturbation.push-speed", "0", "--perturbation.yaw-rate", "0",
)  # fmt: skip
"""A search's starts from rest, as the stages' evaluation starts: no joint offsets, pushes or yaw."""
NOMINAL_FLOOR = ("--perturbation.friction", "0.5", "0.5")
"""The simulation's own floor (friction 0.5, robot and course)."""
FLOOR_FRICTION = (0.4, 1.0)
"""Friction coefficients [-] of the floors a result has to hold on (drawn uniformly per start)."""
EVALUATION_FRICTIONS = (0.4, 0.7, 1.0)
"""Floors [-] besides the simulation's (0.5) that every evaluation also runs on ("Jumps that hold")."""
EVALUATION_NOISE = 0.03
"""Std of the action noise every evaluation also runs under, on each floor ("Jumps that hold")."""
WIDE_FREQUENCY = (1.5, 6.0)
"""PMTG frequency range [Hz] of the leap searches: room above the gait for the run-up and the sync."""
SYNC_PHASE = 3.9
"""Trigger phase [rad] the phase sync starts at (then searched)."""
LANDING_PHASE = 1.0
"""Landing phase [rad] the landing reset starts at (then searched)."""
ROUND_GOAL = 0.8
"""Success over the check's starts at which the random-start rounds (and the floors') stop [0-1]."""
MOST_ROUNDS = 5
"""Most random-start rounds (``leap_round`` and its repeats)."""
ROUND_PATIENCE = 2
"""Rounds in a row that check no better than the best before them, after which the rounds stop."""
MOST_FLOOR_ROUNDS = 2
"""Most rounds of the floors search (``leap_floors`` and its repeat)."""
CHECK_STARTS = 100
"""Random gap starts of the evaluation that decides on another round (the same ones after each)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Learner:
    """How the stages train with one learner (``train.stage --algo``).

    Attributes:
        envs: The batch's options (``--algo``, ``--num-envs``).
        options: The learner's options in every stage.
        first: Stage 1's and the baseline's options beyond ``options``.
        iterations: Iterations of stages 1, 2 and 3 (the baseline runs their sum).
    """

    envs: tuple[str, ...]
    options: tuple[str, ...] = ()
    first: tuple[str, ...] = ()
    iterations: tuple[int, int, int]


LEARNERS: dict[str, Learner] = {
    # PPO at 512 envs x 24 steps an iteration; its action starts at zero (the program alone) and
    # explores at std 0.01
    "ppo": Learner(
        envs=("--num-envs", "512"),
        options=("--ppo.init-noise-std", "0.01", "--ppo.learning-rate", "1e-5"),
        first=("--ppo.policy-output-gain", "0"),
        iterations=(2, 40, 80),
    ),
    # ARS with the paper's 2 x 32 network: 4 members x 2 x 16 directions, a first episode each an
    # iteration (about 50,000 env steps: the stages' total near PPO's); its policy starts at zero
    "ars": Learner(envs=("--algo", "ars", "--num-envs", "128"), iterations=(1, 10, 20)),
}
"""The stages' learners by name (``train.jump --algo``)."""
RESULTS = Path(__file__).resolve().parents[1] / "results"
"""The repository's ``results/`` (the shipped programs are found there whatever the working directory)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class JumpTask:
    """An obstacle and the settings of its plan.

    Attributes:
        name: Registered name (``--task``).
        course: ``gap`` or ``hurdle`` (the hurdle at the centre of the gap).
        gap_size: The task's gap [m] (the hurdle course's gap around its hurdle).
        run_up_gaps: Gap sizes of the fixed-start leap searches, in order [m]; the last is
            ``gap_size``.
        landing_reset: Programs reset the gait phase at the landing.
        fall_cost: A fall's score cost in the searches [m].
        shipped_program: The task's program shipped in ``results/`` (that of its stages there): what
            ``train.stage --course <name>`` trains over by default (``--leap-program shipped``).
    """

    name: str
    course: CourseName
    gap_size: float
    run_up_gaps: tuple[float, ...]
    shipped_program: Path
    landing_reset: bool = False
    fall_cost: float = 0.5

    def plan(
        self,
        *,
        seed: int,
        gap_size: float | None = None,
        course: CourseName | None = None,
        leap_algorithm: str = "cem",
        flight_bonus: float = 0.0,
        algo: str = "ppo",
        program: Path | None = None,
        baseline: bool = False,
        stage_friction: tuple[float, float] | None = None,
        action_std: float | None = None,
    ) -> list[Step]:
        """The task's steps at ``seed`` (each tool's seed derived from it).

        Args:
            seed: The run's seed.
            gap_size: Another gap [m] (the run-up gaps below it kept).
            course: Another course.
            leap_algorithm: The leap searches' algorithm (``train.leap_search --algorithm``).
            flight_bonus: Score per second of a start's longest flight in every leap search
                (``train.leap_search --flight-bonus``) [m/s]; 0: none.
            algo: The stages' learner (``train.stage --algo``, :data:`LEARNERS`).
            program: A leap program file to train the stages over, in place of the searches' (the
                plan then starts at stage 1).
            baseline: Also train the baseline (one stage, no mentor, random gap starts from the
                start) over the same program at the stages' env steps, and evaluate it as stage 3.
            stage_friction: Train the stages (and the baseline) on floors of friction drawn from
                this range per env (``train.stage --randomization.friction``); ``None``: on the
                simulation's floor, as the paper.
            action_std: PPO's action std in every stage instead of the learner's (0.01).
        """
        if algo not in LEARNERS:
            raise ValueError(f"the stages' learner must be one of {sorted(LEARNERS)}, got {algo!r}")
        if not flight_bonus >= 0.0:
            raise ValueError(f"the flight bonus must be >= 0, got {flight_bonus}")
        learner = LEARNERS[algo]
        if action_std is not None:
            if "--ppo.init-noise-std" not in learner.options:
                raise ValueError(f"an action std is PPO's; the {algo} learner explores in its parameters")
            if not action_std > 0.0:
                raise ValueError(f"the action std must be > 0, got {action_std}")
            options = list(learner.options)
            options[options.index("--ppo.init-noise-std") + 1] = f"{action_std:g}"
            learner = dataclasses.replace(learner, options=tuple(options))
        task = self
        if gap_size is not None or course is not None:
            size = self.gap_size if gap_size is None else gap_size
            gaps = tuple(g for g in self.run_up_gaps if g < size) + (size,)
            task = dataclasses.replace(self, gap_size=size, run_up_gaps=gaps, course=course or self.course)
        base = 1000 * seed  # each step's seed: base + its offset, apart from every other run's
        searches = []
        if program is None:
            searches = [_gait_step(base), *task._leap_steps(base, leap_algorithm, flight_bonus)]
        trained = Output("leap_floors") if program is None else str(program)
        stages = task._stage_steps(seed, trained, baseline, learner, stage_friction)
        return [*searches, *stages, *task._evaluation_steps(baseline)]

    def _leap_steps(self, seed: int, algorithm: str, flight_bonus: float) -> list[Step]:
        bonus = ("--flight-bonus", f"{flight_bonus:g}") if flight_bonus > 0.0 else ()

        def search(offset: int, *options: str | Output) -> tuple[str | Output, ...]:
            return (
                "--out", "{out}", "--course", self.course, "--gap-size", f"{self.gap_size:g}",
                "--fall-cost", f"{self.fall_cost:g}", "--frequency", *map(str, WIDE_FREQUENCY),
                "--algorithm", algorithm, "--seed", str(seed + offset), *options, *bonus,
            )  # fmt: skip

        n = len(self.run_up_gaps)  # the searches' seed offsets are 10 apart; a repeat adds its count
        steps = []
        start: tuple[str | Output, ...] = ("--gait", Output("gait"), "--sync-phase", str(SYNC_PHASE))
        if self.landing_reset:
            start += ("--landing-phase", str(LANDING_PHASE))
        for i, g in enumerate(self.run_up_gaps):
            first = i == 0
            sizes = (f"{g:g}",) if first else (f"{self.run_up_gaps[i - 1]:g}", f"{g:g}")
            name = f"leap_{g:g}"
            options = (
                *start, "--gap-sizes", *sizes, "--population", "48", "--starts", "4" if first else "8",
                "--generations", "24" if first else "12", "--init-std", "0.5" if first else "0.2",
            )  # fmt: skip
            if first:
                options += ("--seconds", "2.6", "--settle-seconds", "0.3")
            steps.append(Step(name=name, tool="train.leap_search", args=search(10 * (i + 1), *options)))
            start = ("--start", Output(name))
        random_gaps = (
            "--gap-sizes", f"{self.gap_size:g}", "--gap-start-range", "2.0", "3.0", "--lidar-edge",
            *FROM_REST,
        )  # fmt: skip
        random_starts = (*random_gaps, *NOMINAL_FLOOR)
        floors = (*random_gaps, "--perturbation.friction", *map(str, FLOOR_FRICTION))
        wide = ("--population", "32", "--starts", "16", "--final-candidates", "4")
        closed = ("trigger_phase", *(("landing_phase",) if self.landing_reset else ()), *FEEDBACK_TERMS)

        def check(step: str, offset: int, starts: tuple[str, ...]) -> Step:  # the same starts each round
            return Step(
                name="check",
                tool="train.leap_search",
                args=(
                    "--evaluate", Output(step), "--course", self.course, "--gap-size", f"{self.gap_size:g}",
                    *starts, "--evaluation-starts", str(CHECK_STARTS), "--seed", str(seed + offset + 9),
                    "--json", "{out}/eval.json",
                ),
                result="eval.json",
                state=None,
            )  # fmt: skip

        steps += [
            Step(
                name="leap_gx",
                tool="train.leap_search",
                args=search(
                    10 * (n + 1), *start, *random_starts, *wide, "--generations", "12", "--init-std", "0.1",
                    "--attitude-feedback", "--feedback-terms", *FEEDBACK_TERMS, "--feedback-init-std", "0.3",
                ),
            ),
            Step(
                name="leap_round",
                tool="train.leap_search",
                args=search(
                    10 * (n + 2), "--start", Output("leap_gx"), *random_starts, *wide, "--generations", "11",
                    "--init-std", "0.05",
                ),
                repeat=Repeat(
                    rate="success_rate", goal=ROUND_GOAL, most=MOST_ROUNDS, patience=ROUND_PATIENCE,
                    check=check("leap_round", 10 * (n + 2), random_starts),
                ),
            ),
            Step(
                name="leap_closed",
                tool="train.leap_search",
                args=search(
                    10 * (n + 3), "--start", Output("leap_round"), *random_starts, *wide,
                    "--generations", "10", "--init-std", "0.15", "--score-success", "--searched", *closed,
                ),
            ),
            Step(
                name="leap_floors",
                tool="train.leap_search",
                args=search(
                    10 * (n + 4), "--start", Output("leap_closed"), *floors, *wide, "--generations", "10",
                    "--init-std", "0.05", "--score-success", "--speed-feedback",
                ),
                repeat=Repeat(
                    rate="success_rate", goal=ROUND_GOAL, most=MOST_FLOOR_ROUNDS,
                    check=check("leap_floors", 10 * (n + 4), floors),
                ),
            ),
        ]  # fmt: skip
        return steps

    def _stage_steps(
        self,
        seed: int,
        program: str | Output,
        baseline: bool,
        learner: Learner,
        friction: tuple[float, float] | None,
    ) -> list[Step]:
        floors = () if friction is None else ("--randomization.friction", *(f"{f:g}" for f in friction))
        common = (
            "--run-dir", "{run_dir}", "--leap-program", program, "--course", self.course,
            "--gap-size", f"{self.gap_size:g}", *learner.envs, "--population", "4",
            "--eval-envs-per-member", "16", "--mentor-ranges.m1", "0.3", "0.7",
            "--mentor-ranges.m2", "0.25", "0.35", "--mentor-ranges.m3", "0.1", "0.3",
            "--mentor-ranges.m4", "0.0", "0.1", "--mentor-ranges.m5", "0.1", "0.15",
            "--search.ranking", "cleared", *learner.options, *floors, "--seed", str(seed),
        )  # fmt: skip
        stages = [
            (s, iterations, learner.first if s == "1" else ())
            for s, iterations in zip("123", learner.iterations, strict=True)
        ]
        if baseline:  # at the stages' env steps: the same envs per iteration, as many iterations
            stages.append(("baseline", sum(learner.iterations), learner.first))
        return [
            Step(
                name=f"stage_{s}",
                tool="train.stage",
                args=(*common, "--stage", s, "--iterations", str(iterations), *extra),
                result="summary.json",
                state="last.pt",
            )
            for s, iterations, extra in stages
        ]

    def _evaluation_steps(self, baseline: bool) -> list[Step]:
        policies = [("eval", (), "3")]  # (step, its options, the protocol and its file's stage)
        if baseline:
            policies.append(("eval_baseline", (), "baseline"))
        policies.append(("eval_program", ("--program-alone",), "3"))
        floors = {"": (), **{f"_friction_{f:.1f}": ("--friction", f"{f:.1f}") for f in EVALUATION_FRICTIONS}}
        noise = {"": (), f"_noise_{EVALUATION_NOISE:g}": ("--action-noise", f"{EVALUATION_NOISE:g}")}
        conditions = {f + n: (*fo, *no) for n, no in noise.items() for f, fo in floors.items()}
        return [
            *(
                Step(
                    name=name + suffix,
                    tool="train.eval",
                    args=(
                        "--checkpoint", "{run_dir}", "--stage", stage, *extra, "--gap-size",
                        f"{self.gap_size:g}", "--episodes", "100", *options, "--json",
                        f"{{out}}/eval_stage_{stage}.json",
                    ),
                    result=f"eval_stage_{stage}.json",
                    state=None,
                )
                for name, extra, stage in policies
                for suffix, options in conditions.items()
            ),
            Step(
                name="analysis",
                tool="train.analyze",
                args=("--checkpoint", "{run_dir}", "--stage", "3", "--out-dir", "{out}"),
                result="summary.json",
                state=None,
            ),
        ]  # fmt: skip


def _gait_step(seed: int) -> Step:
    return Step(
        name="gait",
        tool="train.gait_search",
        args=("--out", "{out}", "--seed", str(seed)),
    )


TASKS: dict[str, JumpTask] = {}
"""The registered tasks by name."""


def register(task: JumpTask) -> JumpTask:
    """Register ``task`` under its name (a name registered twice is an error)."""
    if task.name in TASKS:
        raise ValueError(f"a jump task named {task.name!r} is registered already")
    TASKS[task.name] = task
    return task


register(  # the programs of results/paper's and results/paper_hurdle's stages
    JumpTask(
        name="gap", course="gap", gap_size=0.9, run_up_gaps=(0.7, 0.9),
        shipped_program=RESULTS / "score_success" / "search_0.9_success" / "best.json",
    )
)  # fmt: skip
register(
    JumpTask(
        name="hurdle", course="hurdle", gap_size=0.45, run_up_gaps=(0.45,), landing_reset=True, fall_cost=0.1,
        shipped_program=RESULTS / "hurdle_jump" / "search_closed_more2" / "best.json",
    )
)  # fmt: skip
