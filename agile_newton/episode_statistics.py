"""Per-member statistics of the episodes a :class:`~agile_newton.env.MentorEnv` runs.

The env's step hands them its work in two terms: :meth:`EpisodeStatistics.update` carries each
env's episode figures (its furthest x, its speed at the near edge, its flights) one step on, and
:meth:`EpisodeStatistics.tally` adds the episodes that end to their members' tallies;
:meth:`EpisodeStatistics.report` turns the tallies into
:meth:`~agile_newton.env.MentorEnv.episode_statistics` and clears them. The figures read the ground
truth (the trunk's state, the course's layout), as the rewards and terminations do.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .task import CLEAR_MARGIN, GAP_SIZE_BINS, LEVEL_QUANTILES, TaskConfig
from .terminations import Ending, Trunk


class EpisodeStatistics:
    """Each env's episode figures and each member's tallies of its finished episodes.

    Args:
        population: Number of members (P); member ``p`` owns envs ``[p E/P, (p+1) E/P)``.
        task: The env's task (its mentor use and gap curriculum).
        gap_start: Each env's gap start [m], ``(E,)``, a view the course moves in place.
        gap_size: Each env's gap size [m], ``(E,)``, likewise.
        dt: Policy step [s].
        device: Torch device.
    """

    def __init__(
        self,
        population: int,
        task: TaskConfig,
        *,
        gap_start: torch.Tensor,
        gap_size: torch.Tensor,
        dt: float,
        device: torch.device,
    ):
        e = gap_start.shape[0]
        self.population = population
        self.task = task
        self.dt = dt
        self.device = device
        self._gap_start = gap_start
        self._gap_size = gap_size
        self.max_x = torch.zeros(e, device=device)
        """Furthest trunk x of each env's episode over its sound steps [m], ``(E,)``."""
        self.edge_speed = torch.full((e,), math.nan, device=device)
        """Forward trunk speed of each env's episode when the trunk first reached the near edge
        [m/s], ``(E,)`` (NaN before)."""
        self.flight_steps = torch.zeros(e, device=device)
        """Steps of each env's flight in progress, ``(E,)`` (0 on the ground)."""
        self.longest_flight_steps = torch.zeros(e, device=device)
        """Steps of each env's longest flight of the episode that ended on the ground, ``(E,)``."""
        self.landed = torch.zeros(e, dtype=torch.bool, device=device)
        """Whether a foot of each env has touched the course in the episode: the drop at an
        episode's start is no flight."""
        self._bin_edges = torch.tensor(GAP_SIZE_BINS[1:], device=device)
        self._clear_tallies()

    def start(self, mask: torch.Tensor) -> None:
        """Start the episode figures of the envs in ``mask`` ``(E,)`` (their resets)."""
        self.max_x.masked_fill_(mask, -math.inf)
        self.edge_speed.masked_fill_(mask, math.nan)
        self.flight_steps.masked_fill_(mask, 0.0)
        self.longest_flight_steps.masked_fill_(mask, 0.0)
        self.landed.masked_fill_(mask, False)

    def update(
        self, trunk: Trunk, ending: Ending, airborne: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Carry the episode figures (edge speed, furthest x, flight) one step on.

        Args:
            trunk: The trunk after the step's physics.
            ending: How the episodes end in the step.
            airborne: ``(E,)`` bool, no toe touches the course after the step.

        Returns:
            ``(cleared, longest_flight)``, ``(E,)`` each: whether the episode has cleared the gap
            (valid where it ends) and its longest flight so far [s].
        """
        x, sound = trunk.x, trunk.sound
        first_at_edge = (x >= self._gap_start) & torch.isnan(self.edge_speed)
        self.edge_speed = torch.where(first_at_edge, trunk.forward_velocity, self.edge_speed)
        torch.maximum(self.max_x, torch.where(sound, x, self.max_x), out=self.max_x)
        self.landed |= ~airborne
        flying = airborne & sound & self.landed  # the drop at the start of an episode is no flight
        # a flight counts once it ends with a foot on the ground: a fall into the gap is no flight
        landing = ~airborne & (self.flight_steps > 0)
        landed = torch.where(landing, self.flight_steps, torch.zeros_like(self.flight_steps))
        torch.maximum(self.longest_flight_steps, landed, out=self.longest_flight_steps)
        self.flight_steps = torch.where(flying, self.flight_steps + 1.0, torch.zeros_like(self.flight_steps))
        fell = ending.fell_into_gap | ending.fell_over | ending.nonfinite | ending.overflow
        cleared = ~fell & (self.max_x >= self._gap_start + self._gap_size + CLEAR_MARGIN)
        return cleared, self.longest_flight_steps * self.dt

    def tally(
        self,
        done: torch.Tensor,
        cleared: torch.Tensor,
        longest_flight: torch.Tensor,
        collected: torch.Tensor,
        *,
        overflow: torch.Tensor | None = None,
    ) -> None:
        """Add the episodes ending in this step (``done``, ``(E,)``) to their members' tallies.

        ``cleared`` and ``longest_flight`` are :meth:`update`'s, ``collected`` marks the envs whose
        episode reached its mentor target, ``overflow`` those whose episode a buffer overflow ended
        (``None``: none).
        """
        t, p = self._tally, self.population
        d = done.view(p, -1).float()
        t["episodes"] += d.sum(1)
        if overflow is not None:
            t["overflow"] += (d * overflow.view(p, -1)).sum(1)
        t["cleared"] += (d * cleared.view(p, -1)).sum(1)
        bins = torch.bucketize(self._gap_size, self._bin_edges, right=True)
        one_hot = (
            torch.nn.functional.one_hot(bins, len(GAP_SIZE_BINS)).float().view(p, -1, len(GAP_SIZE_BINS))
        )
        t["bin_episodes"] += (d[..., None] * one_hot).sum(1)
        t["bin_cleared"] += ((d * cleared.view(p, -1))[..., None] * one_hot).sum(1)
        if self.task.use_mentor:
            t["collected"] += (d * collected.view(p, -1)).sum(1)
        reached = d * torch.isfinite(self.edge_speed).view(p, -1)
        t["edge_count"] += reached.sum(1)
        t["edge_speed_sum"] += (reached * torch.nan_to_num(self.edge_speed).view(p, -1)).sum(1)
        t["longest_flight"] = torch.maximum(t["longest_flight"], (d * longest_flight.view(p, -1)).amax(1))
        size = self._gap_size.view(p, -1)
        t["gap_size_sum"] += (d * size).sum(1)
        cleared_size = (d * cleared.view(p, -1) * size).amax(1)
        t["cleared_size_max"] = torch.maximum(t["cleared_size_max"], cleared_size)

    def report(self, gap_level: torch.Tensor) -> dict[str, np.ndarray]:
        """Per-member figures of the episodes tallied since the last report (then cleared).

        Args:
            gap_level: Each env's level in the ``levels`` gap curriculum now, ``(E,)``.

        Returns:
            ``(P,)`` arrays (NaN where a member finished no episode): ``episodes``,
            ``cleared_gap_rate`` (trunk :data:`~agile_newton.task.CLEAR_MARGIN` past the far edge,
            no fall), ``mentor_target_rate`` (mentor target reached; NaN without a mentor),
            ``reached_gap_rate`` (the trunk got to the near edge), ``edge_speed`` (mean forward
            trunk speed [m/s] when the trunk reached the near edge, over the episodes that did)
            and ``longest_flight`` (the longest span without foot contact that ended on the
            ground, of any of them [s]), ``gap_size_mean`` (their mean gap size [m]) and
            ``cleared_size_max`` (the largest gap one of them cleared [m], NaN if none did),
            ``overflow_rate`` (ended by a solver buffer overflow, the step info's ``overflow``);
            ``level_gap_p<q>`` for ``q`` in :data:`~agile_newton.task.LEVEL_QUANTILES`, the
            percentiles over the member's envs of the value of their level now, a gap size or start
            [m] (NaN without the levels curriculum; an env sent to a random level counts at the
            top); and ``cleared_gap_rate_by_size``, ``(P, bins)`` over
            :data:`~agile_newton.task.GAP_SIZE_BINS`.
        """
        t = {key: value.cpu().numpy().astype(np.float64) for key, value in self._tally.items()}
        self._clear_tallies()
        levels = self._level_gap_percentiles(gap_level)
        with np.errstate(invalid="ignore", divide="ignore"):
            episodes = np.where(t["episodes"] > 0, t["episodes"], np.nan)
            return {
                "episodes": t["episodes"],
                "cleared_gap_rate": t["cleared"] / episodes,
                "cleared_gap_rate_by_size": np.where(
                    t["bin_episodes"] > 0, t["bin_cleared"] / np.maximum(t["bin_episodes"], 1.0), np.nan
                ),
                "mentor_target_rate": t["collected"] / episodes
                if self.task.use_mentor
                else np.full_like(episodes, np.nan),
                "reached_gap_rate": t["edge_count"] / episodes,
                "edge_speed": np.where(
                    t["edge_count"] > 0, t["edge_speed_sum"] / np.maximum(t["edge_count"], 1.0), np.nan
                ),
                "longest_flight": np.where(t["episodes"] > 0, t["longest_flight"], np.nan),
                "gap_size_mean": t["gap_size_sum"] / episodes,
                "cleared_size_max": np.where(t["cleared_size_max"] > 0, t["cleared_size_max"], np.nan),
                "overflow_rate": t["overflow"] / episodes,
                **levels,
            }

    def _clear_tallies(self) -> None:
        p, bins, dev = self.population, len(GAP_SIZE_BINS), self.device
        self._tally = {
            "episodes": torch.zeros(p, device=dev),
            "cleared": torch.zeros(p, device=dev),
            "bin_episodes": torch.zeros(p, bins, device=dev),
            "bin_cleared": torch.zeros(p, bins, device=dev),
            "collected": torch.zeros(p, device=dev),
            "edge_count": torch.zeros(p, device=dev),
            "edge_speed_sum": torch.zeros(p, device=dev),
            "longest_flight": torch.zeros(p, device=dev),
            "gap_size_sum": torch.zeros(p, device=dev),
            "cleared_size_max": torch.zeros(p, device=dev),
            "overflow": torch.zeros(p, device=dev),
        }

    def _level_gap_percentiles(self, gap_level: torch.Tensor) -> dict[str, np.ndarray]:
        """``level_gap_p<q>``: per member, percentiles of its envs' level values (gap sizes or starts) [m]."""
        p = self.population
        if self.task.gap_curriculum != "levels":
            return {f"level_gap_p{q}": np.full(p, np.nan) for q in LEVEL_QUANTILES}
        levels = self.task.gap_levels
        leveled = levels.value(gap_level.clamp(max=levels.count - 1).float()).view(p, -1)
        fractions = torch.tensor([q / 100.0 for q in LEVEL_QUANTILES], device=leveled.device)
        values = torch.quantile(leveled, fractions, dim=1).cpu().numpy().astype(np.float64)
        return {f"level_gap_p{q}": values[i] for i, q in enumerate(LEVEL_QUANTILES)}
