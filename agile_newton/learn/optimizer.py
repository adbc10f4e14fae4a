"""Per-member optimisation of population parameters: Adam and gradient clipping.

Adam has a learning rate per member, and gradients are clipped by each member's own norm.

Every parameter has the population as its leading dimension; member ``p``'s slice ``[p]`` is
updated from its own gradient alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import torch

__all__ = ["PopulationAdam", "clip_grad_norm_per_member_"]


def _member_view(x: torch.Tensor, ndim: int) -> torch.Tensor:
    """Reshapes a ``(P,)`` tensor to broadcast against a tensor of ``ndim`` dims led by P."""
    return x.view(-1, *([1] * (ndim - 1)))


@torch.no_grad()
def clip_grad_norm_per_member_(parameters: Iterable[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Scales each member's gradient so that its own norm is at most ``max_norm``.

    Every parameter must have the population as its leading dimension. The norm of member ``p``
    is taken over the slices ``[p]`` of all gradients; members never share a scale factor.

    Args:
        parameters: Population parameters with gradients.
        max_norm: Bound on each member's gradient norm.

    Returns:
        The per-member gradient norms before clipping, shape ``(P,)``.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    norm = torch.stack([g.flatten(1).square().sum(dim=1) for g in grads]).sum(dim=0).sqrt()
    scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(_member_view(scale, g.dim()))
    return norm


class PopulationAdam:
    """Adam (Kingma and Ba) over population parameters with one learning rate per member.

    The update is elementwise and identical to ``torch.optim.Adam`` (no weight decay, no amsgrad)
    except that member ``p``'s slice uses ``lr[p]`` and its own step count, so members can be
    reset or rescheduled independently.
    """

    def __init__(
        self,
        params: Sequence[torch.nn.Parameter],
        lr: torch.Tensor,
        *,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        """Creates the optimiser.

        Args:
            params: Parameters, each with the population as leading dimension.
            lr: Learning rates of shape ``(P,)`` (kept and may be reassigned via :attr:`lr`).
            betas: Decay rates of the first and second moment estimates.
            eps: Term added to the denominator.
        """
        self.params = list(params)
        self.lr = lr.clone()
        self.betas = betas
        self.eps = eps
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self.steps = torch.zeros_like(self.lr)

    def zero_grad(self) -> None:
        """Drops all gradients."""
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """Applies one Adam step to every member."""
        beta1, beta2 = self.betas
        self.steps += 1.0
        step_size = self.lr / (1.0 - beta1**self.steps)
        bias_correction2_sqrt = (1.0 - beta2**self.steps).sqrt()
        for p, m, v in zip(self.params, self.exp_avg, self.exp_avg_sq, strict=True):
            if p.grad is None:
                continue
            m.lerp_(p.grad, 1.0 - beta1)
            v.mul_(beta2).addcmul_(p.grad, p.grad, value=1.0 - beta2)
            denom = (v.sqrt() / _member_view(bias_correction2_sqrt, p.dim())).add_(self.eps)
            p.sub_(_member_view(step_size, p.dim()) * m / denom)

    @torch.no_grad()
    def reset_members(self, members: torch.Tensor, lr: float) -> None:
        """Clears the moment estimates and step count of some members and sets their rate.

        Args:
            members: Indices of the members to reset.
            lr: Their new learning rate.
        """
        for state in (*self.exp_avg, *self.exp_avg_sq):
            state.index_fill_(0, members, 0.0)
        self.steps.index_fill_(0, members, 0.0)
        self.lr.index_fill_(0, members, lr)

    def state_dict(self) -> dict[str, Any]:
        """Returns the optimiser state (moments, step counts and learning rates)."""
        return {
            "lr": self.lr.clone(),
            "steps": self.steps.clone(),
            "exp_avg": [m.clone() for m in self.exp_avg],
            "exp_avg_sq": [v.clone() for v in self.exp_avg_sq],
        }

    @torch.no_grad()
    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a state returned by :meth:`state_dict`."""
        self.lr.copy_(state["lr"])
        self.steps.copy_(state["steps"])
        for own, saved in zip(
            (*self.exp_avg, *self.exp_avg_sq), (*state["exp_avg"], *state["exp_avg_sq"]), strict=True
        ):
            own.copy_(saved)
