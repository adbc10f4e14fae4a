"""Leap programs: open-loop modulations of a gait program over a gap, timed on the distance to its edge.

A leap program runs on top of a gait program (:attr:`agile_newton.pmtg.PMTGConfig.gait`, the
*base*): in every policy step it sets each env's gait program (:meth:`agile_newton.pmtg.PMTG.set_gait`)
to the base plus a delta; the action stays zero in a search (``train.leap_search``) and adds to the
program under a policy (:class:`LeapPrior`). The delta has
:data:`KNOT_DIM` numbers (:data:`KNOT_LAYOUT`): offsets of the TG actions ``(f, I, h)``, offsets
of the constant term of the hip and the knee residual series of the front pair (FR, FL) and of
the rear pair (RR, RL), and a scale of the base's phase-locked residual terms (the ``cos`` and
``sin`` coefficients of every series), ``m = clip(1 + s, 0, 1)``: ``s = -1`` takes the gait's
phase-locked residuals out, so that with ``I`` at 0 the targets do not depend on the gait phase.
All numbers are in action units; :class:`~agile_newton.pmtg.PMTG` clips the sums to [-1, 1].

The delta over time is a piecewise-linear spline, timed on the distance to the gap's near edge:

* before the trigger: the *approach* offsets of ``(f, I, h)`` (the run-up's gait);
* the trigger: the first policy step after which the near edge lies within ``trigger_distance``
  ahead of the trunk (``D <= d``, ``D`` the edge's distance ahead the controller reads); the next
  step's delta is at program time ``t = 0``;
* from ``t = 0``: the approach offsets at ``t = 0``, knot ``k`` at ``t = (k + 1) T``
  (``k = 0 .. K - 1``, ``T`` the knot spacing), zero (the base gait again) at ``(K + 1) T``,
  linear in between, zero after.

**Phase sync** (:attr:`LeapFamily.phase_sync`, off by default). Timed on the distance alone, a
program meets the legs in whatever phase of the stride they are in when the trunk reaches the
trigger distance, and over perturbed starts that phase is spread over the whole cycle. With the
sync on, the program has one more number, the *trigger phase* ``phi*``: before the trigger, each
policy step predicts the time ``tau = D / v`` the trunk needs for the distance ``D`` left to the
trigger point at its smoothed forward speed ``v`` (the leg odometry's), and offsets the gait frequency by the least
``df`` (at most :attr:`LeapFamily.sync_max_offset`, within the PMTG's frequency range) for which
the phase, advancing at ``f + df``, reaches ``phi*`` (modulo a cycle) after ``tau``; with
:attr:`LeapFamily.sync_bias`, the ``df`` nearest to that bias instead. Recomputed
every step, this is a feedback law on the stride: the trunk reaches the trigger point near the
trigger phase.

**Attitude feedback** (:attr:`LeapFamily.attitude_feedback`, off by default). The spline is open
loop: it lands the trunk however the run-up brought it to the edge, and what it cannot correct
rolls it over. With the feedback on, the program has more numbers (:attr:`LeapFamily.feedback_terms`),
the gains of a linear law on the trunk's attitude in the policy's IMU observation, whose offsets
add to the action's joint residuals in every step of the episode (:meth:`LeapController.feedback`).
By default (:data:`FEEDBACK_LAYOUT`, eight gains): the abduction of every leg and the knees, right
against left, on the roll and the roll rate; the hips of the front pair and of the rear pair on the
pitch and the pitch rate. :data:`FEEDBACK_TERMS` names the others, such as each pair's knees on the
pitch. Zero gains change nothing.

**Landing reset** (:attr:`LeapFamily.landing_reset`, off by default). Timed from the trigger, the
spline and the gait after it meet the landing in whatever phase of the stride the flight's length
brings: over the positions of a gap or a hurdle the touchdown spreads over a good part of a cycle,
and the landings in some phases end in a fall. With the reset on, the program has one more number,
the *landing phase* ``phi_l``: at the landing, a front foot's touchdown after a flight that followed
the trigger (the first policy step after the trigger, and after at least :data:`MIN_FLIGHT_STEPS`
steps with no foot in contact, in which a front foot's force sensor reads contact,
:attr:`agile_newton.sensors.SensorView.foot_contact`, with that foot past the far edge's bound from
below, the farthest hole the LiDAR saw, and at least :data:`LANDING_MARGIN` past the near edge: not
the near edge's corner that a front foot may brush at the takeoff, nor the hurdle's top short of the
holes behind it), the gait phase is set to ``phi_l``
(:meth:`LeapController.reset_landing_phase`), once per episode, so that the stride after the
landing starts from the same phase wherever the robot lands.

**Inputs.** :meth:`LeapController.act` and :meth:`LeapController.sense` read a
:class:`~agile_newton.sensors.SensorView`, what the robot's sensors give: the IMU for the feedback,
the leg odometry's speed for the sync, the feet's contacts for the landing, and the edge's distance
ahead of the trunk for the trigger (the LiDAR's; where the mentor is observed and the program does
not read only the LiDAR's edge, the env hands it the course's instead).

A program is a vector ``theta`` in [-1, 1]^D (:attr:`LeapFamily.dim`), decoded by
:meth:`LeapFamily.decode`: the trigger distance and the knot spacing (affine maps of their
ranges), the approach offsets (``approach_scale * theta``), the knots (``knot_scale *
theta``), with the sync the trigger phase (``pi (theta + 1)``), with the landing reset the landing
phase (likewise) and with the feedback its gains
(:attr:`LeapFamily.feedback_scale` ``* theta``).
``theta = 0`` triggers at the middle of the trigger range and changes nothing: the base gait.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
import torch

from .action_layout import GAIT_DIM, GAIT_LAYOUT, TG_ACTION_DIM

if TYPE_CHECKING:
    from .pmtg import PMTG
    from .sensors import SensorView

KNOT_LAYOUT: tuple[str, ...] = (
    "frequency",
    "amplitude",
    "height",
    "front_hip",
    "front_knee",
    "rear_hip",
    "rear_knee",
    "series_scale",
)
"""Names of a knot's numbers, in order (see the module docstring)."""
KNOT_DIM = len(KNOT_LAYOUT)
HEADER_LAYOUT: tuple[str, ...] = (
    "trigger_distance",
    "knot_spacing",
    "approach_frequency",
    "approach_amplitude",
    "approach_height",
)
"""Names of a program's first numbers, before its knots."""
SYNC_LAYOUT: tuple[str, ...] = ("trigger_phase",)
"""Names of the numbers after the knots of a program with :attr:`LeapFamily.phase_sync`."""
LANDING_LAYOUT: tuple[str, ...] = ("landing_phase",)
"""Names of the numbers after the sync's of a program with :attr:`LeapFamily.landing_reset`."""
RIGHT_SIDE = (1.0, -1.0, 1.0, -1.0)
"""Sign of each leg (FR, FL, RR, RL) in the feedback's offsets on the roll: right legs +1."""
_LEGS = {
    "every": (1.0, 1.0, 1.0, 1.0),
    "side": RIGHT_SIDE,
    "front": (1.0, 1.0, 0.0, 0.0),
    "rear": (0.0, 0.0, 1.0, 1.0),
}
_TERM_SHAPES = {  # a term's angle, the legs it acts on (with their signs) and the joint
    "roll_abduction": ("roll", "every", "abduction"),
    "roll_knee": ("roll", "side", "knee"),
    "pitch_front_hip": ("pitch", "front", "hip"),
    "pitch_rear_hip": ("pitch", "rear", "hip"),
    "pitch_front_knee": ("pitch", "front", "knee"),
    "pitch_rear_knee": ("pitch", "rear", "knee"),
    "roll_hip": ("roll", "side", "hip"),
}
FEEDBACK_TERMS: tuple[str, ...] = tuple(f"{shape}_{kind}" for shape in _TERM_SHAPES for kind in ("p", "d"))
"""Names of the gains an attitude feedback can have (:attr:`LeapFamily.feedback_terms`): the
offset of one joint (abduction, hip or knee) of some legs on the trunk's roll or pitch (``_p``, per
rad) or on its rate (``_d``, per rad/s). ``roll_abduction`` acts on every abduction, ``roll_knee``
and ``roll_hip`` on the knees or hips right against left (:data:`RIGHT_SIDE`), ``pitch_front_*`` and
``pitch_rear_*`` on the hips or knees of one pair; see :meth:`LeapController.feedback`."""
FEEDBACK_LAYOUT: tuple[str, ...] = FEEDBACK_TERMS[:8]
"""The default :attr:`LeapFamily.feedback_terms`: the abductions and the knees on the roll, the hips
of each pair on the pitch."""
SPEED_SMOOTHING = 0.2
"""Weight of each step's forward speed in the phase sync's smoothed speed (a time constant of
about five policy steps)."""
MIN_FLIGHT_STEPS = 3
"""Policy steps with no foot in contact after the trigger that make a flight, after which a front
foot's touchdown is the landing (:attr:`LeapFamily.landing_reset`)."""
LANDING_MARGIN = 0.1
"""How far past the near edge a front foot's touchdown has to be to count as the landing [m]
(:attr:`LeapFamily.landing_reset`), beside being past the far edge's bound: not the edge's corner."""
FRONT_FEET = (0, 1)
"""Indices of the front feet (FR, FL) among a contact reading's four."""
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


def _affine(theta, bounds: tuple[float, float]):
    lo, hi = bounds
    return lo + 0.5 * (theta + 1.0) * (hi - lo)


@dataclasses.dataclass(frozen=True, kw_only=True)
class LeapFamily:
    """The family of leap programs: knot count and the ranges of a program's numbers."""

    knot_count: int = 5
    """Knots K of the spline after the trigger."""
    trigger_distance: tuple[float, float] = (0.1, 1.5)
    """Range of the trunk's distance to the near edge at which the program starts [m]."""
    knot_spacing: tuple[float, float] = (0.03, 0.15)
    """Range of the time between knots T [s]."""
    approach_scale: float = 0.5
    """Largest approach offset of the TG actions [action units]."""
    knot_scale: float = 1.0
    """Largest knot offset [action units]."""
    phase_sync: bool = dataclasses.field(default=False, metadata={"added": True})
    """Correct the gait frequency before the trigger so that the trunk reaches the trigger distance
    at the program's trigger phase (see the module docstring); adds the number ``trigger_phase``."""
    sync_max_offset: float = dataclasses.field(default=1.5, metadata={"added": True})
    """Largest frequency offset of the phase sync [Hz]."""
    sync_bias: float = dataclasses.field(default=0.0, metadata={"added": True})
    """Frequency offset the phase sync prefers [Hz]: of the offsets in reach that bring the trigger
    phase (one per cycle), it takes the nearest to this. Zero: the least offset; negative: slow
    down a stride rather than speed up nearly a whole one."""
    landing_reset: bool = dataclasses.field(default=False, metadata={"added": True})
    """Set the gait phase to the program's landing phase at the landing, a front foot's touchdown
    after a flight that followed the trigger (see the module docstring);
    adds the number ``landing_phase``, after the knots and the sync's."""
    attitude_feedback: bool = dataclasses.field(default=False, metadata={"added": True})
    """Add a linear feedback on the trunk's roll and pitch to the joint residuals (see the module
    docstring); adds the gains of :attr:`feedback_terms`, after the knots and the sync's."""
    feedback_scale: tuple[float, float] = dataclasses.field(default=(2.0, 0.2), metadata={"added": True})
    """Largest feedback gain on an angle [action units / rad] and on a rate [action units / (rad/s)]."""
    feedback_terms: tuple[str, ...] = dataclasses.field(default=FEEDBACK_LAYOUT, metadata={"added": True})
    """The gains of the attitude feedback, in a program's order (names of :data:`FEEDBACK_TERMS`)."""

    def __post_init__(self):
        if self.knot_count < 1:
            raise ValueError(f"knot_count must be >= 1, got {self.knot_count}")
        for name in ("trigger_distance", "knot_spacing"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name} must be 0 <= low <= high, got {lo} {hi}")
        if self.knot_spacing[0] <= 0.0:
            raise ValueError(f"knot_spacing must be positive, got {self.knot_spacing}")
        if self.approach_scale < 0.0 or self.knot_scale < 0.0:
            raise ValueError("approach_scale and knot_scale must be non-negative")
        if not self.sync_max_offset >= 0.0:
            raise ValueError(f"sync_max_offset must be non-negative, got {self.sync_max_offset}")
        if not math.isfinite(self.sync_bias):
            raise ValueError(f"sync_bias must be finite, got {self.sync_bias}")
        if len(self.feedback_scale) != 2 or not all(v >= 0.0 for v in self.feedback_scale):
            raise ValueError(f"feedback_scale must be two non-negative gains, got {self.feedback_scale}")
        unknown = sorted(set(self.feedback_terms) - set(FEEDBACK_TERMS))
        if unknown or len(set(self.feedback_terms)) != len(self.feedback_terms) or not self.feedback_terms:
            terms = list(self.feedback_terms)
            raise ValueError(f"feedback_terms must be distinct names of {list(FEEDBACK_TERMS)}, got {terms}")

    @property
    def dim(self) -> int:
        """Numbers of a program.

        :data:`HEADER_LAYOUT`, ``knot_count`` knots of :data:`KNOT_DIM`, then :data:`SYNC_LAYOUT`
        with :attr:`phase_sync`, :data:`LANDING_LAYOUT` with :attr:`landing_reset` and
        :attr:`feedback_terms` with :attr:`attitude_feedback`.
        """
        return self.feedback_index + (len(self.feedback_terms) if self.attitude_feedback else 0)

    @property
    def sync_index(self) -> int:
        """Index of the trigger phase in a program (with :attr:`phase_sync`): the first after the knots."""
        return len(HEADER_LAYOUT) + self.knot_count * KNOT_DIM

    @property
    def landing_index(self) -> int:
        """Index of the landing phase in a program (with :attr:`landing_reset`): after the sync's number."""
        return self.sync_index + (len(SYNC_LAYOUT) if self.phase_sync else 0)

    @property
    def feedback_index(self) -> int:
        """Index of the first feedback gain in a program (with :attr:`attitude_feedback`)."""
        return self.landing_index + (len(LANDING_LAYOUT) if self.landing_reset else 0)

    def decode(self, theta) -> dict[str, np.ndarray]:
        """Physical values of programs ``theta`` ``(..., dim)`` (clipped to [-1, 1]).

        Returns:
            ``trigger_distance`` [m] and ``knot_spacing`` [s], ``(...)``; ``approach`` ``(..., 3)``
            and ``knots`` ``(..., K, KNOT_DIM)`` [action units]; with :attr:`phase_sync` also
            ``trigger_phase`` [rad], ``(...)``; with :attr:`landing_reset` ``landing_phase`` [rad],
            ``(...)``; with :attr:`attitude_feedback` also
            ``feedback``, the gains ``(..., len(feedback_terms))`` in the order of
            :attr:`feedback_terms` [action units per rad or per rad/s].
        """
        theta = np.clip(np.asarray(theta, dtype=np.float64), -1.0, 1.0)
        if theta.shape[-1] != self.dim:
            raise ValueError(f"a leap program takes {self.dim} numbers, got {theta.shape[-1]}")
        head, tail = len(HEADER_LAYOUT), self.sync_index
        decoded = {
            "trigger_distance": _affine(theta[..., 0], self.trigger_distance),
            "knot_spacing": _affine(theta[..., 1], self.knot_spacing),
            "approach": self.approach_scale * theta[..., 2:head],
            "knots": self.knot_scale
            * theta[..., head:tail].reshape(*theta.shape[:-1], self.knot_count, KNOT_DIM),
        }
        if self.phase_sync:
            decoded["trigger_phase"] = math.pi * (theta[..., tail] + 1.0)
        if self.landing_reset:
            decoded["landing_phase"] = math.pi * (theta[..., self.landing_index] + 1.0)
        if self.attitude_feedback:
            scale = np.array([self.feedback_scale[name.endswith("_d")] for name in self.feedback_terms])
            decoded["feedback"] = scale * theta[..., self.feedback_index :]
        return decoded

    def layout(self) -> list[str]:
        """Names of a program's numbers, in order."""
        knots = [f"knot{k}_{name}" for k in range(self.knot_count) for name in KNOT_LAYOUT]
        sync = SYNC_LAYOUT if self.phase_sync else ()
        landing = LANDING_LAYOUT if self.landing_reset else ()
        feedback = self.feedback_terms if self.attitude_feedback else ()
        return [*HEADER_LAYOUT, *knots, *sync, *landing, *feedback]


@dataclasses.dataclass(frozen=True, kw_only=True)
class LeapPrior:
    """One leap program run under a policy (:attr:`agile_newton.pmtg.PMTGConfig.leap`).

    :class:`~agile_newton.env.MentorEnv` drives a :class:`LeapController` of this program in every
    env over the PMTG's gait program, and the policy's action adds to it: a zero action runs the
    program, and a policy learns residuals over the leap. ``theta = ()`` (the default): none.
    """

    family: LeapFamily = LeapFamily()
    """The program's family."""
    theta: tuple[float, ...] = ()
    """The program, ``family.dim`` numbers in [-1, 1]; empty for none."""
    lidar_edge: bool = dataclasses.field(default=False, metadata={"added": True})
    """Time the program on the near edge located with the LiDAR in every step. Off (the
    default), it reads the course's edge where the mentor observation is given and the LiDAR's
    only where the mentor is dropped. On, a program searched on the LiDAR's edge
    (``train.leap_search --lidar-edge``) runs under the policy as it was searched, in every stage."""

    def __post_init__(self):
        if self.theta:
            if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in self.theta):
                raise ValueError("a leap program's numbers must be finite and in [-1, 1]")
            self.family.decode(self.theta)  # its length


def with_phase_sync(family: LeapFamily, theta, trigger_phase: float) -> tuple[LeapFamily, np.ndarray]:
    """``family`` with the phase sync on, and program ``theta`` with its trigger phase set.

    A program of a family without the sync keeps its other numbers and gains the trigger phase.

    Args:
        family: The program's family.
        theta: The program, ``(family.dim,)``.
        trigger_phase: Trigger phase [rad], in [0, 2 pi].
    """
    return _with_phase(family, theta, "phase_sync", "sync_index", trigger_phase, what="trigger phase")


def with_landing_reset(family: LeapFamily, theta, landing_phase: float) -> tuple[LeapFamily, np.ndarray]:
    """``family`` with the landing reset on, and program ``theta`` with its landing phase set.

    A program of a family without the reset keeps its other numbers and gains the landing phase.

    Args:
        family: The program's family.
        theta: The program, ``(family.dim,)``.
        landing_phase: Landing phase [rad], in [0, 2 pi].
    """
    return _with_phase(family, theta, "landing_reset", "landing_index", landing_phase, what="landing phase")


def _with_phase(
    family: LeapFamily, theta, switch: str, index: str, phase: float, *, what: str
) -> tuple[LeapFamily, np.ndarray]:
    """``family`` with its option ``switch`` on, and ``theta`` with ``phase`` at ``family.<index>``."""
    if not 0.0 <= phase <= 2.0 * math.pi:
        raise ValueError(f"the {what} must be in [0, 2 pi] rad, got {phase}")
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (family.dim,):
        raise ValueError(f"a program of this family takes {family.dim} numbers, got {theta.shape}")
    number = phase / math.pi - 1.0
    if getattr(family, switch):
        theta = theta.copy()
        theta[getattr(family, index)] = number
        return family, theta
    return dataclasses.replace(family, **{switch: True}), np.insert(theta, getattr(family, index), number)


def with_frequency_scale(family: LeapFamily, theta, factor: float) -> np.ndarray:
    """Program ``theta`` with its frequency offsets, the approach's and every knot's, times ``factor``.

    A frequency offset adds to the gait's frequency number in action units, so in a PMTG
    frequency range ``factor`` times as wide (:attr:`agile_newton.pmtg.PMTGConfig.frequency`) the
    scaled program offsets the gait by the same hertz as before.

    Raises:
        ValueError: ``theta`` is not a program of ``family``, or a scaled number leaves [-1, 1].
    """
    theta = np.array(theta, dtype=np.float64)
    if theta.shape != (family.dim,):
        raise ValueError(f"a program of this family takes {family.dim} numbers, got {theta.shape}")
    names = ("approach_frequency", *(f"knot{k}_frequency" for k in range(family.knot_count)))
    index = [family.layout().index(name) for name in names]
    theta[index] *= factor
    if not np.all(np.abs(theta[index]) <= 1.0):
        raise ValueError(f"the program's frequency offsets leave [-1, 1] when scaled by {factor:g}")
    return theta


def with_attitude_feedback(
    family: LeapFamily, theta, terms: tuple[str, ...] = FEEDBACK_LAYOUT
) -> tuple[LeapFamily, np.ndarray]:
    """``family`` with the attitude feedback on and every gain of ``terms``, and program ``theta``.

    A program keeps the gains it has, in their order; the terms it lacks follow them at zero gain,
    which runs it unchanged.

    Args:
        family: The program's family.
        theta: The program, ``(family.dim,)``.
        terms: Names of :data:`FEEDBACK_TERMS` the feedback is to have.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (family.dim,):
        raise ValueError(f"a program of this family takes {family.dim} numbers, got {theta.shape}")
    have = family.feedback_terms if family.attitude_feedback else ()
    added = tuple(name for name in dict.fromkeys(terms) if name not in have)
    fed = dataclasses.replace(family, attitude_feedback=True, feedback_terms=(*have, *added))
    return fed, np.append(theta, np.zeros(len(added)))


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
        """Whether each env's program has landed: a front foot touched down after a flight after its trigger."""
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
        """Attitude feedback gains of each env's program, ``(E, T)`` (:attr:`LeapFamily.feedback_terms`);
        ``None`` without the feedback."""
        signal, pattern = _feedback_map(family.feedback_terms)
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
            raise ValueError("a program with the landing reset needs the phase, the foot contacts, the feet and the far edge")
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
        fire = (self.trigger_step < 0) & (edge_distance <= self.trigger_distance)
        self.trigger_step = torch.where(fire, self.step_count, self.trigger_step)
        if phase is not None:
            self.fired_phase = torch.where(fire, phase, self.fired_phase)
            self._phase = phase.clone()
        if speed is not None:
            self._speed += SPEED_SMOOTHING * (torch.nan_to_num(speed) - self._speed)
        self._to_trigger = edge_distance - self.trigger_distance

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
        """The next step's delta, ``(E, KNOT_DIM)`` (see the module docstring)."""
        t = self.program_time()
        u = (t / self.knot_spacing).clamp(min=0.0)
        last = self.family.knot_count + 1
        index = u.floor().clamp(max=last - 1).long()
        frac = (u - index.float()).clamp(0.0, 1.0)[:, None]
        rows = torch.arange(len(t), device=self.device)
        value = self._values[rows, index] * (1.0 - frac) + self._values[rows, index + 1] * frac
        value = torch.where((u >= last)[:, None], torch.zeros_like(value), value)
        approach = self.approach
        if self.trigger_phase is not None:
            approach = approach.clone()
            approach[:, 0] += self.sync_offset()
        return torch.where((t < 0.0)[:, None], approach, value)

    def sync_offset(self) -> torch.Tensor:
        """The phase sync's frequency offset of the next step [action units], ``(E,)``.

        The offset ``df`` [Hz] nearest to ``sync_bias`` (at most ``sync_max_offset``, and within
        the frequency range) with which the phase reaches the trigger phase, modulo a cycle, in the
        time the trunk needs to the trigger point at its smoothed speed; with none in reach, the
        offset that comes nearest, clipped. Zero before the first observation.
        """
        lo, hi = self.frequency_range
        f = _affine((self.base[0] + self.approach[:, 0]).clamp(-1.0, 1.0), self.frequency_range)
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
        the sum over the terms (:attr:`LeapFamily.feedback_terms`) of gain times signal (roll ``r``,
        pitch ``p``, or their rates) on the term's joint of its legs, with the legs' signs. With the
        default terms and gains ``g``: every abduction ``g0 r + g1 dr``; every knee ``s (g2 r + g3
        dr)``, ``s`` the leg's side (:data:`RIGHT_SIDE`); the front hips ``g4 p + g5 dp`` and the rear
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


def _feedback_map(terms: tuple[str, ...]) -> tuple[list[int], np.ndarray]:
    """Each term's IMU column and its offsets of the 12 joint residuals per unit of gain times signal.

    The columns: roll 0, pitch 1, their rates 2 and 3; the offsets ``(T, 12)``.
    """
    joints = ("abduction", "hip", "knee")
    signal, pattern = [], np.zeros((len(terms), 4, 3))
    for row, name in enumerate(terms):
        angle, legs, joint = _TERM_SHAPES[name[:-2]]
        signal.append(("roll", "pitch").index(angle) + 2 * name.endswith("_d"))
        pattern[row, :, joints.index(joint)] = _LEGS[legs]
    return signal, pattern.reshape(len(terms), 12)


def describe(family: LeapFamily, theta) -> dict:
    """A program's decoded values as plain data (lists), for a JSON file."""
    decoded = family.decode(theta)
    extra = {"trigger_phase": float(decoded["trigger_phase"])} if family.phase_sync else {}
    if family.landing_reset:
        extra["landing_phase"] = float(decoded["landing_phase"])
    if family.attitude_feedback:
        gains = (float(v) for v in decoded["feedback"])
        extra["feedback"] = dict(zip(family.feedback_terms, gains, strict=True))
    return {
        **extra,
        "trigger_distance": float(decoded["trigger_distance"]),
        "knot_spacing": float(decoded["knot_spacing"]),
        "duration": float((family.knot_count + 1) * decoded["knot_spacing"]),
        "approach": [float(v) for v in decoded["approach"]],
        "knots": [dict(zip(KNOT_LAYOUT, (float(v) for v in knot), strict=True)) for knot in decoded["knots"]],
    }
