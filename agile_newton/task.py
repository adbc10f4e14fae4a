"""Task configurations of the training stages, the mentor, the reward and the curricula.

A curriculum value is linear in the training progress ``p`` in [0, 1]: ``start + p (end -
start)``. Gap start and size are drawn per env at every reset, uniformly between a fixed
lower bound and a curriculum upper bound (``U(low, high(p))``), as in the paper's
``curriculum(lower, upper)``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from agile_newton.course import COURSE_LENGTH, GAP_SIZE, HURDLE_THICKNESS, MIN_GAP_START

Stage = Literal["1", "2", "3", "baseline"]
CourseName = Literal["gap", "hurdle"]
"""Name of a course (its scene ``scenes/<name>.usda``)."""
GapCurriculum = Literal["linear", "levels"]
"""How gap sizes are drawn: the paper's linear schedule, or levels that follow success."""

WALKING_HEIGHT = 0.3
"""The paper's default walking height h in C_z = h + g_s M3 + M4 [m]."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Schedule:
    """A value that moves linearly from ``start`` to ``end`` over the training progress."""

    start: float
    """Value at progress 0."""
    end: float
    """Value at progress 1."""

    def at(self, progress: float) -> float:
        """Value at ``progress`` (clamped to [0, 1])."""
        p = min(max(float(progress), 0.0), 1.0)
        return self.start + p * (self.end - self.start)


def fixed(value: float) -> Schedule:
    """A schedule that stays at ``value``."""
    return Schedule(start=value, end=value)


@dataclasses.dataclass(frozen=True, kw_only=True)
class UniformCurriculum:
    """``U(low, high(p))`` with a fixed lower bound and a scheduled upper bound."""

    low: float
    """Lower bound of the uniform draw."""
    high: Schedule
    """Upper bound of the uniform draw over the training progress."""

    def bounds(self, progress: float) -> tuple[float, float]:
        """``(low, high)`` at ``progress``."""
        return self.low, max(self.low, self.high.at(progress))


@dataclasses.dataclass(frozen=True, kw_only=True)
class GapLevels:
    """A gap size or start per env that follows the env's own success (legged_gym's terrain curriculum).

    Level ``k`` is a value of ``low + k * step`` metres, up to ``high``: the env's gap size, or
    with ``quantity = "start"`` its gap start g_x (the gap size then follows the task's
    ``gap_size`` curriculum). After every episode the
    env moves up a level when it cleared the gap, and down (not below 0) when it fell into the
    gap or, with ``demote = "short"``, never reached its near edge; otherwise (a fall after the
    gap, or the time ran out past it) it stays. An env that clears the top level is sent to a
    random level, so no level is forgotten. Every env starts at level 0.
    """

    low: float = 0.1
    """Value of level 0 [m]."""
    high: float | None = None
    """Value of the top level [m]; ``None``: the end of the task's curriculum of the quantity (the
    final gap, or the largest final gap start), which is what a :class:`TaskConfig` sets."""
    step: float = 0.05
    """Value between neighbouring levels [m]."""
    demote: Literal["short", "fell_in"] = dataclasses.field(default="short", metadata={"added": True})
    """What moves an env down: ``short``, a fall into the gap or an episode that never reached its
    near edge (legged_gym's rule), or ``fell_in``, a fall into the gap only, so that the levels
    keep climbing while a policy that still falls over on the run-up learns."""
    quantity: Literal["size", "start"] = dataclasses.field(default="size", metadata={"added": True})
    """What the levels set: ``size``, the gap size (a stage-1 curriculum), or ``start``, the gap
    start g_x (a stage-2 curriculum: the gap moves away from the start as the env succeeds)."""

    def __post_init__(self):
        high = self.low if self.high is None else self.high
        if not (0.0 < self.low <= high and self.step > 0.0):
            raise ValueError(f"gap levels need 0 < low <= high and step > 0, got {self}")

    @property
    def count(self) -> int:
        """Number of levels."""
        return int(round((self._top - self.low) / self.step)) + 1

    @property
    def _top(self) -> float:
        if self.high is None:
            raise ValueError("these gap levels have no top yet: a TaskConfig sets it to its curriculum's end")
        return self.high

    def value(self, level):
        """Gap size or start [m] of ``level`` (an int, an array or a tensor of them), capped at ``high``."""
        value = self.low + level * self.step
        return min(value, self._top) if isinstance(value, float) else value.clamp(max=self._top)


@dataclasses.dataclass(frozen=True, kw_only=True)
class MentorRanges:
    """Uniform sampling ranges of the 5 mentor parameters (stage 1 draws one mentor per member).

    ``C_x = g_x + g_s M1 + M2`` and ``C_z = h + g_s M3 + M4`` place the mentor target near the
    gap; ``M5`` is its radius. The ranges put the target between a little before the gap
    and a little beyond it, from the walking height to 0.35 m above it.
    """

    m1: tuple[float, float] = (0.0, 1.0)
    """Mentor target x as a fraction of the gap size [-]."""
    m2: tuple[float, float] = (-0.3, 0.3)
    """Mentor target x offset [m]."""
    m3: tuple[float, float] = (0.0, 0.3)
    """Mentor target height per metre of gap [-]."""
    m4: tuple[float, float] = (-0.05, 0.1)
    """Mentor target height offset [m]."""
    m5: tuple[float, float] = (0.15, 0.4)
    """Mentor target radius [m]."""

    def sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``count`` mentors, shape ``(count, 5)``."""
        ranges = np.array([self.m1, self.m2, self.m3, self.m4, self.m5], dtype=np.float64)
        return rng.uniform(ranges[:, 0], ranges[:, 1], size=(count, 5)).astype(np.float32)


LEAP_MENTOR_RANGES = MentorRanges(
    m1=(0.3, 0.7), m2=(0.25, 0.35), m3=(0.1, 0.3), m4=(0.0, 0.1), m5=(0.1, 0.15)
)
"""Mentor ranges that pay only for a leap: the target lies out over the gap and above the walking
height. While its feet stand on the near ground the trunk centre is at most about at the near
edge (its front hips are 0.18 m ahead of it, the feet reach about 0.2 m ahead of the hips), at a
height of about 0.27 m. Every target of these ranges is at least ``M2 + 0.3 g_s >= 0.25 m``
beyond the near edge and ``0.03 + 0.1 g_s`` above that height, and its radius ``M5`` is at most
0.15 m, so the trunk has to be at least 0.1 m (plus 0.3 of the gap) past the edge to collect it:
the bonus comes only with a leap. The paper's own ranges (:class:`MentorRanges`' defaults) hold
targets the trunk reaches at the near edge (``M1 = 0``, ``M2 < 0``), which a member collects
and then falls in."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class PhysicsRandomization:
    """Contact and mass parameters drawn per env at each of its resets (domain randomisation).

    Each range is ``(low, high)`` of a uniform draw, or ``None`` (the default) to keep the
    simulation's value, today's behaviour. The draws come from a stream of their own per member
    (:class:`~agile_newton.seeding.MemberStreams`, purpose ``"physics"``), so turning one on leaves
    the gap layouts and the dropout as they were drawn. Restitution is not a parameter here: MuJoCo's
    contacts are soft (``solref`` 0.02 s at damping ratio 1, critically damped), so nothing bounces,
    and Newton's ``shape_material_restitution`` does not reach ``SolverMuJoCo``.
    """

    friction: tuple[float, float] | None = None
    """Sliding friction of every shape of the env's world, robot and course alike [-] (a contact sees
    the larger of its two shapes', so this is the friction of every contact; the simulation's
    default is 0.5 on both, :class:`~agile_newton.contact.ContactMaterial`). E.g. ``(0.4, 1.0)``."""
    trunk_mass: tuple[float, float] | None = None
    """Mass added to the trunk [kg] (a payload at its centre of mass; negative takes mass off), its
    inertia scaled with its mass. The trunk weighs 4.71 kg (the robot 12.46). E.g. ``(-0.5, 1.0)``."""

    def __post_init__(self):
        for name in ("friction", "trunk_mass"):
            bounds = getattr(self, name)
            if bounds is None:
                continue
            if len(bounds) != 2 or not all(np.isfinite(bounds)) or bounds[0] > bounds[1]:
                raise ValueError(f"randomization.{name} must be two finite numbers low <= high, got {bounds}")
        if self.friction is not None and self.friction[0] < 0.0:
            raise ValueError(f"randomization.friction must be >= 0, got {self.friction}")

    @property
    def enabled(self) -> bool:
        """Whether any parameter is drawn."""
        return self.friction is not None or self.trunk_mass is not None


DEFAULT_MENTOR = (0.5, 0.0, 0.1, 0.0, 0.3)
"""A mid-range mentor: the target above the middle of the gap, 0.39 m high for 0.9 m."""


CLEAR_MARGIN = 0.5
"""An episode has cleared the gap when its trunk got this far past the far edge [m] and it did
not end in a fall."""
GAP_SIZE_BINS: tuple[float, ...] = (0.3, 0.45, 0.6, 0.75)
"""Lower edges of the gap-size bins of :meth:`agile_newton.env.MentorEnv.episode_statistics` [m]; the last bin
is open above, smaller gaps count in the first."""
LEVEL_QUANTILES: tuple[int, ...] = (10, 50, 90)
"""Percentiles [%] of the envs' gap levels that :meth:`agile_newton.env.MentorEnv.episode_statistics`
reports (``level_gap_p10`` ...): the distribution of the levels curriculum (:class:`GapLevels`)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class TaskConfig:
    """One training or evaluation task: course, curricula, mentor use and episode rules.

    The mentor target is the point the paper calls the checkpoint (C_x, C_z, radius M5); in this
    code *checkpoint* means a saved model file only.
    """

    course: CourseName = "gap"
    """Course scene: ``gap`` or ``hurdle`` (a 0.2 m hurdle in a 0.45 m gap)."""
    gap_start: UniformCurriculum = UniformCurriculum(low=2.0, high=fixed(2.0))
    """Gap start g_x [m]."""
    gap_size: UniformCurriculum = UniformCurriculum(low=0.3, high=Schedule(start=0.3, end=0.9))
    """Gap size g_s [m] of the ``linear`` gap curriculum."""
    gap_curriculum: Literal["linear", "levels"] = dataclasses.field(
        default="linear", metadata={"added": True}
    )
    """How gaps are drawn: ``linear``, the paper's ``gap_size`` and ``gap_start`` draws over the
    training progress, or ``levels``, one :class:`GapLevels` level per env that follows its
    success and sets its gap size (or its gap start, :attr:`GapLevels.quantity`)."""
    gap_levels: GapLevels = dataclasses.field(default=GapLevels(), metadata={"added": True})
    """The levels of the ``levels`` gap curriculum."""
    dropout: Schedule = fixed(0.0)
    """Probability P_d, per env and step, that the mentor observation is replaced by dummies."""
    use_mentor: bool = True
    """Place the mentor target; ``False`` makes the track end the target from the start."""
    mentor_target_bonus: float = 5.0
    """Bonus B_g paid once when the mentor target is reached [reward units]."""
    episode_seconds: float = 4.0
    """Time limit of an episode [s] (truncation)."""
    max_tilt: float = 1.0
    """Fall-over threshold on the trunk tilt from upright [rad]."""
    min_height: float = 0.12
    """Fall-over threshold on the trunk height over the course surface [m] (outside the gap)."""
    fall_height: float = -0.05
    """The trunk below this height [m] (below the course surface) has fallen into the gap."""
    running_start: float = 0.0
    """Fraction of episodes that start near the gap and already moving, a start-state curriculum
    (reference state initialisation without a reference): the trunk ``running_start_distance``
    before the near edge, moving forward at ``running_start_speed``. 0, the paper's rule, starts
    every episode at rest at x = 0."""
    running_start_distance: tuple[float, float] = (0.3, 0.8)
    """Range of the running start's distance to the near edge [m] (uniform)."""
    running_start_speed: tuple[float, float] = (0.8, 1.5)
    """Range of the running start's forward trunk speed [m/s] (uniform)."""
    replay_starts: float = dataclasses.field(default=0.0, metadata={"added": True})
    """Fraction of episodes that start from a state an earlier episode of the same member passed
    through ``replay_start_distance`` before its near edge: the robot with its motor currents, the
    PMTG phase, the previous action, the episode's clock and a leap program's run-up, moved onto
    this episode's gap. Such episodes skip the run-up, so the leap and the landing come more often,
    from the policy's own states. A member's episodes start at rest until it has stored a state.
    0, the paper's rule, starts every episode at rest."""
    replay_start_distance: float = dataclasses.field(default=1.0, metadata={"added": True})
    """Distance to the near edge [m] at which episodes store their state for ``replay_starts``."""
    training_episode_seconds: float | None = None
    """Time limit of training episodes [s]; ``None``, the paper's rule, takes ``episode_seconds``.
    Longer training episodes let a policy that still explores with much action noise reach the
    gap (``python -m benchmarks.noise_reach``); evaluations always use ``episode_seconds``."""
    randomization: PhysicsRandomization = dataclasses.field(
        default=PhysicsRandomization(), metadata={"added": True}
    )
    """Contact and mass parameters drawn per env at each reset (none by default: the simulation's);
    evaluations (:func:`final_task`) keep the simulation's."""

    def __post_init__(self):
        check_task(self)
        if self.gap_curriculum == "levels" and self.gap_levels.high is None:
            levels = dataclasses.replace(self.gap_levels, high=self.curriculum_end)
            object.__setattr__(self, "gap_levels", levels)

    @property
    def curriculum_end(self) -> float:
        """The end of the linear curriculum of the levels' quantity [m] (the default top level).

        The final gap size, or with gap-start levels the largest final gap start.
        """
        return self.final_gap_size if self.gap_levels.quantity == "size" else self.gap_start.high.end

    @property
    def final_gap_size(self) -> float:
        """The gap size at the end of the ``gap_size`` curriculum [m]: the task's final gap."""
        return self.gap_size.high.end

    def curriculum_at(self, progress: float) -> dict[str, float]:
        """The curriculum values at ``progress``: bounds of gap start and size, and dropout."""
        gx = self.gap_start.bounds(progress)
        gs = self.gap_size.bounds(progress)
        return {
            "gap_start_low": gx[0],
            "gap_start_high": gx[1],
            "gap_size_low": gs[0],
            "gap_size_high": gs[1],
            "dropout": self.dropout.at(progress),
        }


def make_task(stage: Stage, course: CourseName = "gap", *, gap_size: float | None = None) -> TaskConfig:
    """The paper's task of a stage (Algorithm 1), or the single-stage baseline.

    * stage 1: g_x = 2 m, g_s ~ U(0.3, 0.3 -> 0.9) (gap) or 0.45 m (hurdle), mentor observed;
    * stage 2: g_s final, g_x ~ U(2, 2 -> 3), mentor observed;
    * stage 3: g_s final, g_x ~ U(2, 3), mentor observation dropped with P_d 0 -> 1;
    * baseline: the stage-3 course without a mentor and without mentor observations.

    Args:
        stage: The stage.
        course: ``"gap"`` or ``"hurdle"``.
        gap_size: The final gap g_s [m] instead of the course's (:data:`~agile_newton.course.GAP_SIZE`):
            stage 1's curriculum ends at it (from ``min(0.3, gap_size)`` on the gap course), the
            others hold it.

    Raises:
        ValueError: The gap does not fit the course (:func:`check_task`).
    """
    final_size = GAP_SIZE[course] if gap_size is None else float(gap_size)
    size_stage1 = (
        UniformCurriculum(low=min(0.3, final_size), high=Schedule(start=min(0.3, final_size), end=final_size))
        if course == "gap"
        else UniformCurriculum(low=final_size, high=fixed(final_size))
    )
    final = UniformCurriculum(low=final_size, high=fixed(final_size))
    random_start = UniformCurriculum(low=2.0, high=fixed(3.0))
    if stage == "1":
        return TaskConfig(
            course=course, gap_start=UniformCurriculum(low=2.0, high=fixed(2.0)), gap_size=size_stage1
        )
    if stage == "2":
        return TaskConfig(
            course=course,
            gap_start=UniformCurriculum(low=2.0, high=Schedule(start=2.0, end=3.0)),
            gap_size=final,
        )
    if stage == "3":
        return TaskConfig(
            course=course, gap_start=random_start, gap_size=final, dropout=Schedule(start=0.0, end=1.0)
        )
    if stage == "baseline":
        return TaskConfig(
            course=course, gap_start=random_start, gap_size=final, dropout=fixed(1.0), use_mentor=False
        )
    raise ValueError(f"stage must be one of 1, 2, 3, baseline; got {stage!r}")


def check_task(task: TaskConfig) -> None:
    """Check that every gap a task can draw fits its course, and its other values are usable.

    Every gap start the task draws is at least :data:`~agile_newton.course.MIN_GAP_START`, every
    gap size (of the linear curriculum and of the levels) is positive, wider than the hurdle on
    the hurdle course, and every gap ends on the course (:data:`~agile_newton.course.COURSE_LENGTH`;
    the flat track of :mod:`train.flat_track` puts its gap at the very end, where the episodes
    end: a gap that ends less than :data:`CLEAR_MARGIN` before the course's end never counts as
    cleared).

    Raises:
        ValueError: The first value that fails, named with its unit.
    """
    def extremes(c: UniformCurriculum, name: str) -> tuple[float, float]:
        values = (c.low, c.high.start, c.high.end)
        if not all(np.isfinite(values)):
            raise ValueError(f"{name} must be finite, got {c}")
        return min(values), max(values)

    starts = [*extremes(task.gap_start, "gap start")]
    sizes = [*extremes(task.gap_size, "gap size")]
    if task.gap_curriculum == "levels":
        levels = task.gap_levels
        by_size = levels.quantity == "size"
        top = task.curriculum_end if levels.high is None else levels.high
        if levels.low > top:
            raise ValueError(f"gap levels start at {levels.low:g} m, above their top {top:g} m")
        if not all(np.isfinite([levels.low, top])):
            raise ValueError(f"gap levels must be finite, got {task.gap_levels}")
        if by_size:
            sizes += [levels.low, top]
        else:
            starts = [min(starts[0], levels.low), max(starts[1], top)]
    if starts[0] < MIN_GAP_START:
        raise ValueError(
            f"gap start {starts[0]:g} m: must be at least {MIN_GAP_START:g} m (the robot starts at x = 0)"
        )
    if min(sizes) <= 0.0:
        raise ValueError(f"gap size {min(sizes):g} m: must be positive")
    if task.course == "hurdle" and min(sizes) <= HURDLE_THICKNESS:
        raise ValueError(
            f"gap size {min(sizes):g} m: the hurdle course needs a gap wider than its "
            f"{HURDLE_THICKNESS:g} m hurdle"
        )
    far = starts[1] + max(sizes)
    if far > COURSE_LENGTH + 1e-9:
        raise ValueError(
            f"a gap from {starts[1]:g} m to {far:g} m does not end on the {COURSE_LENGTH:g} m course"
        )
    if not (0.0 <= task.dropout.start <= 1.0 and 0.0 <= task.dropout.end <= 1.0):
        raise ValueError(f"dropout probabilities must be in [0, 1], got {task.dropout}")
    if not task.episode_seconds > 0.0:
        raise ValueError(f"episode_seconds must be positive, got {task.episode_seconds}")
    if not 0.0 <= task.replay_starts <= 1.0:
        raise ValueError(f"replay_starts must be in [0, 1], got {task.replay_starts}")
    if not (np.isfinite(task.replay_start_distance) and task.replay_start_distance > 0.0):
        raise ValueError(f"replay_start_distance must be positive, got {task.replay_start_distance}")


def final_gap_size(task: TaskConfig) -> float:
    """The gap [m] a task's curriculum ends at: the end of the linear one, or the top size level."""
    by_size = task.gap_curriculum == "levels" and task.gap_levels.quantity == "size"
    return task.gap_levels.high if by_size else task.gap_size.high.end


def final_task(task: TaskConfig) -> TaskConfig:
    """The end state of a task's curriculum, held fixed: the paper's per-stage evaluation task.

    Dropout is 0 or 1 only: a stage evaluated with mentor-target observations keeps them all
    (stages 1, 2), one evaluated without them drops them all (stage 3, baseline). Every episode
    starts at rest at x = 0 (no running or replayed start) and lasts ``episode_seconds``. The gap is the
    curriculum's last: the end of the linear one, or the top of the size levels; the gap starts are
    drawn from the end of the ``gap_start`` curriculum (whatever start levels reached). The physics is
    the simulation's, not drawn (:attr:`TaskConfig.randomization`).
    """
    size = final_gap_size(task)
    return dataclasses.replace(
        task,
        randomization=PhysicsRandomization(),
        running_start=0.0,
        replay_starts=0.0,
        training_episode_seconds=None,
        gap_curriculum="linear",
        gap_start=UniformCurriculum(low=task.gap_start.low, high=fixed(task.gap_start.high.end)),
        gap_size=UniformCurriculum(low=size, high=fixed(size)),
        dropout=fixed(1.0 if task.dropout.end >= 0.5 else 0.0),
    )
