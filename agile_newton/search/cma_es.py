"""CMA-ES over programs in [-1, 1] (``--algorithm cma``), through the ``cma`` library.

The same interface as the cross-entropy method
(:class:`~agile_newton.search.algorithm.SearchAlgorithm`): a generation's first program is the
carried one, the other ``population - 1`` are the CMA-ES's own samples
(:meth:`cma.CMAEvolutionStrategy.ask`), and only those are told back to it with their fitness
(negated: ``cma`` minimises). The strategy runs over the searched numbers alone, the others kept
at the centre's values, with ``cma``'s bound handling on [-1, 1], the initial std of each number
as its coordinate scale (``CMA_stds``), ``min_std`` as its floor (``minstd``) and ``elite_count``
as the number of recombined samples (``CMA_mu``). Its normal draws come from a numpy generator of
its own, seeded from the algorithm's, never from numpy's global one.

Its state is saved as plain data without a pickle: the options and, per generation, the fitness
told. :meth:`CMAES.from_state_dict` builds the strategy anew and tells it the same fitness again
(no episode is run), which gives back the same strategy bit for bit; it checks that the replay
ends on the saved mean and step size (another ``cma`` version might not).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from agile_newton.search.algorithm import SearchAlgorithm

__all__ = ["CMAES"]


class _Normal:
    """Standard normal draws of shape ``(*shape)`` from one generator, as ``cma``'s ``randn`` option."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


class CMAES(SearchAlgorithm):
    """CMA-ES; the arguments are :class:`~agile_newton.search.algorithm.SearchAlgorithm`'s.

    Args:
        normal_seed: Seed of the strategy's own normal draws; by default one drawn from ``rng``
            when the algorithm is made.

    Raises:
        ValueError: A population under 3 (the strategy's own samples need at least 2), or no
            number searched.
    """

    name = "cma"

    def __init__(self, centre, std, *, normal_seed: int | None = None, **kwargs):
        super().__init__(centre, std, **kwargs)
        if self.population < 3:
            raise ValueError(f"--algorithm cma needs a population of at least 3, got {self.population}")
        self._index = np.flatnonzero(self.searched)
        if not len(self._index):
            raise ValueError("--algorithm cma needs at least one searched number")
        if normal_seed is None:
            normal_seed = int(self.rng.integers(2**63))
        self.normal_seed = int(normal_seed)
        self._told: list[list[float]] = []
        self._es = self._strategy()
        self._asked: list | None = None

    def _options(self) -> dict:
        return {"normal_seed": self.normal_seed}

    def _strategy(self):
        import cma

        scale = self.initial_std[self._index]
        if not (scale > 0.0).all():
            raise ValueError("--algorithm cma needs a positive initial std of every searched number")
        x0 = np.clip(self.centre[self._index], -1.0, 1.0)
        opts = {
            "popsize": self.population - 1,
            "CMA_mu": min(self.elite_count, self.population - 1),
            "CMA_stds": scale.tolist(),
            "minstd": self.min_std,
            "bounds": [-1.0, 1.0],
            "randn": _Normal(np.random.default_rng(self.normal_seed)),
            "seed": math.nan,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "maxiter": math.inf,
            "tolfun": 0.0,
            "tolfunhist": 0.0,
            "tolx": 0.0,
            "tolstagnation": math.inf,
            "tolflatfitness": math.inf,
            "tolconditioncov": math.inf,
        }
        return cma.CMAEvolutionStrategy(x0.tolist(), 1.0, opts)

    @property
    def std(self) -> np.ndarray:
        """The strategy's std of each number now (its step size times the coordinate's), ``(dim,)``."""
        out = np.zeros(self.dim)
        out[self._index] = np.asarray(self._es.stds, dtype=np.float64)
        return out

    @property
    def mean(self) -> np.ndarray:
        """The strategy's mean, the numbers not searched at the centre's values, ``(dim,)``."""
        out = self.centre.copy()
        out[self._index] = self._es.mean
        return np.clip(out, -1.0, 1.0)

    def _draw(self) -> np.ndarray:
        self._asked = self._es.ask()
        programs = np.repeat(self.centre[None], self.population, axis=0)
        programs[0] = self.mean
        programs[1:, self._index] = np.asarray(self._asked)
        return np.clip(programs, -1.0, 1.0)

    def _learn(self, programs: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> np.ndarray:
        if self._asked is None:
            raise ValueError("tell without ask")
        told = np.nan_to_num(fitness[1:], nan=-np.inf)
        self._tell(told)
        own = order[order != 0]  # the strategy's samples, best first
        return own[: self.elite_count]

    def _tell(self, told: np.ndarray) -> None:
        costs = np.nan_to_num(-told, nan=1e300, posinf=1e300, neginf=-1e300)  # cma takes finite costs
        self._es.tell(self._asked, costs.tolist())
        self._asked = None
        self._told.append([float(f) for f in told])

    def _own_state(self) -> dict:
        import cma

        return {
            "told": self._told,
            "mean": [float(v) for v in self._es.mean],
            "sigma": float(self._es.sigma),
            "cma_version": cma.__version__,
        }

    def _load_own_state(self, state: Mapping) -> None:
        self._told = []
        for told in state["told"]:
            self._asked = self._es.ask()
            self._tell(np.asarray(told, dtype=np.float64))
        mean = [float(v) for v in self._es.mean]
        if mean != list(state["mean"]) or float(self._es.sigma) != float(state["sigma"]):
            import cma

            raise ValueError(
                f"the saved CMA-ES does not replay to its saved mean and step size on cma "
                f"{cma.__version__} (it was saved by cma {state.get('cma_version')})"
            )
