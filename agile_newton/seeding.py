"""Random streams per population member.

Every random draw that concerns member ``p`` of a run (its envs' course layouts and mentor
dropout, its network initialisation, its action noise and minibatch order, its ARS directions)
comes from a stream of its own, seeded from the run's seed, the member's index in the whole
population and the purpose of the stream. What a member sees therefore does not depend on
which other members share its batched world or its process: a population split over several
workers trains exactly as it does in one.
"""

from __future__ import annotations

import zlib

import numpy as np
import torch

__all__ = ["MemberStreams", "member_seed"]


def member_seed(seed: int, member: int, purpose: str) -> int:
    """Seed of the stream ``purpose`` of population member ``member`` in a run seeded ``seed``.

    Args:
        seed: The run's seed (any non-negative integer).
        member: Index of the member in the whole population.
        purpose: Name of the stream (e.g. ``"course"``, ``"actions"``), so that one member's
            streams are independent of each other.

    Returns:
        A 63-bit seed for :meth:`torch.Generator.manual_seed`.
    """
    if seed < 0 or member < 0:
        raise ValueError(f"seed and member must be non-negative, got {seed} and {member}")
    sequence = np.random.SeedSequence(entropy=seed, spawn_key=(member, zlib.crc32(purpose.encode())))
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


class MemberStreams:
    """One :class:`torch.Generator` per member of ``members``; draws are stacked member-first.

    Args:
        seed: The run's seed.
        members: Indices of the members in the whole population (consecutive), e.g.
            ``range(4, 8)`` for the second half of a population of 8.
        purpose: Name of the streams (see :func:`member_seed`).
        device: Device of the generators and of the draws.
    """

    def __init__(self, seed: int, members: range, *, purpose: str, device: torch.device | str):
        if len(members) == 0:
            raise ValueError("MemberStreams needs at least one member")
        self.members = members
        self.purpose = purpose
        self.device = torch.device(device)
        self.generators = [torch.Generator(device=self.device) for _ in members]
        self.reseed(seed)

    def __len__(self) -> int:
        return len(self.generators)

    def reseed(self, seed: int) -> None:
        """Restart every member's stream from ``seed``."""
        for member, generator in zip(self.members, self.generators, strict=True):
            generator.manual_seed(member_seed(seed, member, self.purpose))

    def rand(self, *shape: int) -> torch.Tensor:
        """Uniform draws in [0, 1) of shape ``(members, *shape)``; row ``p`` from member ``p``'s stream."""
        return torch.stack([torch.rand(shape, generator=g, device=self.device) for g in self.generators])

    def randn(self, *shape: int) -> torch.Tensor:
        """Standard normal draws of shape ``(members, *shape)``; row ``p`` from member ``p``'s stream."""
        return torch.stack([torch.randn(shape, generator=g, device=self.device) for g in self.generators])

    def get_state(self) -> torch.Tensor:
        """States of all streams, ``(members, state_bytes)`` uint8 (member-first, like all trainer state)."""
        return torch.stack([g.get_state() for g in self.generators])

    def set_state(self, state: torch.Tensor) -> None:
        """Restore states returned by :meth:`get_state` (same member count)."""
        if state.shape[0] != len(self.generators):
            raise ValueError(f"state holds {state.shape[0]} streams, expected {len(self.generators)}")
        for generator, row in zip(self.generators, state, strict=True):
            generator.set_state(row.clone())
