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
trigger point at its smoothed forward speed ``v`` (the leg odometry's), and offsets the gait
frequency by the least ``df`` (at most :attr:`LeapFamily.sync_max_offset`, within the PMTG's
frequency range) for which the phase, advancing at ``f + df``, reaches ``phi*`` (modulo a cycle)
after ``tau``; with :attr:`LeapFamily.sync_bias`, the ``df`` nearest to that bias instead. Recomputed
every step, this is a feedback law on the stride: the trunk reaches the trigger point near the
trigger phase.

**Attitude feedback** (:attr:`LeapFamily.attitude_feedback`, off by default). The spline is open
loop: it lands the trunk however the run-up brought it to the edge, and what it cannot correct
rolls it over. With the feedback on, the program has more numbers (:attr:`LeapFamily.feedback_terms`),
the gains of a linear law on the trunk's attitude in the policy's IMU observation, whose offsets
add to the action's joint residuals in every step of the episode
(:meth:`~agile_newton.leap_controller.LeapController.feedback`).
By default (:data:`FEEDBACK_LAYOUT`, eight gains): the abduction of every leg and the knees, right
against left, on the roll and the roll rate; the hips of the front pair and of the rear pair on the
pitch and the pitch rate. :data:`FEEDBACK_TERMS` names the others, such as each pair's knees on the
pitch. Zero gains change nothing.

**Landing reset** (:attr:`LeapFamily.landing_reset`, off by default). Timed from the trigger, the
spline and the gait after it meet the landing in whatever phase of the stride the flight's length
brings: over the positions of a gap or a hurdle the touchdown spreads over a good part of a cycle,
and the landings in some phases end in a fall. With the reset on, the program has one more number,
the *landing phase* ``phi_l``: at the landing, a front foot's touchdown after a flight that followed
the trigger (the first policy step after the trigger, and after at least
:data:`~agile_newton.leap_controller.MIN_FLIGHT_STEPS` steps with no foot in contact, in which a
front foot's force sensor reads contact, :attr:`agile_newton.sensors.SensorView.foot_contact`, with
that foot past the far edge's bound from below, the farthest hole the LiDAR saw, and at least
:data:`~agile_newton.leap_controller.LANDING_MARGIN` past the near edge: not the near edge's corner
that a front foot may brush at the takeoff, nor the hurdle's top short of the holes behind it), the
gait phase is set to ``phi_l`` (:meth:`~agile_newton.leap_controller.LeapController.reset_landing_phase`),
once per episode, so that the stride after the landing starts from the same phase wherever the robot
lands.

**Speed feedback** (:attr:`LeapFamily.speed_feedback`, off by default). The spline is timed on the
distance alone and its push is the same at every speed, so a run-up slower than the one it was
searched for (a grippier floor slows the same gait) leaps short. With the feedback on, the program
has :data:`SPEED_LAYOUT`'s numbers: a reference speed ``v_r`` and the gains of a linear law on the
speed error ``e = v_r - v`` (clipped to :data:`~agile_newton.leap_controller.SPEED_ERROR_LIMIT`),
``v`` the smoothed forward speed the phase sync reads (the leg odometry's). Before the trigger,
``e`` is the live error: the approach's delta gets ``e`` times the gains of :data:`KNOT_LAYOUT`
(a speed servo on the run-up's gait), and the trigger distance is ``d - g_d e`` (a slow run-up
triggers nearer the edge). From the trigger on, ``e`` is frozen at its value at the trigger and
every knot's delta gets ``e`` times the same gains until the program's end. Zero gains change
nothing.

**Inputs.** The controller of a program (:class:`~agile_newton.leap_controller.LeapController`, its
``act`` and ``sense``) reads a :class:`~agile_newton.sensors.SensorView`, what the robot's sensors
give: the IMU for the feedback, the leg odometry's speed for the sync, the feet's contacts for the
landing, and the edge's distance ahead of the trunk for the trigger (the LiDAR's; where the mentor
is observed and the program does not read only the LiDAR's edge, the env hands it the course's
instead).

A program is a vector ``theta`` in [-1, 1]^D (:attr:`LeapFamily.dim`), decoded by
:meth:`LeapFamily.decode`: the trigger distance and the knot spacing (affine maps of their
ranges), the approach offsets (``approach_scale * theta``), the knots (``knot_scale *
theta``), with the sync the trigger phase (``pi (theta + 1)``), with the landing reset the landing
phase (likewise), with the feedback its gains
(:attr:`LeapFamily.feedback_scale` ``* theta``) and with the speed feedback the reference speed (an
affine map of :attr:`LeapFamily.speed_reference`) and its gains (:attr:`LeapFamily.speed_scale`
``* theta``).
``theta = 0`` triggers at the middle of the trigger range and changes nothing: the base gait.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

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
SPEED_LAYOUT: tuple[str, ...] = ("speed_reference", "speed_trigger", *(f"speed_{n}" for n in KNOT_LAYOUT))
"""Names of the numbers after the feedback's of a program with :attr:`LeapFamily.speed_feedback`:
the reference speed, the trigger distance's gain, then one gain per knot number."""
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
``pitch_rear_*`` on the hips or knees of one pair; see
:meth:`~agile_newton.leap_controller.LeapController.feedback`."""
FEEDBACK_LAYOUT: tuple[str, ...] = FEEDBACK_TERMS[:8]
"""The default :attr:`LeapFamily.feedback_terms`: the abductions and the knees on the roll, the hips
of each pair on the pitch."""


def unit_to_range(theta, bounds: tuple[float, float]):
    """``theta`` in [-1, 1] mapped affinely onto ``bounds`` ``(low, high)``: -1 to low, 1 to high."""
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
    speed_feedback: bool = dataclasses.field(default=False, metadata={"added": True})
    """Add a linear feedback on the run-up's speed error to the trigger distance and to the delta (see
    the module docstring); adds the numbers of :data:`SPEED_LAYOUT`, after the feedback's."""
    speed_reference: tuple[float, float] = dataclasses.field(default=(1.5, 3.5), metadata={"added": True})
    """Range of the speed feedback's reference speed [m/s]."""
    speed_scale: tuple[float, float] = dataclasses.field(default=(0.5, 0.5), metadata={"added": True})
    """Largest speed-feedback gain of the trigger distance [m / (m/s)] and of a knot number
    [action units / (m/s)]."""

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
        lo, hi = self.speed_reference
        if not 0.0 <= lo <= hi:
            raise ValueError(f"speed_reference must be 0 <= low <= high, got {lo} {hi}")
        if len(self.speed_scale) != 2 or not all(v >= 0.0 for v in self.speed_scale):
            raise ValueError(f"speed_scale must be two non-negative gains, got {self.speed_scale}")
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
        with :attr:`phase_sync`, :data:`LANDING_LAYOUT` with :attr:`landing_reset`,
        :attr:`feedback_terms` with :attr:`attitude_feedback` and :data:`SPEED_LAYOUT` with
        :attr:`speed_feedback`.
        """
        return self.speed_index + (len(SPEED_LAYOUT) if self.speed_feedback else 0)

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

    @property
    def speed_index(self) -> int:
        """Index of the speed feedback's reference speed in a program (with :attr:`speed_feedback`)."""
        return self.feedback_index + (len(self.feedback_terms) if self.attitude_feedback else 0)

    def decode(self, theta) -> dict[str, np.ndarray]:
        """Physical values of programs ``theta`` ``(..., dim)`` (clipped to [-1, 1]).

        Returns:
            ``trigger_distance`` [m] and ``knot_spacing`` [s], ``(...)``; ``approach`` ``(..., 3)``
            and ``knots`` ``(..., K, KNOT_DIM)`` [action units]; with :attr:`phase_sync` also
            ``trigger_phase`` [rad], ``(...)``; with :attr:`landing_reset` ``landing_phase`` [rad],
            ``(...)``; with :attr:`attitude_feedback` also
            ``feedback``, the gains ``(..., len(feedback_terms))`` in the order of
            :attr:`feedback_terms` [action units per rad or per rad/s]; with :attr:`speed_feedback`
            ``speed_reference`` [m/s] and ``speed_trigger`` [m per m/s], ``(...)``, and
            ``speed_gains`` ``(..., KNOT_DIM)`` [action units per m/s].
        """
        theta = np.clip(np.asarray(theta, dtype=np.float64), -1.0, 1.0)
        if theta.shape[-1] != self.dim:
            raise ValueError(f"a leap program takes {self.dim} numbers, got {theta.shape[-1]}")
        head, tail = len(HEADER_LAYOUT), self.sync_index
        decoded = {
            "trigger_distance": unit_to_range(theta[..., 0], self.trigger_distance),
            "knot_spacing": unit_to_range(theta[..., 1], self.knot_spacing),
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
            decoded["feedback"] = scale * theta[..., self.feedback_index : self.speed_index]
        if self.speed_feedback:
            i = self.speed_index
            decoded["speed_reference"] = unit_to_range(theta[..., i], self.speed_reference)
            decoded["speed_trigger"] = self.speed_scale[0] * theta[..., i + 1]
            decoded["speed_gains"] = self.speed_scale[1] * theta[..., i + 2 : i + len(SPEED_LAYOUT)]
        return decoded

    def layout(self) -> list[str]:
        """Names of a program's numbers, in order."""
        knots = [f"knot{k}_{name}" for k in range(self.knot_count) for name in KNOT_LAYOUT]
        sync = SYNC_LAYOUT if self.phase_sync else ()
        landing = LANDING_LAYOUT if self.landing_reset else ()
        feedback = self.feedback_terms if self.attitude_feedback else ()
        speed = SPEED_LAYOUT if self.speed_feedback else ()
        return [*HEADER_LAYOUT, *knots, *sync, *landing, *feedback, *speed]


@dataclasses.dataclass(frozen=True, kw_only=True)
class LeapPrior:
    """One leap program run under a policy (:attr:`agile_newton.pmtg.PMTGConfig.leap`).

    :class:`~agile_newton.env.MentorEnv` drives a
    :class:`~agile_newton.leap_controller.LeapController` of this program in every env over the
    PMTG's gait program, and the policy's action adds to it: a zero action runs the program, and a
    policy learns residuals over the leap. ``theta = ()`` (the default): none.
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
    return fed, np.insert(theta, family.speed_index, np.zeros(len(added)))


def with_speed_feedback(family: LeapFamily, theta) -> tuple[LeapFamily, np.ndarray]:
    """``family`` with the speed feedback on, and program ``theta`` with its numbers.

    A program that has them keeps them; one that lacks them gains them at zero (the reference speed
    at the middle of its range, every gain zero), which runs it unchanged.

    Args:
        family: The program's family.
        theta: The program, ``(family.dim,)``.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (family.dim,):
        raise ValueError(f"a program of this family takes {family.dim} numbers, got {theta.shape}")
    if family.speed_feedback:
        return family, theta
    return dataclasses.replace(family, speed_feedback=True), np.append(theta, np.zeros(len(SPEED_LAYOUT)))


def feedback_map(terms: tuple[str, ...]) -> tuple[list[int], np.ndarray]:
    """Each term's IMU column and its offsets of the 12 joint residuals per unit of gain times signal.

    The columns: roll 0, pitch 1, their rates 2 and 3; the offsets ``(T, 12)``
    (:meth:`~agile_newton.leap_controller.LeapController.feedback`).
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
    if family.speed_feedback:
        extra["speed_reference"] = float(decoded["speed_reference"])
        extra["speed_trigger"] = float(decoded["speed_trigger"])
        extra["speed_gains"] = dict(zip(KNOT_LAYOUT, (float(v) for v in decoded["speed_gains"]), strict=True))
    return {
        **extra,
        "trigger_distance": float(decoded["trigger_distance"]),
        "knot_spacing": float(decoded["knot_spacing"]),
        "duration": float((family.knot_count + 1) * decoded["knot_spacing"]),
        "approach": [float(v) for v in decoded["approach"]],
        "knots": [dict(zip(KNOT_LAYOUT, (float(v) for v in knot), strict=True)) for knot in decoded["knots"]],
    }
