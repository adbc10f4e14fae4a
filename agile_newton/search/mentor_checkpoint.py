"""The mentor's checkpoint in the leap search (``train.leap_search --mentor-checkpoint``).

The paper's mentor places a checkpoint near the gap: the target ``C_x = g_x + g_s M1 + M2``,
``C_z = h + g_s M3 + M4`` (``h`` the walking height) of radius ``M5``
(:meth:`agile_newton.env.MentorEnv.mentor_target`, :func:`mentor_targets`), whose bonus an episode
collects once, when its trunk comes within ``M5`` of the target. Here that bonus is added to a leap
search's score: a start whose trunk passed within ``M5`` of its target (after any step of its
first episode but the one that ends it: :class:`CheckpointTally`, which
:meth:`~agile_newton.search.leap_runner.LeapRunner.run` keeps where it is given mentors) scores
``bonus`` more (:func:`shaped_score`), once however long it stays there or however often it comes
back.

The mentors are searched as stage 1 searches them (PBT, :mod:`agile_newton.pbt`):
:class:`MentorGroups` splits the population into ``groups`` groups of equal size, each with its own
mentor, drawn from ``ranges`` (stage 1's, :data:`~agile_newton.task.LEAP_MENTOR_RANGES`), and its
own cross-entropy search, told the shaped score. Every ``interval`` generations the groups are
ranked on the unshaped score (by default the cleared rate first, then the score): a group's
figures are the means, over the generations since the last ranking, of the unshaped fitness and
the cleared rate of its best programs by the unshaped fitness (as many as its elite). The worst
group then takes the best group's search state (its distribution and its archive, not its random
stream) and a perturbed copy of its mentor (:func:`agile_newton.pbt.exploits`: each parameter moved
by a normal step of ``noise`` times its range, clipped to it). Each group carries its own best
program (by the shaped score) into its next generation; the search's own archive, from which the
generation's reported best and the final candidates come, holds the unshaped fitness alone, so the
result is comparable with a search without the mentor, and a generation runs as many programs x
starts either way.

Its whole state is plain data (:meth:`MentorGroups.state_dict`), from which
:func:`~agile_newton.search.algorithm.algorithm_from_state` rebuilds it, so a search saved after a
generation and resumed goes on as it would have.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Literal

import numpy as np
import torch

from agile_newton.pbt import exploits, rank_members
from agile_newton.search.algorithm import (
    ProgramArchive,
    SearchAlgorithm,
    _plain,
    algorithm_from_state,
    generator_from_state,
    generator_state,
)
from agile_newton.task import LEAP_MENTOR_RANGES, WALKING_HEIGHT, MentorRanges

__all__ = [
    "CheckpointTally",
    "check_options",
    "MentorCheckpointConfig",
    "MentorGroups",
    "generation_columns",
    "generation_line",
    "mentor_groups",
    "mentor_targets",
    "result_fields",
    "run_generation",
    "shaped_score",
]


@dataclasses.dataclass(frozen=True, kw_only=True)
class MentorCheckpointConfig:
    """The mentor groups of ``train.leap_search --mentor-checkpoint`` (``--mentor.*``)."""

    groups: int = 4
    """Mentor groups the population is split into (a divisor of ``--population``), each with its
    own mentor and its own search."""
    bonus: float = 1.0
    """Score added to a start whose trunk passed within M5 of its mentor's target, once an episode
    [m of the score]; the default is the clear bonus's (``--clear-bonus``)."""
    interval: int = 3
    """Generations between two rankings of the groups, after each of which the worst takes the
    best's search state and a perturbed copy of its mentor."""
    noise: float = 0.1
    """Std of each mentor parameter's step when a group takes another's mentor, as a fraction of its
    range (stage 1's ``--search.mentor-noise``)."""
    ranking: Literal["cleared", "score"] = "cleared"
    """What the groups are ranked on, unshaped: ``cleared``, the cleared rate first and the score
    second (``train.stage --search.ranking cleared``), or ``score``."""
    ranges: MentorRanges = LEAP_MENTOR_RANGES
    """Ranges the mentors are drawn from and kept in (stage 1's: the target out over the gap)."""

    def check(self, *, population: int, algorithm: str) -> None:
        """Raise :class:`ValueError` for settings that cannot work in a search of ``population`` programs."""
        if self.groups < 1 or population % self.groups:
            raise ValueError(
                f"--mentor.groups ({self.groups}) must be a positive divisor of --population ({population})"
            )
        if self.interval < 1:
            raise ValueError(f"--mentor.interval must be >= 1, got {self.interval}")
        for name in ("bonus", "noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"--mentor.{name} must be finite and non-negative, got {value}")
        for name in ("m1", "m2", "m3", "m4", "m5"):
            lo, hi = getattr(self.ranges, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"--mentor.ranges.{name} must be finite, low <= high, got {lo} {hi}")
        if not self.ranges.m5[0] > 0.0:
            raise ValueError(f"--mentor.ranges.m5 (the radius) must be positive, got {self.ranges.m5}")
        if algorithm != "cem":  # CMA-ES's draws follow its seed: a copied state would draw the same
            raise ValueError(f"--mentor-checkpoint needs --algorithm cem, got {algorithm!r}")


def mentor_targets(mentors: torch.Tensor, gap_start: torch.Tensor, gap_size: torch.Tensor) -> torch.Tensor:
    """Each env's mentor target ``(E, 3)`` [m], as :meth:`~agile_newton.env.MentorEnv.mentor_target` has it.

    Args:
        mentors: ``(E, 5)``, ``M1..M5``.
        gap_start: ``(E,)`` [m].
        gap_size: ``(E,)`` [m].
    """
    cx = gap_start + gap_size * mentors[:, 0] + mentors[:, 1]
    cz = WALKING_HEIGHT + gap_size * mentors[:, 2] + mentors[:, 3]
    return torch.stack((cx, torch.zeros_like(cx), cz), dim=1)


class CheckpointTally:
    """Whether each env's trunk has come within its mentor's radius ``M5`` of its target.

    Args:
        mentors: ``(E, 5)``.
        gap_start: Each env's gap start ``(E,)`` [m].
        gap_size: Each env's gap size ``(E,)`` [m].
    """

    def __init__(self, mentors: torch.Tensor, gap_start: torch.Tensor, gap_size: torch.Tensor):
        self.target = mentor_targets(mentors, gap_start, gap_size)
        self.radius = mentors[:, 4]
        self.reached = torch.zeros(len(mentors), dtype=torch.bool, device=mentors.device)
        """``(E,)`` bool: reached in a step counted so far."""

    def update(self, position: torch.Tensor, counted: torch.Tensor) -> None:
        """Count one step: the trunk ``position`` ``(E, 3)`` [m] of the ``counted`` envs ``(E,)`` bool."""
        near = torch.linalg.vector_norm(position - self.target, dim=1) <= self.radius  # NaN: not near
        self.reached |= counted & near


def shaped_score(score: np.ndarray, reached: np.ndarray, bonus: float) -> np.ndarray:
    """The score with the checkpoint's ``bonus`` where the checkpoint was ``reached`` (once a start)."""
    return np.asarray(score, dtype=np.float64) + bonus * np.asarray(reached, dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class _Figures:
    """A group's figures in a generation: its mentor, its best programs' unshaped fitness and cleared rate."""

    mentor: np.ndarray
    score: float
    cleared: float
    checkpoint: float
    shaped: float


class MentorGroups:
    """The population as mentor groups, each with its own mentor and search, under PBT on the unshaped score.

    It offers what the leap search reads of a :class:`~agile_newton.search.algorithm.SearchAlgorithm`
    (:meth:`ask`, :attr:`archive`, :attr:`rng`, :attr:`rngs`, :attr:`generation`, :attr:`rows`,
    :attr:`std`, :attr:`searched`, :attr:`elite_count`, :meth:`state_dict`); it learns from a whole
    run's result (:meth:`tell_run`) instead of a fitness. :func:`mentor_groups` makes one.

    Args:
        groups: The groups' searches, each of the same population and numbers.
        mentors: The groups' mentors, ``(G, 5)``.
        config: The settings.
        elite_count: How many of a generation's best (by the unshaped fitness) the search's archive
            records, beside each group's carried program.
        seed: The search's seed (with the generation, seeds the mentors' steps).
        rng: The search's generator of its starts.
        rngs: Its other generators (the layouts').
    """

    name = "mentor_groups"

    def __init__(
        self,
        groups: list[SearchAlgorithm],
        mentors,
        config: MentorCheckpointConfig,
        *,
        elite_count: int,
        seed: int,
        rng: np.random.Generator,
        rngs: Mapping[str, np.random.Generator] | None = None,
    ):
        sizes = {(g.population, g.dim) for g in groups}
        if not groups or len(sizes) != 1:
            raise ValueError("mentor groups need at least one search, all of one population and size")
        self.groups = list(groups)
        self.mentors = np.array(mentors, dtype=np.float32).reshape(len(groups), 5)
        self.config = config
        self.elite_count = int(elite_count)
        self.seed = int(seed)
        self.rng = rng
        self.rngs = dict(rngs or {})
        self.archive = ProgramArchive()
        """Programs by their mean unshaped fitness: the carried best and the final candidates."""
        self.generation = 0
        self.rows: list[dict] = []
        self.rankings: list[dict] = []
        """Every ranking of the groups: generation, order (worst first), figures, exploits."""
        self._sums = np.zeros((2, len(groups)))  # unshaped score and cleared rate since the last ranking
        self._count = 0
        self._last: tuple[list[_Figures], dict | None] = ([], None)

    @property
    def group_size(self) -> int:
        """Programs per group."""
        return self.groups[0].population

    @property
    def population(self) -> int:
        """Programs per generation."""
        return self.group_size * len(self.groups)

    @property
    def dim(self) -> int:
        """Numbers per program."""
        return self.groups[0].dim

    @property
    def searched(self) -> np.ndarray:
        """Which numbers the searches vary, ``(dim,)`` bool."""
        return self.groups[0].searched

    @property
    def std(self) -> np.ndarray:
        """The groups' mean std of each number, ``(dim,)``."""
        return np.mean([g.std for g in self.groups], axis=0)

    def ask(self) -> np.ndarray:
        """The next generation ``(population, dim)``: each group's programs in turn, its carried one first."""
        return np.concatenate([g.ask() for g in self.groups])

    def program_mentors(self) -> np.ndarray:
        """Each program's mentor, its group's, ``(population, 5)``."""
        return np.repeat(self.mentors, self.group_size, axis=0)

    def tell_run(self, programs: np.ndarray, result: Mapping[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        """Learn from the generation :meth:`ask` gave and its run (``score``, ``cleared``, ``checkpoint``).

        Each group's search is told its programs' shaped fitness; the search's archive records the
        groups' carried programs and the generation's ``elite_count`` best by the unshaped fitness;
        every ``interval`` generations the groups are ranked and the worst takes the best's state.

        Returns:
            The unshaped fitness ``(population,)`` (the mean score over the starts) and the
            generation's indices by it, best first.
        """
        programs = np.asarray(programs)
        score, cleared = np.asarray(result["score"]), np.asarray(result["cleared"])
        reached = np.asarray(result["checkpoint"])
        fitness = score.mean(1)
        shaped = shaped_score(score, reached, self.config.bonus).mean(1)
        size, figures = self.group_size, []
        for g, group in enumerate(self.groups):
            part = slice(g * size, (g + 1) * size)
            group.tell(programs[part], shaped[part])
            best = np.argsort(-fitness[part], kind="stable")[: group.elite_count]
            figures.append(
                _Figures(
                    mentor=self.mentors[g].copy(),
                    score=float(fitness[part][best].mean()),
                    cleared=float(cleared[part][best].mean()),
                    checkpoint=float(reached[part].mean()),
                    shaped=float(shaped[part].max()),
                )
            )
        order = np.argsort(-fitness)
        for i in sorted({*range(0, self.population, size), *order[: self.elite_count].tolist()}):
            self.archive.add(fitness[i], programs[i])
        self._sums += [[f.score for f in figures], [f.cleared for f in figures]]
        self._count += 1
        self.generation += 1
        ranking = None
        if len(self.groups) > 1 and self.generation % self.config.interval == 0:
            ranking = self._rank()
        self._last = (figures, ranking)
        return fitness, order

    def _rank(self) -> dict:
        """Rank the groups on their figures since the last ranking; the worst takes the best's state."""
        score, cleared = self._sums / self._count
        ranking = "return" if self.config.ranking == "score" else "cleared"
        planned = exploits(
            score,
            self.mentors,
            count=1,
            cleared=cleared,
            ranking=ranking,
            noise=self.config.noise,
            ranges=self.config.ranges,
            seed=self.seed,
            iteration=self.generation,
        )
        entry = {
            "generation": self.generation,
            "order": rank_members(score, cleared, ranking=ranking).tolist(),
            "score": score.tolist(),
            "cleared": cleared.tolist(),
            "exploits": [
                {"target": e.target, "source": e.source, "mentor": e.mentor.tolist()} for e in planned
            ],
        }
        for e in planned:
            state = self.groups[e.source].state_dict()
            state["rng"] = generator_state(self.groups[e.target].rng)  # its own draws go on
            self.groups[e.target] = algorithm_from_state(state)
            self.mentors[e.target] = e.mentor
        self.rankings.append(entry)
        self._sums[:] = 0.0
        self._count = 0
        return entry

    def columns(self) -> dict:
        """The last generation's columns of ``generations.csv``: the groups' mentors, figures and ranking."""
        figures, ranking = self._last
        row = {}
        for g, f in enumerate(figures):
            row.update({f"group{g}_m{k + 1}": float(v) for k, v in enumerate(f.mentor)})
            row.update({f"group{g}_{key}": getattr(f, key) for key in ("score", "cleared", "checkpoint")})
        row["ranking"] = "" if ranking is None else " ".join(map(str, ranking["order"]))
        taken = [] if ranking is None else ranking["exploits"]
        row["exploit"] = " ".join(f"{e['target']}<{e['source']}" for e in taken)
        return row

    def line(self) -> str:
        """The last generation's groups in words, for the printed line."""
        figures, ranking = self._last
        parts = [
            f"g{g} [{' '.join(f'{v:.2f}' for v in f.mentor)}] {f.score:5.2f} cleared {f.cleared:.0%} "
            f"checkpoint {f.checkpoint:.0%}"
            for g, f in enumerate(figures)
        ]
        text = "\n  mentors " + " | ".join(parts)
        if ranking is not None:
            order = " < ".join(f"g{i}" for i in ranking["order"])
            taken = ", ".join(f"g{e['target']} takes g{e['source']}'s" for e in ranking["exploits"])
            text += f"\n  ranked {order}: {taken}"
        return text

    def report(self) -> dict:
        """The groups for ``best.json``: the settings, the mentors now and every ranking."""
        return {
            **_plain(dataclasses.asdict(self.config)),
            "mentors": self.mentors.tolist(),
            "rankings": _plain(self.rankings),
        }

    def state_dict(self) -> dict:
        """The whole state as plain data (JSON as it is)."""
        return {
            "algorithm": self.name,
            "config": _plain(dataclasses.asdict(self.config)),
            "groups": [g.state_dict() for g in self.groups],
            "mentors": self.mentors.tolist(),
            "elite_count": self.elite_count,
            "seed": self.seed,
            "rng": generator_state(self.rng),
            "rngs": {key: generator_state(rng) for key, rng in self.rngs.items()},
            "archive": self.archive.state_dict(),
            "generation": self.generation,
            "rows": _plain(self.rows),
            "rankings": _plain(self.rankings),
            "sums": self._sums.tolist(),
            "count": self._count,
        }

    @classmethod
    def from_state_dict(cls, state: Mapping) -> MentorGroups:
        """The mentor groups as :meth:`state_dict` left them.

        Raises:
            ValueError: ``state`` is not a state of mentor groups.
        """
        if state.get("algorithm") != cls.name:
            raise ValueError(f"a state of {state.get('algorithm')!r}, not of {cls.name!r}")
        data = dict(state["config"])
        ranges = MentorRanges(**{key: tuple(v) for key, v in data.pop("ranges").items()})
        out = cls(
            [algorithm_from_state(s) for s in state["groups"]],
            state["mentors"],
            MentorCheckpointConfig(**data, ranges=ranges),
            elite_count=int(state["elite_count"]),
            seed=int(state["seed"]),
            rng=generator_from_state(state["rng"]),
            rngs={key: generator_from_state(s) for key, s in state["rngs"].items()},
        )
        out.archive = ProgramArchive.from_state_dict(state["archive"])
        out.generation = int(state["generation"])
        out.rows = [dict(row) for row in state["rows"]]
        out.rankings = [dict(entry) for entry in state["rankings"]]
        out._sums = np.asarray(state["sums"], dtype=np.float64).reshape(2, len(out.groups))
        out._count = int(state["count"])
        return out


def mentor_groups(
    base: SearchAlgorithm, config: MentorCheckpointConfig, elite_fraction: float, seed: int
) -> MentorGroups:
    """``base`` (a new search, not yet run) split into ``config.groups`` mentor groups.

    Every group's search starts as ``base`` does (its centre, std, searched numbers and first
    program) with ``population / groups`` programs, ``max(1, round(elite_fraction * size))`` of them
    its elite, and a generator of its own (from ``seed`` and its index); the mentors are drawn from
    ``config.ranges`` (from ``seed``). The search keeps ``base``'s generators (the starts', the
    layouts') and its elite count.
    """
    size = base.population // config.groups
    state = base.state_dict()
    groups = []
    for g in range(config.groups):
        own = {"population": size, "elite_count": max(1, round(elite_fraction * size))}
        own["rng"] = generator_state(np.random.default_rng([seed, 3, g]))
        groups.append(algorithm_from_state({**state, **own, "rngs": {}}))
    mentors = config.ranges.sample(config.groups, np.random.default_rng([seed, 2]))
    return MentorGroups(
        groups, mentors, config, elite_count=base.elite_count, seed=seed, rng=base.rng, rngs=base.rngs
    )


def check_options(args) -> None:
    """Raise :class:`ValueError` for ``--mentor.*`` settings that cannot work with ``--mentor-checkpoint``.

    ``args`` is ``train.leap_search.Args`` (:meth:`MentorCheckpointConfig.check`); nothing is
    checked without ``--mentor-checkpoint``.
    """
    if args.mentor_checkpoint:
        args.mentor.check(population=args.population, algorithm=args.algorithm)


def run_generation(algorithm, runner, layout: np.ndarray, rng: np.random.Generator, *, seed: int):
    """Ask ``algorithm`` for a generation, run it on ``runner`` over ``layout`` and tell it the result.

    A :class:`~agile_newton.search.algorithm.SearchAlgorithm` is told the mean score over the
    starts, as a search without the mentor tells it; :class:`MentorGroups` run with their mentors
    and learn from the whole result (:meth:`MentorGroups.tell_run`).

    Returns:
        ``(result, fitness, order)``: the run's result
        (:meth:`~agile_newton.search.leap_runner.LeapRunner.run`), the unshaped fitness (the mean
        score over the starts) and the indices by it, best first.
    """
    programs = algorithm.ask()
    if isinstance(algorithm, MentorGroups):
        result = runner.run(programs, layout, rng, seed=seed, mentors=algorithm.program_mentors())
        return (result, *algorithm.tell_run(programs, result))
    result = runner.run(programs, layout, rng, seed=seed)
    fitness = result["score"].mean(1)
    return result, fitness, algorithm.tell(programs, fitness)


def generation_columns(algorithm) -> dict:
    """The mentor groups' columns of the last generation's row (none for another algorithm)."""
    return algorithm.columns() if isinstance(algorithm, MentorGroups) else {}


def generation_line(algorithm) -> str:
    """The mentor groups' lines of the last generation (empty for another algorithm)."""
    return algorithm.line() if isinstance(algorithm, MentorGroups) else ""


def result_fields(algorithm) -> dict:
    """The mentor groups' ``"mentors"`` entry of ``best.json`` (none for another algorithm)."""
    return {"mentors": algorithm.report()} if isinstance(algorithm, MentorGroups) else {}
