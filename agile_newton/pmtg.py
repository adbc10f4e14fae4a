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

**Gait program.** ``PMTGConfig.gait`` (empty by default: the paper's PMTG) holds an open-loop
program of :data:`GAIT_DIM` numbers in action units that is added to the policy's action
before the map above, so a zero action runs the program instead of the TG's own trot (``python
-m train.gait_search`` finds one). Its layout (:data:`GAIT_LAYOUT`): the TG actions ``(f, I,
h)``, then the hip and the knee residual of the front legs (FR, FL) and of the rear legs (RR,
RL), each a first-order Fourier series ``c + a cos(psi) + b sin(psi)`` of the leg's phase ``psi``
(after this step's advance); abduction residuals stay 0. The sum is clipped to [-1, 1].
"""

from __future__ import annotations

import dataclasses
import math

import torch

from .action_layout import (  # noqa: F401  (the action's layout, part of this module's face)
    ACTION_DIM,
    ACTION_LAYOUT,
    GAIT_DIM,
    GAIT_LAYOUT,
    TG_ACTION_DIM,
    TG_STATE_DIM,
)
from .leap_program import LeapPrior
from .robot import STANDING_POSE, joint_limits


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
    gait: tuple[float, ...] = dataclasses.field(default=(), metadata={"added": True})
    """Gait program added to every action, :data:`GAIT_DIM` numbers in action units in the order
    of :data:`GAIT_LAYOUT`; empty (the paper's PMTG): the zero action is the TG's own gait."""
    leap: LeapPrior = dataclasses.field(default=LeapPrior(), metadata={"added": True})
    """A leap program over ``gait`` (:class:`~agile_newton.leap_program.LeapPrior`; none by
    default): each step's gait program is the leap program's, so a zero action runs the leap."""

    def __post_init__(self):
        if self.gait and (len(self.gait) != GAIT_DIM or not all(math.isfinite(v) for v in self.gait)):
            raise ValueError(f"gait takes {GAIT_DIM} finite numbers (or none), got {len(self.gait)}")
        if self.leap.theta and not self.gait:
            raise ValueError("a leap program runs over a gait program: give gait too")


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
        self.gait: torch.Tensor | None = None
        """Gait program per env, ``(num_envs, GAIT_DIM)``, or ``None`` (no program)."""
        if config.gait:
            self.set_gait(torch.tensor(config.gait, device=device))

    def set_gait(self, gait: torch.Tensor | None) -> None:
        """Set the gait program: ``(GAIT_DIM,)`` for every env, ``(num_envs, GAIT_DIM)``, or ``None``."""
        if gait is None:
            self.gait = None
            return
        gait = torch.as_tensor(gait, dtype=torch.float32, device=self.device)
        self.gait = gait.expand(self.phase.shape[0], GAIT_DIM).clone()

    def _gait_residuals(self, psi: torch.Tensor, gait: torch.Tensor | None = None) -> torch.Tensor:
        """Residuals of program ``gait`` (default: this one's) at leg phases ``psi`` (E, 4): ``(E, 12)``."""
        gait = self.gait if gait is None else gait
        series = gait[:, TG_ACTION_DIM:].view(-1, 2, 2, 3)  # (E, front/rear, hip/knee, c/cos/sin)
        series = series.repeat_interleave(2, dim=1)  # legs FR, FL, RR, RL
        value = (
            series[..., 0]
            + series[..., 1] * torch.cos(psi)[..., None]
            + series[..., 2] * torch.sin(psi)[..., None]
        )
        residual = torch.zeros(psi.shape[0], 4, 3, device=psi.device)
        residual[:, :, 1:] = value
        return residual.view(-1, 12)

    def action_for_gait(self, gait: torch.Tensor, dt: float) -> torch.Tensor:
        """The action that gives in the next :meth:`step` the targets of gait program ``gait`` at zero action.

        With this PMTG's own program as the zero action, the step's targets from the returned
        action equal those that ``gait`` as the program would give from a zero action (both clip
        the same sums); so an open-loop program over the gait (a leap program) reads as a sequence
        of policy actions. The returned action may lie outside [-1, 1] where ``gait`` is far from
        this PMTG's program.

        Args:
            gait: Gait programs, ``(num_envs, GAIT_DIM)``.
            dt: Time step of the policy [s] (the phase advance the residuals are evaluated after).

        Returns:
            Actions, ``(num_envs, 15)``.
        """
        base = self.gait if self.gait is not None else torch.zeros_like(gait)
        tg = gait[:, :TG_ACTION_DIM]
        frequency, _, _ = self.tg_parameters(tg.clamp(-1.0, 1.0))
        r = self.config.swing_stance_ratio
        k = torch.where(self.phase < math.pi, (r + 1.0) / (2.0 * r), (r + 1.0) / 2.0)
        phase = torch.remainder(self.phase + 2.0 * math.pi * frequency * k * dt, 2.0 * math.pi)
        psi = torch.remainder(phase[:, None] + self._offsets[None, :], 2.0 * math.pi)
        residual = self._gait_residuals(psi, gait) - self._gait_residuals(psi, base)
        return torch.cat((tg - base[:, :TG_ACTION_DIM], residual), dim=1)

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
        residual = action[:, TG_ACTION_DIM:]
        if self.gait is not None:
            tg_gait = torch.nn.functional.pad(self.gait[:, :TG_ACTION_DIM], (0, ACTION_DIM - TG_ACTION_DIM))
            action = (action + tg_gait).clamp(-1.0, 1.0)
        frequency, amplitude, height = self.tg_parameters(action)
        r = self.config.swing_stance_ratio
        k = torch.where(self.phase < math.pi, (r + 1.0) / (2.0 * r), (r + 1.0) / 2.0)
        self.phase.copy_(torch.remainder(self.phase + 2.0 * math.pi * frequency * k * dt, 2.0 * math.pi))

        psi = torch.remainder(self.phase[:, None] + self._offsets[None, :], 2.0 * math.pi)  # (E, 4)
        lift = torch.where(psi < math.pi, -0.02, 0.9)
        swing = amplitude[:, None] * 0.5 * torch.cos(psi)
        extend = height[:, None] + amplitude[:, None] * lift * torch.sin(psi)
        if self.gait is not None:
            residual = (residual + self._gait_residuals(psi)).clamp(-1.0, 1.0)
        targets = self._stand.expand(action.shape[0], 4, 3).clone()
        targets[:, :, 1] += -swing - 0.5 * extend
        targets[:, :, 2] += extend
        targets = targets.view(-1, 12) + self.config.residual * residual
        torch.clamp(targets, self._lower, self._upper, out=out)

    def observation(self) -> torch.Tensor:
        """TG state ``((cos phi + 1)/2, (sin phi + 1)/2)``, shape ``(num_envs, 2)``."""
        return torch.stack(((torch.cos(self.phase) + 1.0) * 0.5, (torch.sin(self.phase) + 1.0) * 0.5), dim=1)
