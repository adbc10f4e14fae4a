"""Mentor search beside the paper's random search: population-based training (PBT).

The paper draws every stage-1 mentor once at random and keeps the best member at the end
(``random``, the default). With ``pbt`` (Jaderberg et al. 2017), every ``interval``
iterations the members are ranked by their mean training return over those iterations; each of
the worst ``fraction`` copies the policy (network and observation statistics, with fresh
optimiser moments) and the mentor of one of the best ``fraction`` and perturbs the mentor: each
parameter moves by a normal step of ``mentor_noise`` times its sampling range, clipped to the
range. The draws come from the run's seed and the iteration, so a run is repeatable and does not
depend on the worker count.

Members are ranked (:func:`rank_members`), for PBT and for the best member a stage keeps, by
``ranking``: ``return``, the paper's rule, or ``cleared``: the rate of clearing the gap first and
the return second, so a mentor that pays its bonus at the near edge and then falls in does not
win on return. The ranking and the step are :mod:`agile_newton.pbt`'s, which the leap search's
mentor groups take too.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from agile_newton.errors import OptionError
from agile_newton.pbt import Exploit, Ranking, exploits, rank_members
from agile_newton.task import MentorRanges

__all__ = ["Exploit", "Ranking", "SearchConfig", "plan_exploits", "rank_members"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SearchConfig:
    """How stage 1 searches for a mentor."""

    kind: Literal["random", "pbt"] = "random"
    """``random``: the paper's, mentors drawn once; ``pbt``: population-based training."""
    interval: int = 20
    """PBT: iterations between two exploit steps."""
    fraction: float = 0.25
    """PBT: share of the population that is replaced, and share it copies from."""
    mentor_noise: float = 0.1
    """PBT: standard deviation of a mentor parameter's step, as a fraction of its range."""
    ranking: Ranking = dataclasses.field(default="return", metadata={"added": True})
    """How members are ranked, for PBT and for the stage's best member: ``return`` (the paper's)
    or ``cleared`` (the cleared-gap rate first, the return second)."""

    def validate(self) -> None:
        """Raise :class:`~agile_newton.errors.OptionError` naming the option of a setting that cannot work."""
        if self.interval < 1:
            raise OptionError(f"--search.interval must be >= 1, got {self.interval}")
        if not 0.0 < self.fraction <= 0.5:
            raise OptionError(f"--search.fraction must be in (0, 0.5], got {self.fraction}")
        if not self.mentor_noise >= 0.0:
            raise OptionError(f"--search.mentor-noise must be >= 0, got {self.mentor_noise}")


def plan_exploits(
    returns: np.ndarray,
    mentors: np.ndarray,
    *,
    cleared: np.ndarray | None = None,
    config: SearchConfig,
    ranges: MentorRanges,
    seed: int,
    iteration: int,
) -> list[Exploit]:
    """The exploit-and-explore step of PBT (:func:`agile_newton.pbt.exploits`).

    Args:
        returns: Mean training return of every member over the last interval, ``(P,)``; NaN
            (no finished episode) ranks last.
        mentors: Current mentors, ``(P, 5)``.
        cleared: Mean cleared-gap rate of every member over the last interval, ``(P,)`` (for
            ``config.ranking == "cleared"``).
        config: PBT settings: the worst ``floor(fraction * P)`` are replaced.
        ranges: Mentor sampling ranges (the perturbation scale and bounds).
        seed: The run's seed.
        iteration: Iteration of the step (with ``seed``, seeds the draws).

    Returns:
        One :class:`Exploit` per replaced member (none for a population below 2).
    """
    return exploits(
        returns,
        mentors,
        count=int(np.floor(config.fraction * len(returns))),
        cleared=cleared,
        ranking=config.ranking,
        noise=config.mentor_noise,
        ranges=ranges,
        seed=seed,
        iteration=iteration,
    )
