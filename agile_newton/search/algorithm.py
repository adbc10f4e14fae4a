"""What every search algorithm of programs shares: the archive, the ask/tell loop and its saved state.

A search asks its algorithm for a generation of programs (:meth:`SearchAlgorithm.ask`, ``(population,
dim)`` numbers in [-1, 1]), scores them, and tells it their fitness (:meth:`SearchAlgorithm.tell`,
higher is better). The first program of every generation after the first is the best program so
far by its mean fitness over every generation that ran it (:class:`ProgramArchive`), carried over
unchanged and scored again from new starts, so a lucky first score is averaged away.

An algorithm's whole state is plain data (:meth:`SearchAlgorithm.state_dict`: numbers, strings,
lists and dicts, JSON as it is), from which :func:`algorithm_from_state` rebuilds it exactly: a
search saved after a generation and resumed goes on as it would have without the stop. The state
holds the search distribution, which numbers are searched, the archive, the numpy generators (the
algorithm's, which the search may share for its own draws, and any others a search names in
:attr:`SearchAlgorithm.rngs`), the generation index and the rows of the generations so far.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "ALGORITHMS",
    "ProgramArchive",
    "SearchAlgorithm",
    "algorithm_from_state",
    "generator_from_state",
    "make_algorithm",
]


class ProgramArchive:
    """The programs a search has scored, each with its mean fitness over every generation that ran it.

    A search carries its best program so far into the next generation (:meth:`best`), where it runs
    again from new starts; :meth:`add` takes that score into the program's mean, so a lucky first
    score is averaged away instead of being kept.
    """

    def __init__(self):
        self._entries: dict[bytes, list] = {}

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, fitness: float, program: np.ndarray) -> None:
        """Record one generation's ``fitness`` of ``program`` (a program seen before: one more score)."""
        program = np.asarray(program, dtype=np.float64)
        entry = self._entries.setdefault(program.tobytes(), [0.0, 0, program.copy()])
        entry[0] += float(fitness)
        entry[1] += 1

    def ranked(self) -> list[tuple[float, int, np.ndarray]]:
        """``(mean fitness, generations scored, program)`` of every program, best first."""
        entries = [(total / count, count, program) for total, count, program in self._entries.values()]
        return sorted(entries, key=lambda e: -e[0])

    def best(self) -> np.ndarray:
        """The program of the best mean fitness."""
        if not self._entries:
            raise ValueError("the archive holds no program")
        return self.ranked()[0][2].copy()

    def distinct_best(self, count: int) -> np.ndarray:
        """The ``count`` best programs by mean fitness, ``(count, dim)``; the best fills up a shortfall."""
        out = [program for _, _, program in self.ranked()[:count]]
        out += [out[0]] * (count - len(out))
        return np.stack(out)

    def state_dict(self) -> list[dict]:
        """The entries in the order they were added (which breaks ties of the ranking): plain data."""
        return [
            {"total": total, "count": count, "program": program.tolist()}
            for total, count, program in self._entries.values()
        ]

    @classmethod
    def from_state_dict(cls, state: list[dict]) -> ProgramArchive:
        """The archive of :meth:`state_dict`'s ``state``."""
        archive = cls()
        for entry in state:
            program = np.asarray(entry["program"], dtype=np.float64)
            archive._entries[program.tobytes()] = [float(entry["total"]), int(entry["count"]), program]
        return archive


def generator_state(rng: np.random.Generator) -> dict:
    """The state of ``rng``'s bit generator, plain data."""
    return _plain(rng.bit_generator.state)


def generator_from_state(state: Mapping) -> np.random.Generator:
    """A generator in the state :func:`generator_state` gave."""
    name = state["bit_generator"]
    if name not in ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"):
        raise ValueError(f"unknown bit generator {name!r}")
    bit_generator = getattr(np.random, name)()
    bit_generator.state = dict(state)
    return np.random.Generator(bit_generator)


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Mapping):
        return {str(key): _plain(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(value) for value in obj]
    return obj


def _floats(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


class SearchAlgorithm:
    """An ask/tell search over programs in [-1, 1] with the :class:`ProgramArchive` carry-over.

    Subclasses draw the generations (:meth:`_draw`), learn from their fitness (:meth:`_learn`) and
    keep their own state (:meth:`_own_state`, :meth:`_load_own_state`).

    Args:
        centre: Centre of the first generation, ``(dim,)``; the numbers that are not searched keep
            its values.
        std: Initial std of every number, ``(dim,)`` (or one for all); 0 for those not searched.
        population: Programs per generation.
        elite_count: How many of a generation's best the next one is drawn around (CEM), or are
            recombined (CMA-ES); they (and the carried program) are the ones the archive records.
        min_std: Floor of the std of the searched numbers.
        searched: Which numbers the search varies, ``(dim,)`` bool (``None``: all).
        rng: The algorithm's generator. A search may draw its starts from it as well: its state
            is saved with the algorithm's.
        first: The program carried into the first generation as its first (``None``: none, the
            first generation is all drawn).
        rngs: Other generators of the search, saved and restored with the algorithm's.
    """

    name = ""
    """The ``--algorithm`` name."""

    def __init__(
        self,
        centre,
        std,
        *,
        population: int,
        elite_count: int,
        min_std: float,
        searched=None,
        rng: np.random.Generator,
        first=None,
        rngs: Mapping[str, np.random.Generator] | None = None,
    ):
        self.centre = _floats(centre).copy()
        dim = len(self.centre)
        self.searched = np.ones(dim, dtype=bool) if searched is None else np.asarray(searched, dtype=bool)
        if self.searched.shape != (dim,):
            raise ValueError(f"the searched mask has shape {self.searched.shape}, the programs {dim} numbers")
        if population < 1 or not 1 <= elite_count <= population:
            raise ValueError(f"population {population} and elite count {elite_count} do not fit")
        if not (math.isfinite(min_std) and min_std >= 0.0):
            raise ValueError(f"the std floor must be finite and non-negative, got {min_std}")
        self.population = int(population)
        self.elite_count = int(elite_count)
        self.min_std = float(min_std)
        self.initial_std = np.where(self.searched, np.broadcast_to(_floats(std), (dim,)), 0.0)
        self.rng = rng
        self.first = None if first is None else _floats(first).copy()
        self.rngs = dict(rngs or {})
        self.archive = ProgramArchive()
        self.generation = 0
        self.rows: list[dict] = []

    @property
    def dim(self) -> int:
        """Numbers per program."""
        return len(self.centre)

    @property
    def std(self) -> np.ndarray:
        """The search distribution's std of each number now, ``(dim,)`` (0 where not searched)."""
        raise NotImplementedError

    def ask(self) -> np.ndarray:
        """The next generation, ``(population, dim)``: the carried program first (if any), then draws."""
        programs = self._draw()
        if len(self.archive):
            programs[0] = self.archive.best()
        elif self.first is not None:
            programs[0] = self.first
        return programs

    def tell(self, programs: np.ndarray, fitness: np.ndarray) -> np.ndarray:
        """Learn from the generation :meth:`ask` gave and its ``fitness`` ``(population,)``.

        Records the carried program and the elite in the archive and counts the generation.

        Returns:
            The generation's indices, best first.
        """
        programs, fitness = np.asarray(programs), np.asarray(fitness, dtype=np.float64)
        if programs.shape != (self.population, self.dim) or fitness.shape != (self.population,):
            raise ValueError(
                f"tell takes {self.population} programs of {self.dim} numbers and their fitness, got "
                f"{programs.shape} and {fitness.shape}"
            )
        order = np.argsort(-fitness)
        elite = self._learn(programs, fitness, order)
        for i in {0, *elite.tolist()}:  # the carried program is scored again each time
            self.archive.add(fitness[i], programs[i])
        self.generation += 1
        return order

    def _draw(self) -> np.ndarray:
        raise NotImplementedError

    def _learn(self, programs: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> np.ndarray:
        """Update the distribution; the indices of the elite the archive records."""
        raise NotImplementedError

    def _own_state(self) -> dict:
        raise NotImplementedError

    def _load_own_state(self, state: Mapping) -> None:
        raise NotImplementedError

    def _options(self) -> dict:
        """Constructor options beyond the shared ones (plain data)."""
        return {}

    def state_dict(self) -> dict:
        """The algorithm's whole state as plain data (JSON as it is)."""
        return {
            "algorithm": self.name,
            "centre": self.centre.tolist(),
            "std": self.initial_std.tolist(),
            "population": self.population,
            "elite_count": self.elite_count,
            "min_std": self.min_std,
            "searched": self.searched.tolist(),
            "first": None if self.first is None else self.first.tolist(),
            "options": self._options(),
            "rng": generator_state(self.rng),
            "rngs": {key: generator_state(rng) for key, rng in self.rngs.items()},
            "archive": self.archive.state_dict(),
            "generation": self.generation,
            "rows": _plain(self.rows),
            "state": self._own_state(),
        }

    @classmethod
    def from_state_dict(cls, state: Mapping) -> SearchAlgorithm:
        """The algorithm as :meth:`state_dict` left it.

        Raises:
            ValueError: ``state`` is not the state of this algorithm.
        """
        if state.get("algorithm") != cls.name:
            raise ValueError(f"a state of {state.get('algorithm')!r}, not of {cls.name!r}")
        algorithm = cls(
            state["centre"],
            state["std"],
            population=int(state["population"]),
            elite_count=int(state["elite_count"]),
            min_std=float(state["min_std"]),
            searched=state["searched"],
            rng=generator_from_state(state["rng"]),
            first=state["first"],
            rngs={key: generator_from_state(s) for key, s in state["rngs"].items()},
            **state.get("options", {}),
        )
        algorithm.archive = ProgramArchive.from_state_dict(state["archive"])
        algorithm.generation = int(state["generation"])
        algorithm.rows = [dict(row) for row in state["rows"]]
        algorithm._load_own_state(state["state"])
        return algorithm


def _algorithms() -> dict[str, type[SearchAlgorithm]]:
    from agile_newton.search.cem import CrossEntropy
    from agile_newton.search.cma_es import CMAES

    return {CrossEntropy.name: CrossEntropy, CMAES.name: CMAES}


ALGORITHMS = ("cem", "cma")
"""The algorithms' names: ``cem`` (:class:`~agile_newton.search.cem.CrossEntropy`), ``cma``
(:class:`~agile_newton.search.cma_es.CMAES`)."""


def make_algorithm(name: str, centre, std, **kwargs) -> SearchAlgorithm:
    """The algorithm ``name`` (of :data:`ALGORITHMS`) with :class:`SearchAlgorithm`'s arguments.

    Raises:
        ValueError: An unknown name, or arguments the algorithm cannot take.
    """
    classes = _algorithms()
    if name not in classes:
        raise ValueError(f"unknown search algorithm {name!r}; the algorithms are {list(classes)}")
    return classes[name](centre, std, **kwargs)


def algorithm_from_state(state: Mapping) -> SearchAlgorithm:
    """The algorithm a :meth:`SearchAlgorithm.state_dict` describes, as it was.

    A state of :class:`~agile_newton.search.mentor_checkpoint.MentorGroups` gives those groups.

    Raises:
        ValueError: The state is malformed or of an unknown algorithm.
    """
    classes = _algorithms()
    name = state.get("algorithm") if isinstance(state, Mapping) else None
    if name == "mentor_groups":  # the leap search's mentor groups, each group an algorithm of its own
        from agile_newton.search.mentor_checkpoint import MentorGroups

        classes = {name: MentorGroups}
    if name not in classes:
        raise ValueError(f"not the state of a search algorithm (algorithm {name!r})")
    try:
        return classes[name].from_state_dict(state)
    except (KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"a malformed state of the {name} search ({type(exc).__name__}: {exc})") from None
