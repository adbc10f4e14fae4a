"""Per-member ring buffers of env states, for episodes that start where earlier ones passed.

The replayed starts of a :class:`~agile_newton.env.MentorEnv`
(:class:`~agile_newton.replay_starts.ReplayStarts`) store one row of floats per episode as it passes
a point before the gap (``TaskConfig.replay_starts``). Each member's rows go to its own buffer, and
an episode of that member may start from one of them.
"""

from __future__ import annotations

import torch

CAPACITY = 256
"""Rows each member's buffer keeps (the oldest are overwritten)."""


class StateBank:
    """Ring buffers of ``width``-float rows, one buffer per member.

    Args:
        population: Number of members (P).
        width: Floats per row.
        device: Torch device of the rows.
        capacity: Rows per member.
    """

    def __init__(self, population: int, width: int, *, device: torch.device | str, capacity: int = CAPACITY):
        if population < 1 or width < 1 or capacity < 1:
            raise ValueError(
                f"population, width and capacity must be positive, got {population}, {width}, {capacity}"
            )
        self.rows = torch.zeros(population, capacity, width, device=device)
        """The rows, ``(P, capacity, width)``; member ``p`` holds ``min(written[p], capacity)``."""
        self.written = torch.zeros(population, dtype=torch.long, device=device)
        """Rows written per member so far, ``(P,)`` (the buffer holds the last ``capacity``)."""

    @property
    def capacity(self) -> int:
        """Rows each member's buffer keeps."""
        return self.rows.shape[1]

    def add(self, member: torch.Tensor, rows: torch.Tensor) -> None:
        """Append ``rows`` ``(n, width)`` to the buffers of their ``member`` ``(n,)`` (long)."""
        if len(member) == 0:
            return
        population = self.rows.shape[0]
        # each row's rank among the rows of its member, in order: its offset from the member's next slot
        one_hot = torch.nn.functional.one_hot(member, population)
        rank = (one_hot.cumsum(0) - 1).gather(1, member[:, None])[:, 0]
        slot = (self.written[member] + rank) % self.capacity
        self.rows[member, slot] = rows
        self.written += one_hot.sum(0)

    def sample(self, member: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One stored row per entry of ``member`` ``(n,)``, chosen by ``u`` ``(n,)`` in [0, 1).

        Returns:
            ``(rows, valid)``: ``(n, width)`` and ``(n,)`` bool, false where the member has no row yet
            (its row is then zeros).
        """
        held = self.written[member].clamp(max=self.capacity)
        slot = (u * held).long().clamp(max=self.capacity - 1)
        return self.rows[member, slot], held > 0
