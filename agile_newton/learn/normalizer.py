"""Per-member running observation normalisation for a population of policies."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["RunningNormalizer"]


class RunningNormalizer(nn.Module):
    """Running mean and variance of observations, kept separately for each of P members.

    Statistics are merged batch by batch with the parallel form of Welford's algorithm (Chan et
    al.), so the result equals the mean and population variance (``ddof = 0``) of every sample seen
    by that member. Normalisation is ``clip((x - mean) / sqrt(var + epsilon), -clip, clip)``.
    Before any sample is seen the statistics are mean 0, variance 1.

    Attributes:
        mean: Buffer of shape ``(P, dim)``.
        var: Buffer of shape ``(P, dim)``.
        count: Buffer of shape ``(P,)``, number of samples merged per member.
    """

    def __init__(
        self,
        population: int,
        dim: int,
        *,
        clip: float | None = 10.0,
        epsilon: float = 1e-4,
        device: torch.device | str,
    ) -> None:
        """Creates empty statistics.

        Args:
            population: Number of members P.
            dim: Observation width.
            clip: Bound on the absolute normalised value; ``None`` disables clipping.
            epsilon: Added to the variance before the square root, so nearly constant entries
                are scaled by at most ``1 / sqrt(epsilon)``.
            device: Device of the statistics.
        """
        super().__init__()
        self.clip = clip
        self.epsilon = epsilon
        self.register_buffer("mean", torch.zeros(population, dim, device=device))
        self.register_buffer("var", torch.ones(population, dim, device=device))
        self.register_buffer("count", torch.zeros(population, device=device))

    @torch.no_grad()
    def update(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Merges a batch of samples into each member's statistics.

        Args:
            x: Samples of shape ``(P, N, dim)``; ``x[p]`` belongs to member ``p``.
            mask: Optional ``(P, N)`` bool; only samples where it is true are merged.
        """
        if mask is None:
            count = torch.full_like(self.count, x.shape[1])
            mean = x.mean(dim=1)
            var = x.var(dim=1, unbiased=False)
        else:
            weight = mask.to(x.dtype).unsqueeze(-1)
            count = weight.sum(dim=(1, 2))
            safe = count.clamp(min=1.0).unsqueeze(-1)
            mean = (weight * x).sum(dim=1) / safe
            var = (weight * (x - mean.unsqueeze(1)).square()).sum(dim=1) / safe
        self.merge(mean, var, count)

    @torch.no_grad()
    def merge(self, mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor) -> None:
        """Merges externally gathered statistics (e.g. another normaliser's buffers).

        Args:
            mean: Batch means of shape ``(P, dim)``.
            var: Batch population variances of shape ``(P, dim)``.
            count: Batch sample counts of shape ``(P,)``; members with count 0 are unchanged.
        """
        total = self.count + count
        frac = (count / total.clamp(min=1.0)).unsqueeze(-1)
        delta = mean - self.mean
        new_mean = self.mean + delta * frac
        new_var = self.var * (1.0 - frac) + var * frac + delta.square() * frac * (1.0 - frac)
        seen = (count > 0).unsqueeze(-1)
        self.mean.copy_(torch.where(seen, new_mean, self.mean))
        self.var.copy_(torch.where(seen, new_var, self.var))
        self.count.copy_(total)

    @property
    def std(self) -> torch.Tensor:
        """Standard deviation used for scaling, of shape ``(P, dim)``."""
        return (self.var + self.epsilon).sqrt()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalises samples with each member's statistics (does not update them).

        Args:
            x: Samples of shape ``(P, N, dim)``.

        Returns:
            Normalised samples of the same shape.
        """
        y = (x - self.mean.unsqueeze(1)) / self.std.unsqueeze(1)
        if self.clip is not None:
            y = y.clamp(-self.clip, self.clip)
        return y
