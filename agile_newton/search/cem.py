"""The cross-entropy method over programs in [-1, 1] (``--algorithm cem``, the searches' default).

Each generation draws its programs from a normal distribution, independent per number, clipped to
[-1, 1]; the next one's mean and std are those of the ``elite_count`` best (the std floored at
``min_std``; the numbers that are not searched keep a std of 0). The first program is the carried
one (:class:`~agile_newton.search.algorithm.SearchAlgorithm`). The gait search and the leap search
run this one implementation.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from agile_newton.search.algorithm import SearchAlgorithm

__all__ = ["CrossEntropy"]


class CrossEntropy(SearchAlgorithm):
    """The cross-entropy method; its arguments are :class:`~agile_newton.search.algorithm.SearchAlgorithm`'s.

    Its state beyond the shared one: the distribution's mean and std now.
    """

    name = "cem"

    def __init__(self, centre, std, **kwargs):
        super().__init__(centre, std, **kwargs)
        self.mean = self.centre.copy()
        self._std = self.initial_std.copy()

    @property
    def std(self) -> np.ndarray:
        """The distribution's std of each number, ``(dim,)``."""
        return self._std

    def _draw(self) -> np.ndarray:
        noise = self.rng.standard_normal((self.population, self.dim))
        return np.clip(self.mean + self._std * noise, -1.0, 1.0)

    def _learn(self, programs: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> np.ndarray:
        chosen = order[: self.elite_count]
        elite = programs[chosen]
        self.mean = elite.mean(0)
        self._std = np.where(self.searched, np.maximum(elite.std(0), self.min_std), 0.0)
        return chosen

    def _own_state(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self._std.tolist()}

    def _load_own_state(self, state: Mapping) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64)
        self._std = np.asarray(state["std"], dtype=np.float64)
        if self.mean.shape != (self.dim,) or self._std.shape != (self.dim,):
            raise ValueError(f"the CEM state's mean and std do not have {self.dim} numbers")
