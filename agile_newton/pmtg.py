"""Policies Modulating Trajectory Generators (Iscen et al., 2018) for the A1, batched in torch.

The policy's action (15 values in [-1, 1]) is split into the trajectory generator's
parameters and 12 residual joint offsets:

===========  =====================  =====================================================
action       TG parameter            range (affine map of [-1, 1])
===========  =====================  =====================================================
0            frequency f             [1.5, 4.5] Hz
1            amplitude I             [0, 2]
2            walking height h        [-0.4, 0.2] (leg extension, rad of knee)
3 .. 14      residuals               [-0.4, 0.4] rad per joint
===========  =====================  =====================================================

One phase ``phi`` in [0, 2 pi) per env advances by ``2 pi f k dt`` with ``k = (r+1)/(2r)``
in stance (``phi < pi``) and ``(r+1)/2`` in swing; leg ``l`` runs at ``phi + 2 pi o_l`` with
the trot offsets ``o = (FR 0.5, FL 0, RR 0, RL 0.5)``. Per leg, with leg phase ``psi``:

    swing  = I * 0.5 * cos(psi)
    extend = h + I * A * sin(psi),   A = -0.02 in stance, 0.9 in swing
    abduction = 0,  hip = 0.9 - swing - 0.5 extend,  knee = -1.8 + extend

Positive ``swing`` moves the foot forward (a positive A1 hip angle turns the thigh
backward), positive ``extend`` straightens the knee and lengthens the leg, and the hip takes
half of it so the foot stays under the hip. The joint target is the TG output plus the
residual, clipped to the joint limits. With ``I = 0``, ``h = 0`` and zero residuals it is
the standing pose ``[0, 0.9, -1.8]`` per leg. The ranges are centred on a fast open-loop trot
(``f = 3`` Hz, ``I = 1``, ``h = -0.1``: 0.87 m/s with zero residuals in ``python -m
benchmarks.pmtg_sweep`` under the default ``SimConfig``, its six grid neighbours upright at
0.46-0.96 m/s), so a policy whose actions start near zero starts from a running gait.
The TG state observation is ``((cos phi + 1) / 2, (sin phi + 1) / 2)``.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from .robot import STANDING_POSE, joint_limits

ACTION_DIM = 15
TG_STATE_DIM = 2


@dataclasses.dataclass(frozen=True, kw_only=True)
class PMTGConfig:
    """Ranges of the trajectory generator's parameters and of the residuals."""

    frequency: tuple[float, float] = (1.5, 4.5)
    """Gait frequency range [Hz]."""
    amplitude: tuple[float, float] = (0.0, 2.0)
    """Swing amplitude range I [-] (hip swing of 0.5 I rad, lift of 0.9 I)."""
    height: tuple[float, float] = (-0.4, 0.2)
    """Walking height range h: leg extension [rad of knee]."""
    residual: float = 0.4
    """Largest residual joint offset [rad]."""
    swing_stance_ratio: float = 1.0
    """r: swing speed over stance speed."""
    leg_offsets: tuple[float, float, float, float] = (0.5, 0.0, 0.0, 0.5)
    """Phase offsets of FR, FL, RR, RL as fractions of a cycle (a trot)."""


def _affine(a: torch.Tensor, bounds: tuple[float, float]) -> torch.Tensor:
    lo, hi = bounds
    return lo + 0.5 * (a + 1.0) * (hi - lo)


class PMTG:
    """Batched trajectory generator state and the action-to-joint-target map.

    Args:
        num_envs: Number of envs.
        device: Torch device.
        config: Parameter ranges.
    """

    def __init__(self, num_envs: int, *, device: torch.device, config: PMTGConfig = PMTGConfig()):
        self.config = config
        self.device = device
        self.phase = torch.zeros(num_envs, device=device)
        """Phase phi per env [rad]."""
        lower, upper = joint_limits()
        self._lower = torch.as_tensor(lower, device=device)
        self._upper = torch.as_tensor(upper, device=device)
        self._stand = torch.tensor(STANDING_POSE, device=device).view(4, 3)
        self._offsets = 2.0 * math.pi * torch.tensor(config.leg_offsets, device=device)

    def reset(self, mask: torch.Tensor) -> None:
        """Set the phase of the masked envs to 0."""
        self.phase.masked_fill_(mask, 0.0)

    def tg_parameters(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(f [Hz], I, h)`` per env from the first three action values in [-1, 1]."""
        c = self.config
        return (
            _affine(action[:, 0], c.frequency),
            _affine(action[:, 1], c.amplitude),
            _affine(action[:, 2], c.height),
        )

    def step(self, action: torch.Tensor, dt: float, out: torch.Tensor) -> None:
        """Advance the phase by ``dt`` [s] and write the joint targets into ``out`` (envs x 12).

        Args:
            action: Actions, clipped to [-1, 1], shape ``(num_envs, 15)``.
            dt: Time step of the policy [s].
            out: Joint-target tensor to fill, shape ``(num_envs, 12)`` [rad].
        """
        frequency, amplitude, height = self.tg_parameters(action)
        r = self.config.swing_stance_ratio
        k = torch.where(self.phase < math.pi, (r + 1.0) / (2.0 * r), (r + 1.0) / 2.0)
        self.phase.copy_(torch.remainder(self.phase + 2.0 * math.pi * frequency * k * dt, 2.0 * math.pi))

        psi = torch.remainder(self.phase[:, None] + self._offsets[None, :], 2.0 * math.pi)  # (E, 4)
        lift = torch.where(psi < math.pi, -0.02, 0.9)
        swing = amplitude[:, None] * 0.5 * torch.cos(psi)
        extend = height[:, None] + amplitude[:, None] * lift * torch.sin(psi)
        targets = self._stand.expand(action.shape[0], 4, 3).clone()
        targets[:, :, 1] += -swing - 0.5 * extend
        targets[:, :, 2] += extend
        targets = targets.view(-1, 12) + self.config.residual * action[:, 3:]
        torch.clamp(targets, self._lower, self._upper, out=out)

    def observation(self) -> torch.Tensor:
        """TG state ``((cos phi + 1)/2, (sin phi + 1)/2)``, shape ``(num_envs, 2)``."""
        return torch.stack(((torch.cos(self.phase) + 1.0) * 0.5, (torch.sin(self.phase) + 1.0) * 0.5), dim=1)
