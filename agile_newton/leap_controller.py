"""Leap programs run batched in torch: :class:`LeapController`, one program per env over a base gait.

What a program is, its family and the layout of its numbers are in :mod:`agile_newton.leap_program`,
whose docstring tells what a program does in a step (the spline, the phase sync, the attitude
feedback, the landing reset). The controller runs the programs in an env
(:meth:`~agile_newton.env.MentorEnv.use_leap`) or in a search
(:class:`~agile_newton.search.leap_runner.LeapRunner`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch

from .action_layout import GAIT_DIM, GAIT_LAYOUT, TG_ACTION_DIM
from .leap_program import KNOT_DIM, LeapFamily, feedback_map, unit_to_range

if TYPE_CHECKING:
    from .pmtg import PMTG
    from .sensors import SensorView

SPEED_SMOOTHING = 0.2
"""Weight of each step's forward speed in the phase sync's smoothed speed (a time constant of
about five policy steps)."""
MIN_FLIGHT_STEPS = 3
"""Policy steps with no foot in contact after the trigger that make a flight, after which a front
foot's touchdown is the landing (:attr:`~agile_newton.leap_program.LeapFamily.landing_reset`)."""
LANDING_MARGIN = 0.1
"""How far past the near edge a front foot's touchdown has to be to count as the landing [m]
(:attr:`~agile_newton.leap_program.LeapFamily.landing_reset`), beside being past the far edge's
bound: not the edge's corner."""
FRONT_FEET = (0, 1)
"""Indices of the front feet (FR, FL) among a contact reading's four."""
SPEED_ERROR_LIMIT = 1.0
"""Largest speed error the speed feedback acts on [m/s]: a start from rest is not a slow run-up."""
MIN_SYNC_SPEED = 0.3
"""Speed below which the phase sync takes this speed for the time to the trigger point [m/s]."""
_CONST_INDEX = [
    GAIT_LAYOUT.index(f"{pair}_{joint}_c") for pair in ("front", "rear") for joint in ("hip", "knee")
]
_SERIES_INDEX = [
    GAIT_LAYOUT.index(f"{pair}_{joint}_{term}")
    for pair in ("front", "rear")
    for joint in ("hip", "knee")
    for term in ("cos", "sin")
]


class LeapController:
    """Per-env leap programs over a base gait program, batched in torch.

    Args:
        family: The program family.
        base_gait: The base gait program, :data:`~agile_newton.pmtg.GAIT_DIM` numbers.
        programs: One program per env, ``(num_envs, family.dim)`` in [-1, 1].
        dt: Policy step [s].
        device: Torch device.
        frequency_range: The PMTG's frequency range [Hz] (the phase sync's unit of the frequency
            action).
    """

    def __init__(
        self,
        family: LeapFamily,
        base_gait,
        programs,
        *,
        dt: float,
        device: torch.device,
        frequency_range: tuple[float, float] = (1.5, 4.5),
    ):
        base = torch.as_tensor(np.asarray(base_gait, dtype=np.float32), device=device)
        if base.shape != (GAIT_DIM,):
            raise ValueError(f"base_gait takes {GAIT_DIM} numbers, got {tuple(base.shape)}")
        decoded = family.decode(programs)
        num_envs = decoded["trigger_distance"].shape[0]
        self.family = family
        self.dt = dt
        self.device = device
        self.base = base
        self.trigger_distance = torch.as_tensor(
            decoded["trigger_distance"], dtype=torch.float32, device=device
        )
        """Trunk distance to the near edge that starts each env's program [m], ``(E,)``."""
        self.knot_spacing = torch.as_tensor(decoded["knot_spacing"], dtype=torch.float32, device=device)
        """Knot spacing per env [s], ``(E,)``."""
        approach = torch.zeros(num_envs, KNOT_DIM, device=device)
        approach[:, :TG_ACTION_DIM] = torch.as_tensor(decoded["approach"], dtype=torch.float32, device=device)
        self.approach = approach
        """Delta before the trigger and at program time 0, ``(E, KNOT_DIM)``."""
        knots = torch.as_tensor(decoded["knots"], dtype=torch.float32, device=device)
        zero = torch.zeros(num_envs, 1, KNOT_DIM, device=device)
        self._values = torch.cat((approach[:, None], knots, zero), dim=1)  # (E, K + 2, KNOT_DIM)
        self.trigger_step = torch.full((num_envs,), -1, dtype=torch.int64, device=device)
        """Policy step after which each env's program started, -1 before its trigger."""
        self.fired_phase = torch.full((num_envs,), math.nan, device=device)
        """Gait phase of each env at its trigger [rad] (NaN before it, or when no phase was observed)."""
        self.trigger_phase = (
            torch.as_tensor(decoded["trigger_phase"], dtype=torch.float32, device=device)
            if family.phase_sync
            else None
        )
        """Trigger phase of each env's program [rad], ``(E,)``; ``None`` without the phase sync."""
        self.landing_phase = (
            torch.as_tensor(decoded["landing_phase"], dtype=torch.float32, device=device)
            if family.landing_reset
            else None
        )
        """Landing phase of each env's program [rad], ``(E,)``; ``None`` without the landing reset."""
        self.landed = torch.zeros(num_envs, dtype=torch.bool, device=device)
        """Whether each env's program has landed: a front foot touched down after a flight after its
        trigger."""
        self.landed_phase = torch.full((num_envs,), math.nan, device=device)
        """Gait phase of each env at its landing [rad], before a landing reset (NaN before it, or when
        no phase was observed)."""
        self._landing = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self._flight_steps = torch.zeros(num_envs, dtype=torch.int64, device=device)
        self._flown = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self.feedback_gains = (
            torch.as_tensor(decoded["feedback"], dtype=torch.float32, device=device)
            if family.attitude_feedback
            else None
        )
        """Attitude feedback gains of each env's program, ``(E, T)``
        (:attr:`~agile_newton.leap_program.LeapFamily.feedback_terms`); ``None`` without the feedback."""
        speed = {
            key: torch.as_tensor(decoded[key], dtype=torch.float32, device=device)
            for key in ("speed_reference", "speed_trigger", "speed_gains")
            if family.speed_feedback
        }
        self.speed_reference = speed.get("speed_reference")
        """Reference speed of each env's speed feedback [m/s], ``(E,)``; ``None`` without it."""
        self.speed_trigger = speed.get("speed_trigger")
        """Trigger distance's gain on the speed error per env [m per m/s], ``(E,)``; ``None`` without it."""
        self.speed_gains = speed.get("speed_gains")
        """The delta's gains on the speed error per env, ``(E, KNOT_DIM)`` [action units per m/s];
        ``None`` without the speed feedback."""
        self._trigger_speed = torch.zeros(num_envs, device=device)
        signal, pattern = feedback_map(family.feedback_terms)
        self._signal = torch.tensor(signal, device=device)
        self._pattern = torch.as_tensor(pattern, dtype=torch.float32, device=device)
        self.frequency_range = frequency_range
        self.step_count = 0
        self._phase = torch.zeros(num_envs, device=device)
        self._speed = torch.zeros(num_envs, device=device)
        self._to_trigger = torch.full((num_envs,), math.inf, device=device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Start the episodes of the envs in ``mask`` (default: all, and the step count) again."""
        if mask is None:
            self.step_count = 0
            mask = torch.ones_like(self.trigger_step, dtype=torch.bool)
        self.trigger_step.masked_fill_(mask, -1)
        self.fired_phase.masked_fill_(mask, math.nan)
        self._unland(mask)
        self._speed.masked_fill_(mask, 0.0)
        self._trigger_speed.masked_fill_(mask, 0.0)
        self._to_trigger.masked_fill_(mask, math.inf)

    def _unland(self, mask: torch.Tensor) -> None:
        self.landed.masked_fill_(mask, False)
        self.landed_phase.masked_fill_(mask, math.nan)
        self._landing.masked_fill_(mask, False)
        self._flight_steps.masked_fill_(mask, 0)
        self._flown.masked_fill_(mask, False)

    RUN_UP_WIDTH = 3
    """Floats of :meth:`run_up_state` per env."""

    def run_up_state(self) -> torch.Tensor:
        """What the run-up carries from step to step before the trigger, ``(E, RUN_UP_WIDTH)``.

        The smoothed speed [m/s], the last observed phase [rad] and the distance to the trigger
        point [m], per env.
        """
        return torch.stack((self._speed, self._phase, self._to_trigger), dim=1)

    def start_run_up(self, mask: torch.Tensor, state: torch.Tensor) -> None:
        """Start the envs in ``mask`` in a run-up of :meth:`run_up_state` ``state``, their trigger unfired."""
        self.trigger_step.masked_fill_(mask, -1)
        self.fired_phase.masked_fill_(mask, math.nan)
        self._unland(mask)
        for value, column in zip((self._speed, self._phase, self._to_trigger), state.unbind(1), strict=True):
            value.copy_(torch.where(mask, column, value))

    @property
    def duration(self) -> torch.Tensor:
        """Program time after which each env's delta is zero again, ``(K + 1) T`` [s], ``(E,)``."""
        return (self.family.knot_count + 1) * self.knot_spacing

    def observe(
        self,
        edge_distance: torch.Tensor,
        *,
        phase: torch.Tensor | None = None,
        speed: torch.Tensor | None = None,
        contact: torch.Tensor | None = None,
        feet: torch.Tensor | None = None,
        far_edge_distance: torch.Tensor | None = None,
    ) -> None:
        """Count one policy step: fire the triggers now in reach, mark the landings now made.

        A trigger fires in the envs whose near edge is now within their trigger distance ahead; a
        landing is the first step after an env's trigger, and after a flight of at least
        :data:`MIN_FLIGHT_STEPS` steps with no foot in contact since it, in which a front foot is in
        contact past the far edge's bound and at least :data:`LANDING_MARGIN` past the near edge.

        Args:
            edge_distance: Distance from the trunk ahead to the near edge after the step [m], ``(E,)``
                (inf while none is known).
            phase: Gait phase after the step [rad], ``(E,)`` (:attr:`agile_newton.pmtg.PMTG.phase`);
                recorded at the trigger and at the landing. The phase sync and the landing reset
                need it.
            speed: Trunk forward speed after the step [m/s], ``(E,)``. The phase sync needs it.
            contact: Which feet (FR, FL, RR, RL) are in contact after the step, ``(E, 4)`` bool
                (:attr:`agile_newton.sensors.SensorView.foot_contact`). The landing reset needs it.
            feet: Each foot's position ahead of the trunk after the step [m], ``(E, 4)`` (the ``x`` of
                :attr:`agile_newton.sensors.SensorView.foot_positions`). The landing reset needs it.
            far_edge_distance: Distance from the trunk ahead to the far edge, or a bound on it from below,
                after the step [m], ``(E,)``. The landing reset needs it.

        Raises:
            ValueError: The family has the phase sync and ``phase`` or ``speed`` is missing, or
                the landing reset and ``phase``, ``contact``, ``feet`` or ``far_edge_distance`` is missing.
        """
        landing_inputs = (phase, contact, feet, far_edge_distance)
        if self.trigger_phase is not None and (phase is None or speed is None):
            raise ValueError("a program with the phase sync needs the phase and the speed")
        if self.landing_phase is not None and any(v is None for v in landing_inputs):
            raise ValueError(
                "a program with the landing reset needs the phase, the foot contacts, the feet and the far"
                " edge"
            )
        if all(v is not None for v in landing_inputs[1:]):  # a landing: after a flight after a trigger
            fired = self.trigger_step >= 0
            front = list(FRONT_FEET)
            ahead = torch.maximum(far_edge_distance, edge_distance + LANDING_MARGIN)
            past = feet[:, front] >= ahead[:, None]
            self._landing = fired & ~self.landed & self._flown & (contact[:, front] & past).any(dim=1)
            self.landed |= self._landing
            if phase is not None:
                self.landed_phase = torch.where(self._landing, phase, self.landed_phase)
            airborne = fired & ~contact.any(dim=1)
            self._flight_steps = torch.where(airborne, self._flight_steps + 1, 0)
            self._flown |= self._flight_steps >= MIN_FLIGHT_STEPS
        self.step_count += 1
        fire = (self.trigger_step < 0) & (edge_distance <= self.effective_trigger_distance())
        self.trigger_step = torch.where(fire, self.step_count, self.trigger_step)
        self._trigger_speed = torch.where(fire, self._speed, self._trigger_speed)
        if phase is not None:
            self.fired_phase = torch.where(fire, phase, self.fired_phase)
            self._phase = phase.clone()
        if speed is not None:
            self._speed += SPEED_SMOOTHING * (torch.nan_to_num(speed) - self._speed)
        self._to_trigger = edge_distance - self.effective_trigger_distance()

    def speed_error(self) -> torch.Tensor | None:
        """The speed feedback's error ``v_r - v`` [m/s], ``(E,)``; ``None`` without the speed feedback.

        Live before an env's trigger, frozen at its value at the trigger after it; clipped to
        :data:`SPEED_ERROR_LIMIT`.
        """
        if self.speed_reference is None:
            return None
        speed = torch.where(self.trigger_step >= 0, self._trigger_speed, self._speed)
        return (self.speed_reference - speed).clamp(-SPEED_ERROR_LIMIT, SPEED_ERROR_LIMIT)

    def effective_trigger_distance(self) -> torch.Tensor:
        """Trigger distance of each env now [m], ``(E,)``.

        The program's, less the speed feedback's gain times the speed error (not below zero).
        """
        error = self.speed_error()
        if error is None:
            return self.trigger_distance
        return (self.trigger_distance - self.speed_trigger * error).clamp(min=0.0)

    def act(self, pmtg: PMTG, action: torch.Tensor, view: SensorView) -> torch.Tensor:
        """A leap step's first half, before the physics: the action the PMTG executes.

        Sets ``pmtg``'s gait program to the next step's (:meth:`gait`) and returns ``action``
        ``(E, ACTION_DIM)`` plus the attitude feedback from the IMU of ``view`` (:meth:`add_feedback`),
        clipped to an action's range [-1, 1].
        """
        pmtg.set_gait(self.gait())
        return self.add_feedback(action, view.imu).clamp(-1.0, 1.0)

    def sense(
        self,
        view: SensorView,
        phase: torch.Tensor,
        *,
        edge_distance: torch.Tensor | None = None,
        far_edge_distance: torch.Tensor | None = None,
    ) -> None:
        """A leap step's second half, after the physics: :meth:`observe` the ``view``, then the landing reset.

        Args:
            view: The sensors after the step: the speed, the feet's contacts and positions are read.
            phase: The PMTG's gait phase [rad], ``(E,)`` (the TG state ``view.tg_phase`` copies),
                set in place to the landing phase where a landing was made (:meth:`reset_landing_phase`).
            edge_distance: Distance ahead to the near edge the programs read [m], ``(E,)``; default
                the LiDAR's, ``view.edge_distance``.
            far_edge_distance: Distance ahead to the far edge [m], ``(E,)``; default the LiDAR's,
                ``view.far_edge_distance``.
        """
        self.observe(
            view.edge_distance if edge_distance is None else edge_distance,
            phase=phase,
            speed=view.speed,
            contact=view.foot_contact,
            feet=view.foot_positions[..., 0],
            far_edge_distance=view.far_edge_distance if far_edge_distance is None else far_edge_distance,
        )
        self.reset_landing_phase(phase)

    def reset_landing_phase(self, phase: torch.Tensor) -> None:
        """Set the PMTG's ``phase`` (``(E,)`` [rad], in place) to the landing phase where a landing was made.

        The envs that landed in the step :meth:`observe` saw last; nothing without the landing reset.
        """
        if self.landing_phase is not None:
            phase.copy_(torch.where(self._landing, self.landing_phase, phase))

    def program_time(self) -> torch.Tensor:
        """Program time of the next step's delta [s], ``(E,)``; negative before the trigger."""
        steps = torch.where(self.trigger_step >= 0, self.step_count - self.trigger_step, -1)
        return steps.float() * self.dt

    def delta(self) -> torch.Tensor:
        """The next step's delta, ``(E, KNOT_DIM)`` (see :mod:`agile_newton.leap_program`)."""
        t = self.program_time()
        u = (t / self.knot_spacing).clamp(min=0.0)
        last = self.family.knot_count + 1
        index = u.floor().clamp(max=last - 1).long()
        frac = (u - index.float()).clamp(0.0, 1.0)[:, None]
        rows = torch.arange(len(t), device=self.device)
        value = self._values[rows, index] * (1.0 - frac) + self._values[rows, index + 1] * frac
        approach = self.approach
        error = self.speed_error()
        if error is not None:  # on the run-up and through the program; the base gait after it
            correction = error[:, None] * self.speed_gains
            approach = approach + correction
            value = value + correction
        value = torch.where((u >= last)[:, None], torch.zeros_like(value), value)
        if self.trigger_phase is not None:
            approach = approach.clone()
            approach[:, 0] += self.sync_offset(approach[:, 0])
        return torch.where((t < 0.0)[:, None], approach, value)

    def sync_offset(self, approach_frequency: torch.Tensor | None = None) -> torch.Tensor:
        """The phase sync's frequency offset of the next step [action units], ``(E,)``.

        Over the base gait's frequency plus ``approach_frequency`` [action units], ``(E,)`` (default:
        the program's approach offset). The offset ``df`` [Hz] nearest to ``sync_bias`` (at most
        ``sync_max_offset``, and within the frequency range) with which the phase reaches the
        trigger phase, modulo a cycle, in the time the trunk needs to the trigger point at its
        smoothed speed; with none in reach, the offset that comes nearest, clipped. Zero before the
        first observation.
        """
        lo, hi = self.frequency_range
        if approach_frequency is None:
            approach_frequency = self.approach[:, 0]
        f = unit_to_range((self.base[0] + approach_frequency).clamp(-1.0, 1.0), self.frequency_range)
        tau = (self._to_trigger.clamp(min=0.0) / self._speed.clamp(min=MIN_SYNC_SPEED)).clamp(min=self.dt)
        error = torch.remainder(
            self.trigger_phase - self._phase - 2.0 * math.pi * f * tau + math.pi, 2.0 * math.pi
        )
        error = error - math.pi  # [-pi, pi)
        cycles = torch.tensor([0.0, -1.0, 1.0], device=self.device)
        offsets = (error[:, None] + 2.0 * math.pi * cycles) / (2.0 * math.pi * tau[:, None])  # [Hz]
        m = self.family.sync_max_offset
        low = (torch.clamp(f - m, min=lo) - f)[:, None]
        high = (torch.clamp(f + m, max=hi) - f)[:, None]
        clipped = torch.maximum(torch.minimum(offsets, high), low)
        # the cycle whose offset is in reach (or, with none, the least out of reach), then the one
        # nearest to the bias
        cost = 1e3 * (offsets - clipped).abs() + (offsets - self.family.sync_bias).abs()
        chosen = clipped.gather(1, cost.argmin(1, keepdim=True))[:, 0]
        chosen = torch.where(torch.isfinite(self._to_trigger), chosen, torch.zeros_like(chosen))
        return 2.0 * chosen / (hi - lo)

    def feedback(self, imu: torch.Tensor) -> torch.Tensor | None:
        """The attitude feedback's offsets of the next step's action, ``(E, ACTION_DIM)`` [action units].

        Zero on the TG actions; on the joint residuals (legs FR, FL, RR, RL; abduction, hip, knee)
        the sum over the terms (:attr:`~agile_newton.leap_program.LeapFamily.feedback_terms`) of gain
        times signal (roll ``r``, pitch ``p``, or their rates) on the term's joint of its legs, with
        the legs' signs. With the default terms and gains ``g``: every abduction ``g0 r + g1 dr``;
        every knee ``s (g2 r + g3 dr)``, ``s`` the leg's side
        (:data:`~agile_newton.leap_program.RIGHT_SIDE`); the front hips ``g4 p + g5 dp`` and the rear
        hips ``g6 p + g7 dp``. The offsets add to the policy's action, and the sum is clipped to
        [-1, 1] as an action is.

        Args:
            imu: The IMU part of the observation the step acts on, ``(E, 5)``: roll, pitch [rad],
                roll rate, pitch rate, yaw rate [rad/s] (:data:`agile_newton.env.OBS_LAYOUT`).

        Returns:
            The offsets, or ``None`` for a family without the feedback.
        """
        if self.feedback_gains is None:
            return None
        g = self.feedback_gains
        offset = (g * imu[:, self._signal]) @ self._pattern  # (E, 12)
        tg = torch.zeros(len(g), TG_ACTION_DIM, device=self.device)
        return torch.cat((tg, offset), dim=1)

    def add_feedback(self, action: torch.Tensor, imu: torch.Tensor) -> torch.Tensor:
        """``action`` ``(E, ACTION_DIM)`` plus :meth:`feedback`'s offsets from ``imu`` (or as it is)."""
        feedback = self.feedback(imu)
        return action if feedback is None else action + feedback

    def gait(self) -> torch.Tensor:
        """The next step's gait program per env, base plus delta, ``(E, GAIT_DIM)``."""
        d = self.delta()
        gait = self.base.expand(d.shape[0], GAIT_DIM).clone()
        gait[:, :TG_ACTION_DIM] += d[:, :TG_ACTION_DIM]
        gait[:, _CONST_INDEX] += d[:, TG_ACTION_DIM : TG_ACTION_DIM + 4]
        scale = (1.0 + d[:, -1:]).clamp(0.0, 1.0)
        gait[:, _SERIES_INDEX] *= scale
        return gait
