"""Population-based training's step over mentors: the worst members take a perturbed mentor of the best.

:func:`rank_members` orders members by a figure (the return, or the cleared rate first and the
figure second); :func:`exploits` plans the exploit-and-explore step of PBT (Jaderberg et al. 2017):
each of the ``count`` worst members copies one of the ``count`` best and moves its mentor by a
normal step of ``noise`` times each parameter's sampling range, clipped to the range. The draws
come from ``(seed, iteration)``, so a run is repeatable. Stage 1's mentor search
(:mod:`train.search`) and the leap search's mentor groups
(:mod:`agile_newton.search.mentor_checkpoint`) both take this step.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from agile_newton.task import MentorRanges

__all__ = ["Exploit", "Ranking", "exploits", "rank_members"]

Ranking = Literal["return", "cleared"]
"""How members are ranked: by return (the paper's), or by cleared rate first and return second."""


def rank_members(returns: np.ndarray, cleared: np.ndarray | None, *, ranking: Ranking) -> np.ndarray:
    """Member indices from worst to best.

    Args:
        returns: A return (or another figure, higher is better) per member, ``(P,)``; NaN ranks last.
        cleared: A cleared-gap rate per member, ``(P,)`` (NaN ranks last); needed for ``cleared``.
        ranking: ``return`` or ``cleared`` (the rate first, the return among equal rates).
    """
    returns = np.nan_to_num(np.asarray(returns, dtype=np.float64), nan=-np.inf)
    if ranking == "return":
        return np.argsort(returns, kind="stable")
    if cleared is None:
        raise ValueError("ranking by cleared rate needs the cleared rates")
    rate = np.nan_to_num(np.asarray(cleared, dtype=np.float64), nan=-np.inf)
    return np.lexsort((returns, rate))  # the last key is the primary one


@dataclasses.dataclass(frozen=True)
class Exploit:
    """Member ``target`` takes the policy (or search state) of member ``source`` and the mentor ``mentor``."""

    target: int
    source: int
    mentor: np.ndarray


def exploits(
    returns: np.ndarray,
    mentors: np.ndarray,
    *,
    count: int,
    cleared: np.ndarray | None = None,
    ranking: Ranking,
    noise: float,
    ranges: MentorRanges,
    seed: int,
    iteration: int,
) -> list[Exploit]:
    """The exploit-and-explore step: the ``count`` worst take perturbed mentors of the ``count`` best.

    Args:
        returns: The figure members are ranked on, ``(P,)``; NaN ranks last.
        mentors: Current mentors, ``(P, 5)``.
        count: Members replaced (none where below 1).
        cleared: A cleared-gap rate per member, ``(P,)`` (for ``ranking == "cleared"``).
        ranking: How members are ranked (:func:`rank_members`).
        noise: Standard deviation of a mentor parameter's step, as a fraction of its range.
        ranges: Mentor sampling ranges (the perturbation scale and bounds).
        seed: The run's seed.
        iteration: Iteration of the step (with ``seed``, seeds the draws).

    Returns:
        One :class:`Exploit` per replaced member, worst first.
    """
    if count < 1:
        return []
    order = rank_members(returns, cleared, ranking=ranking)  # worst first
    worst, best = order[:count], order[::-1][:count]
    rng = np.random.default_rng((seed, iteration))
    bounds = np.array([ranges.m1, ranges.m2, ranges.m3, ranges.m4, ranges.m5], dtype=np.float64)
    width = bounds[:, 1] - bounds[:, 0]
    planned = []
    for target in worst:
        source = int(rng.choice(best))
        step = rng.normal(0.0, noise, size=5) * width
        mentor = np.clip(mentors[source] + step, bounds[:, 0], bounds[:, 1]).astype(np.float32)
        planned.append(Exploit(target=int(target), source=source, mentor=mentor))
    return planned
