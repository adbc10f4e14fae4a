"""Leap programs over the gap: their decoding, their timing on the distance to the edge, the search."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
import warp as wp

from agile_newton.leap_controller import MIN_FLIGHT_STEPS, SPEED_ERROR_LIMIT, LeapController
from agile_newton.leap_program import (
    FEEDBACK_LAYOUT,
    HEADER_LAYOUT,
    KNOT_DIM,
    KNOT_LAYOUT,
    SPEED_LAYOUT,
    LeapFamily,
    LeapPrior,
    with_attitude_feedback,
    with_landing_reset,
    with_phase_sync,
    with_speed_feedback,
)
from agile_newton.pmtg import GAIT_DIM, GAIT_LAYOUT, PMTG, PMTGConfig
from agile_newton.search.algorithm import ProgramArchive
from agile_newton.search.leap_runner import LeapRunner, layouts, phase_spread, summary
from agile_newton.search.program_file import prior_config, with_ranges
from agile_newton.sensors import SensorView
from agile_newton.task import CLEAR_MARGIN
from train import leap_search

DT = 0.01
BASE = np.linspace(-0.7, 0.7, GAIT_DIM)


def sensor_view(n: int, *, contact, feet_x=0.2, speed=0.0) -> SensorView:
    """A sensor view of ``n`` envs with these foot contacts ``(n, 4)``, feet ahead [m] and speed [m/s]."""
    feet = torch.zeros(n, 4, 3)
    feet[..., 0] = feet_x
    contact = torch.as_tensor(contact, dtype=torch.bool)
    return SensorView(
        lidar=torch.ones(n, 400),
        imu=torch.zeros(n, 5),
        joint_angles=torch.zeros(n, 12),
        joint_velocities=torch.zeros(n, 12),
        foot_positions=feet,
        foot_force=contact.float() * 50.0,
        foot_contact=contact,
        tg_phase=torch.zeros(n),
        last_action=torch.zeros(n, 15),
        speed=torch.full((n,), speed),
        edge_distance=torch.full((n,), math.inf),
        far_edge_distance=torch.full((n,), math.inf),
    )


def force_landing(env, monkeypatch, *, flight_from: int = 1, land_at: int = 10) -> None:
    """Make ``env``'s foot sensors read a flight from step ``flight_from`` and a touchdown of every foot,
    far ahead, from step ``land_at`` on: a landing after the flight, for any trigger before it."""
    read, count = env.sensors.read, [0]

    def forced(mask=None):
        read(mask)
        if mask is None:
            count[0] += 1
            view = env.sensor_view
            view.foot_contact.fill_(count[0] >= land_at or count[0] < flight_from)
            view.foot_positions[..., 0] = 100.0

    monkeypatch.setattr(env.sensors, "read", forced)


def _theta(family: LeapFamily, *, trigger=0.0, spacing=0.0, approach=(0.0, 0.0, 0.0), knots=None):
    theta = np.zeros(family.dim)
    theta[:2] = trigger, spacing
    theta[2:5] = approach
    if knots is not None:
        theta[len(HEADER_LAYOUT) :] = np.asarray(knots).ravel()
    return theta


def test_zero_program_is_the_gait_and_decodes_to_the_middle_of_the_ranges():
    family = LeapFamily(knot_count=4, trigger_distance=(0.2, 1.0), knot_spacing=(0.04, 0.12))
    assert family.dim == len(HEADER_LAYOUT) + 4 * KNOT_DIM == len(family.layout())
    decoded = family.decode(np.zeros(family.dim))
    assert decoded["trigger_distance"] == pytest.approx(0.6)
    assert decoded["knot_spacing"] == pytest.approx(0.08)
    assert decoded["knots"].shape == (4, KNOT_DIM) and not decoded["knots"].any()
    low = family.decode(-np.ones(family.dim) * 3.0)  # clipped to [-1, 1]
    assert low["trigger_distance"] == pytest.approx(0.2) and low["knot_spacing"] == pytest.approx(0.04)
    control = LeapController(family, BASE, np.zeros((3, family.dim)), dt=DT, device=torch.device("cpu"))
    for x in (0.0, 1.5, 1.9, 2.5, 3.0):
        control.observe(torch.full((3,), 2.0 - x))  # the edge's distance ahead
        assert torch.allclose(control.gait(), torch.as_tensor(BASE, dtype=torch.float32).expand(3, -1))
    with pytest.raises(ValueError, match="takes"):
        family.decode(np.zeros(family.dim + 1))


def test_program_starts_at_the_trigger_distance_from_each_envs_own_edge():
    family = LeapFamily(knot_count=2, trigger_distance=(0.5, 0.5), knot_spacing=(0.05, 0.05), knot_scale=1.0)
    knots = np.zeros((2, KNOT_DIM))
    knots[0, 0] = 0.4  # frequency offset of knot 0
    knots[1, 0] = -0.2
    theta = _theta(family, approach=(0.8, 0.0, 0.0), knots=knots)  # approach_scale 0.5: +0.4
    control = LeapController(family, BASE, np.stack([theta, theta]), dt=DT, device=torch.device("cpu"))
    gap_start = torch.tensor([2.0, 2.5])
    xs = np.arange(0.0, 3.0, 0.05)  # the trunk moves 5 cm per step
    times, frequency = [], []
    for x in xs:
        times.append(control.program_time().clone())
        frequency.append(control.delta()[:, 0].clone())
        control.observe(gap_start - float(x))
    times, frequency = torch.stack(times), torch.stack(frequency)
    # the trigger fires in the step after which the trunk is 0.5 m from the env's near edge
    fired = [int(np.argmax(xs >= 1.5 - 1e-9)), int(np.argmax(xs >= 2.0 - 1e-9))]
    assert control.trigger_step.tolist() == [f + 1 for f in fired]
    for env, f in enumerate(fired):
        # before (and at) the trigger's own step the delta is the approach's
        assert torch.all(times[: f + 1, env] < 0) and torch.allclose(
            frequency[: f + 1, env], torch.tensor(0.4)
        )
        t = times[f + 1 :, env]
        assert torch.allclose(t[:4], torch.tensor([0.0, 0.01, 0.02, 0.03]))
        # spline: approach 0.4 at t = 0, knot 0 at T, knot 1 at 2T, zero at 3T (T = 0.05 s)
        expected = np.interp(t.numpy(), [0.0, 0.05, 0.10, 0.15], [0.4, 0.4, -0.2, 0.0], right=0.0)
        assert torch.allclose(
            frequency[f + 1 :, env], torch.as_tensor(expected, dtype=torch.float32), atol=1e-5
        )
    assert torch.allclose(control.duration, torch.tensor([0.15, 0.15]))
    control.reset()
    assert control.trigger_step.tolist() == [-1, -1] and control.program_time()[0] < 0


def test_knot_moves_the_named_terms_of_the_gait_program():
    family = LeapFamily(knot_count=1, knot_spacing=(0.05, 0.05), knot_scale=1.0)
    knot = np.zeros(KNOT_DIM)
    knot[KNOT_LAYOUT.index("amplitude")] = -0.5
    knot[KNOT_LAYOUT.index("front_knee")] = 0.3
    knot[KNOT_LAYOUT.index("rear_hip")] = -0.2
    knot[KNOT_LAYOUT.index("series_scale")] = -1.0  # the phase-locked residuals out
    control = LeapController(
        family, BASE, _theta(family, knots=knot)[None], dt=DT, device=torch.device("cpu")
    )
    control.observe(torch.tensor([-3.0]))  # triggered at once
    for _ in range(5):
        control.observe(torch.tensor([-3.0]))
    assert control.program_time().item() == pytest.approx(0.05)  # at the knot
    gait = control.gait()[0].numpy()
    delta = dict(zip(GAIT_LAYOUT, gait - BASE, strict=True))
    assert delta["amplitude"] == pytest.approx(-0.5) and delta["front_knee_c"] == pytest.approx(0.3)
    assert delta["rear_hip_c"] == pytest.approx(-0.2)
    for name in ("frequency", "height", "front_hip_c", "rear_knee_c"):
        assert delta[name] == pytest.approx(0.0, abs=1e-6)
    for name in GAIT_LAYOUT:
        if name.endswith(("_cos", "_sin")):
            assert gait[GAIT_LAYOUT.index(name)] == pytest.approx(0.0, abs=1e-4)


SYNC_BASE = np.concatenate(([0.0], BASE[1:]))  # 3 Hz, the middle of the frequency range


def _phases_at_trigger(family, theta, start_phases, *, speed=2.0, gap_start=3.0, config=None):
    """Run a PMTG (``config``, by default on ``SYNC_BASE``) with a trunk at constant ``speed``; the
    phase at each env's trigger, and the frequencies [Hz] of every step."""
    n = len(start_phases)
    config = PMTGConfig(gait=tuple(SYNC_BASE)) if config is None else config
    pmtg = PMTG(n, device=torch.device("cpu"), config=config)
    pmtg.phase.copy_(torch.as_tensor(start_phases, dtype=torch.float32))
    control = LeapController(
        family,
        np.asarray(config.gait),
        np.repeat(theta[None], n, axis=0),
        dt=DT,
        device=torch.device("cpu"),
        frequency_range=config.frequency,
    )
    out = torch.zeros(n, 12)
    x = torch.zeros(n)
    velocity = torch.full((n,), speed)
    frequencies = []
    for _ in range(250):
        pmtg.set_gait(control.gait())
        frequencies.append(pmtg.tg_parameters(pmtg.gait[:, :3].clamp(-1.0, 1.0))[0].clone())
        pmtg.step(torch.zeros(n, 15), DT, out)
        x += speed * DT
        control.observe(gap_start - x, phase=pmtg.phase, speed=velocity)
    return control.fired_phase.numpy(), torch.stack(frequencies)


def _circular_distance(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - b))))


def test_phase_sync_brings_every_start_to_the_trigger_point_at_the_trigger_phase():
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5), sync_max_offset=0.6)
    theta = np.zeros(family.dim)
    start_phases = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    plain, _ = _phases_at_trigger(family, theta, start_phases)
    # timed on the distance alone, the phase at the trigger is the start's phase moved on
    assert phase_spread(plain)["trigger_phase_spread"] > 1.5
    synced_family, synced = with_phase_sync(family, theta, 1.0)
    assert synced_family.dim == family.dim + 1 and synced_family.layout()[-1] == "trigger_phase"
    assert synced_family.decode(synced)["trigger_phase"] == pytest.approx(1.0)
    phases, frequencies = _phases_at_trigger(synced_family, synced, start_phases)
    # within one policy step's phase advance (2 pi f dt, about 0.19 rad at 3 Hz)
    assert _circular_distance(phases, 1.0).max() < 0.2
    base_f = torch.tensor(3.0)
    offsets = frequencies - base_f
    assert offsets.abs().max() <= 0.6 + 1e-4  # sync_max_offset [Hz]
    # the sync is off after the trigger: the base frequency again
    assert torch.allclose(frequencies[-1], base_f.expand(len(start_phases)))
    # a program already synchronised keeps its numbers and takes the new phase
    again_family, again = with_phase_sync(synced_family, synced, 2.0)
    assert again_family == synced_family and again[:-1].tolist() == synced[:-1].tolist()
    assert again_family.decode(again)["trigger_phase"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="needs the phase"):
        LeapController(synced_family, BASE, synced[None], dt=DT, device=torch.device("cpu")).observe(
            torch.full((1,), 2.0)
        )
    with pytest.raises(ValueError, match="trigger phase"):
        with_phase_sync(family, theta, 7.0)


def test_sync_bias_picks_the_offset_nearest_to_it_and_still_meets_the_trigger_phase():
    plain = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    family, theta = with_phase_sync(plain, np.zeros(plain.dim), 1.0)
    start_phases = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    mean_offset = {}
    for bias in (0.0, -0.6, 0.6):
        biased = dataclasses.replace(family, sync_bias=bias)
        phases, frequencies = _phases_at_trigger(biased, theta, start_phases)
        assert _circular_distance(phases, 1.0).max() < 0.2
        mean_offset[bias] = (frequencies[1:100] - 3.0).mean(0)  # before the trigger [Hz]
    # the least offset speeds some starts up and slows others down; a bias sends them all its way
    assert (mean_offset[0.0] > 0.1).any() and (mean_offset[0.0] < -0.1).any()
    assert (mean_offset[-0.6] < 0.0).all() and (mean_offset[0.6] > 0.0).all()
    with pytest.raises(ValueError, match="sync_bias"):
        LeapFamily(sync_bias=math.nan)


def test_a_wider_frequency_range_gives_the_sync_room_above_a_fast_gait_and_keeps_the_hertz():
    family = LeapFamily(knot_count=2, trigger_distance=(0.5, 0.5))  # the sync reaches 1.5 Hz
    knots = np.zeros((2, KNOT_DIM))
    knots[:, 0] = 0.3, -0.6  # the knots' frequency offsets
    family, theta = with_phase_sync(family, _theta(family, approach=(0.1, 0.0, 0.0), knots=knots), 1.0)
    fast = PMTGConfig(gait=(0.96, *BASE[1:]))  # 4.44 Hz, 0.06 Hz under the top of (1.5, 4.5)
    start_phases = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    short = {"gap_start": 1.5}  # 0.5 s to the trigger point at 2 m/s: slowing down alone reaches 0.75 cycle
    narrow, narrow_hz = _phases_at_trigger(family, theta, start_phases, config=fast, **short)
    assert _circular_distance(narrow, 1.0).max() > 0.8
    args = leap_search.Args(frequency=(1.5, 6.0))
    wide_config, wide_theta = leap_search._with_range_options(args, fast, family, theta)
    assert wide_config.frequency == (1.5, 6.0)
    wide, _ = _phases_at_trigger(family, wide_theta, start_phases, config=wide_config, **short)
    assert _circular_distance(wide, 1.0).max() < 0.3  # a policy step's phase advance near 4.5 Hz
    # without the sync the rescaled program offsets the gait by the same hertz in every step
    plain = dataclasses.replace(family, phase_sync=False)
    theta, wide_theta = np.delete(theta, family.sync_index), np.delete(wide_theta, family.sync_index)
    _, hz = _phases_at_trigger(plain, theta, start_phases[:1], config=fast)
    _, wide_hz = _phases_at_trigger(plain, wide_theta, start_phases[:1], config=wide_config)
    within = hz < 4.5 - 1e-3
    assert torch.allclose(hz[within], wide_hz[within], atol=1e-4) and hz.min() < 4.0
    # where the old range clipped the program (knot 0), the wider one lets it through
    assert hz.max() == pytest.approx(4.5) and wide_hz.max() > 4.8 and narrow_hz.max() <= 4.5 + 1e-4
    with pytest.raises(ValueError, match="must hold the gait's frequency"):
        with_ranges(fast, residual=None, height=None, frequency=(1.5, 4.0))


def test_attitude_feedback_offsets_the_named_residuals_by_its_gains():
    family = LeapFamily(knot_count=1, phase_sync=True, feedback_scale=(2.0, 0.5))
    theta = np.linspace(-0.9, 0.9, family.dim)
    fed_family, fed = with_attitude_feedback(family, theta)
    assert fed_family.dim == family.dim + len(FEEDBACK_LAYOUT)
    assert fed_family.layout()[-len(FEEDBACK_LAYOUT) :] == list(FEEDBACK_LAYOUT)
    assert fed[: family.dim].tolist() == theta.tolist() and not fed[family.dim :].any()
    assert with_attitude_feedback(fed_family, fed)[1].tolist() == fed.tolist()  # already on: unchanged
    # the sync's number keeps its place before the gains
    resynced_family, resynced = with_phase_sync(fed_family, fed, 2.0)
    assert resynced_family.decode(resynced)["trigger_phase"] == pytest.approx(2.0)
    assert resynced[fed_family.feedback_index :].tolist() == fed[fed_family.feedback_index :].tolist()
    unsynced = dataclasses.replace(fed_family, phase_sync=False)
    synced_family, synced = with_phase_sync(unsynced, np.delete(fed, family.sync_index), 2.0)
    assert synced_family == fed_family and synced[synced_family.feedback_index :].tolist() == [0.0] * 8

    gains = np.array([0.5, -1.0, 0.25, 1.0, -0.5, 0.2, 1.0, -0.4])
    fed[fed_family.feedback_index :] = gains
    decoded = fed_family.decode(fed)["feedback"]
    assert decoded == pytest.approx(gains * np.tile([2.0, 0.5], 4))
    cpu = torch.device("cpu")
    control = LeapController(fed_family, BASE, np.stack([fed, fed]), dt=DT, device=cpu)
    imu = torch.tensor([[0.1, -0.2, 1.0, 2.0, 9.0], [0.0, 0.0, 0.0, 0.0, 5.0]])
    offset = control.feedback(imu)
    assert offset.shape == (2, 15) and not offset[:, :3].any() and not offset[1].any()
    legs = offset[0, 3:].view(4, 3)  # FR, FL, RR, RL x (abduction, hip, knee)
    g = decoded
    assert legs[:, 0] == pytest.approx([g[0] * 0.1 + g[1] * 1.0] * 4)
    knee = g[2] * 0.1 + g[3] * 1.0
    assert legs[:, 2] == pytest.approx([knee, -knee, knee, -knee])
    front, rear = g[4] * -0.2 + g[5] * 2.0, g[6] * -0.2 + g[7] * 2.0
    assert legs[:, 1] == pytest.approx([front, front, rear, rear])
    assert LeapController(family, BASE, theta[None], dt=DT, device=cpu).feedback(imu[:1]) is None
    with pytest.raises(ValueError, match="feedback_scale"):
        LeapFamily(feedback_scale=(1.0, -1.0))


def test_more_feedback_terms_extend_a_program_and_offset_their_joints():
    family = LeapFamily(knot_count=1)
    fed_family, fed = with_attitude_feedback(family, np.zeros(family.dim))
    fed[fed_family.feedback_index :] = 0.5
    knees = ("pitch_front_knee_p", "pitch_rear_knee_d", "roll_hip_p")
    more_family, more = with_attitude_feedback(fed_family, fed, (*FEEDBACK_LAYOUT, *knees))
    assert more_family.feedback_terms == (*FEEDBACK_LAYOUT, *knees)  # the old gains kept, in place
    assert more[: fed_family.dim].tolist() == fed.tolist() and not more[fed_family.dim :].any()
    assert more_family.layout()[-3:] == list(knees)
    assert more_family.decode(more)["feedback"].shape == (11,)
    gains = np.zeros(more_family.dim)
    gains[more_family.feedback_index + 8 :] = [0.5, -1.0, 0.25]
    control = LeapController(more_family, BASE, gains[None], dt=DT, device=torch.device("cpu"))
    imu = torch.tensor([[0.1, -0.2, 1.0, 2.0, 9.0]])
    legs = control.feedback(imu)[0, 3:].view(4, 3)  # FR, FL, RR, RL x (abduction, hip, knee)
    scale = more_family.feedback_scale
    front, rear = 0.5 * scale[0] * -0.2, -1.0 * scale[1] * 2.0
    assert legs[:, 2] == pytest.approx([front, front, rear, rear])
    hip = 0.25 * scale[0] * 0.1
    assert legs[:, 1] == pytest.approx([hip, -hip, hip, -hip]) and not legs[:, 0].any()
    with pytest.raises(ValueError, match="feedback_terms"):
        LeapFamily(feedback_terms=("pitch_knee_p",))


def test_speed_feedback_moves_the_trigger_and_the_delta_by_the_speed_error_frozen_at_the_trigger():
    family = LeapFamily(
        knot_count=1, trigger_distance=(0.5, 0.5), knot_spacing=(0.05, 0.05), speed_reference=(2.0, 3.0)
    )
    fed_family, fed = with_speed_feedback(family, np.zeros(family.dim))
    assert fed_family.layout()[-len(SPEED_LAYOUT) :] == list(SPEED_LAYOUT) and not fed.any()
    assert with_speed_feedback(fed_family, fed)[1].tolist() == fed.tolist()  # already on: unchanged
    # the attitude feedback's gains go before the speed's numbers, which keep theirs
    fed[fed_family.speed_index :] = 0.1
    both_family, both = with_attitude_feedback(fed_family, fed)
    assert both_family.decode(both)["speed_trigger"] == pytest.approx(0.05)
    assert not both_family.decode(both)["feedback"].any()
    cpu = torch.device("cpu")
    zero = LeapController(fed_family, BASE, np.zeros((1, fed_family.dim)), dt=DT, device=cpu)
    plain = LeapController(family, BASE, np.zeros((1, family.dim)), dt=DT, device=cpu)
    for d in (2.0, 1.0, 0.4, 0.3, 0.2):  # zero gains: the program without the feedback
        for control in (zero, plain):
            control.observe(torch.tensor([d]), speed=torch.tensor([1.0]))
        assert torch.equal(zero.gait(), plain.gait()) and torch.equal(zero.trigger_step, plain.trigger_step)

    theta = np.zeros(fed_family.dim)
    i = fed_family.speed_index
    theta[i : i + 3] = 0.0, 0.4, 0.5  # v_r 2.5 m/s, trigger gain 0.2 m per m/s, frequency gain 0.25 / (m/s)
    control = LeapController(fed_family, BASE, theta[None], dt=DT, device=cpu)
    control.observe(torch.tensor([5.0]), speed=torch.tensor([0.0]))
    assert control.speed_error()[0] == pytest.approx(SPEED_ERROR_LIMIT)  # from rest: clipped
    for _ in range(40):  # the smoothed speed climbs towards 2 m/s far from the edge
        control.observe(torch.tensor([5.0]), speed=torch.tensor([2.0]))
    error = 2.5 - float(control._speed[0])
    assert 0.4 < error < SPEED_ERROR_LIMIT
    assert control.speed_error()[0] == pytest.approx(error)
    assert control.delta()[0, 0] == pytest.approx(0.25 * error)  # the run-up's frequency
    assert control.delta()[0, 1:].abs().max() == 0.0
    # a run-up slower than the reference triggers nearer the edge, 0.2 m per m/s
    assert control.effective_trigger_distance()[0] == pytest.approx(0.5 - 0.2 * error)
    control.observe(torch.tensor([0.5 - 0.2 * error + 0.01]), speed=torch.tensor([2.0]))
    assert control.trigger_step[0] == -1
    control.observe(torch.tensor([0.5 - 0.2 * error - 0.05]), speed=torch.tensor([2.0]))
    assert control.trigger_step[0] >= 0
    frozen = float(control.speed_error()[0])
    control.observe(torch.tensor([0.1]), speed=torch.tensor([3.5]))  # the leap's speed: not read
    assert control.speed_error()[0] == pytest.approx(frozen)
    assert control.delta()[0, 0] == pytest.approx(0.25 * frozen)  # through the program
    for _ in range(20):
        control.observe(torch.tensor([0.0]), speed=torch.tensor([1.0]))
    assert control.program_time()[0] > control.duration[0] and not control.delta().any()  # the base after it
    with pytest.raises(ValueError, match="speed_scale"):
        LeapFamily(speed_scale=(0.5, -0.1))


def test_a_search_adds_the_feedbacks_numbers_to_its_start_at_their_own_init_std(tmp_path):
    args = leap_search.Args(
        sync_phase=1.0, attitude_feedback=True, speed_feedback=True, init_std=0.1, feedback_init_std=0.3,
        speed_init_std=0.2, population=4,
    )  # fmt: skip
    algorithm, _, family = leap_search._new_algorithm(args)
    assert family.phase_sync and family.attitude_feedback and family.speed_feedback
    std = dict(zip(family.layout(), algorithm.std, strict=True))
    assert std["trigger_phase"] == std["knot0_frequency"] == pytest.approx(0.1)
    assert std["roll_knee_p"] == pytest.approx(0.3) and std["speed_trigger"] == pytest.approx(0.2)
    assert not algorithm.mean[family.speed_index :].any()


def test_controller_reset_of_some_envs_starts_only_their_episodes_again():
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    control = LeapController(family, BASE, np.zeros((2, family.dim)), dt=DT, device=torch.device("cpu"))
    control.observe(torch.tensor([0.2, 0.2]), phase=torch.tensor([0.5, 0.7]))
    assert control.trigger_step.tolist() == [1, 1]
    assert control.fired_phase.tolist() == pytest.approx([0.5, 0.7])
    control.reset(torch.tensor([True, False]))
    assert control.trigger_step.tolist() == [-1, 1] and np.isnan(control.fired_phase[0].item())
    assert control.step_count == 1 and control.program_time()[1] == pytest.approx(0.0)


def test_landing_reset_sets_the_phase_once_at_the_first_front_touchdown_past_the_edges_after_a_flight():
    family, theta = with_attitude_feedback(*with_phase_sync(LeapFamily(knot_count=1), np.zeros(11 + 2), 1.0))
    theta[family.feedback_index :] = 0.5
    landing_family, landed = with_landing_reset(family, theta, 4.0)
    assert landing_family.dim == family.dim + 1
    layout = landing_family.layout()
    assert layout.index("trigger_phase") + 1 == layout.index("landing_phase") == landing_family.landing_index
    decoded = landing_family.decode(landed)
    assert decoded["landing_phase"] == pytest.approx(4.0) and decoded["trigger_phase"] == pytest.approx(1.0)
    assert decoded["feedback"] == pytest.approx(family.decode(theta)["feedback"])  # the gains stay
    again_family, again = with_landing_reset(landing_family, landed, 2.0)
    assert again_family == landing_family
    assert again_family.decode(again)["landing_phase"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="landing phase"):
        with_landing_reset(family, theta, -0.1)

    plain = dataclasses.replace(LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5)), landing_reset=True)
    programs = np.zeros((3, plain.dim))
    programs[:, plain.landing_index] = 4.0 / math.pi - 1.0
    control = LeapController(plain, BASE, programs, dt=DT, device=torch.device("cpu"))
    phase = torch.full((3,), 0.25)
    with pytest.raises(ValueError, match="foot contacts"):
        control.observe(torch.full((3,), 2.0), phase=phase)

    def step(edge, contact, *, feet=0.2, far=0.4) -> torch.Tensor:  # the leap step's second half
        moved = phase.clone()
        view = sensor_view(3, contact=contact, feet_x=feet)
        control.sense(view, moved, edge_distance=torch.tensor(edge), far_edge_distance=torch.full((3,), far))
        return moved

    flight, stance, front = [False] * 4, [True] * 4, [True, True, False, False]
    # no landing before the trigger, or in the step that fires it, nor before a flight after it
    assert step([1.0, 1.0, 1.0], [stance] * 3).tolist() == [0.25] * 3
    assert step([0.4, 0.4, 1.0], [flight] * 3).tolist() == [0.25] * 3  # envs 0 and 1 fire
    assert step([0.3, 0.3, 1.0], [stance] * 3).tolist() == [0.25] * 3  # touched down, no flight yet
    for _ in range(MIN_FLIGHT_STEPS):
        assert step([0.2, 0.2, 1.0], [flight] * 3).tolist() == [0.25] * 3
    # a front foot short of the far edge's bound (the hurdle's top), or of the near edge's margin
    # with no far bound (the edge's corner), then past both: env 0 lands
    assert step([0.1, 0.1, 1.0], [front, flight, front], feet=0.3).tolist() == [0.25] * 3
    assert step([0.1, 0.1, 1.0], [front, flight, front], feet=0.15, far=0.1).tolist() == [0.25] * 3
    assert step([0.0, 0.0, 1.0], [front, flight, front], feet=0.45).tolist() == pytest.approx(
        [4.0, 0.25, 0.25]
    )
    assert control.landed.tolist() == [True, False, False]
    assert control.landed_phase[0] == pytest.approx(0.25) and control.landed_phase[1:].isnan().all()
    rear = [False, False, True, True]  # a rear foot is no landing; env 1's front then is, once
    assert step([0.0, 0.0, 1.0], [front, rear, front], feet=0.45).tolist() == pytest.approx([0.25] * 3)
    assert step([0.0, 0.0, 1.0], [front, front, front], feet=0.45).tolist() == pytest.approx(
        [0.25, 4.0, 0.25]
    )
    control.reset(torch.tensor([True, False, False]))
    assert control.landed.tolist() == [False, True, False] and control.landed_phase[0].isnan()


def test_phase_spread_is_zero_for_one_phase_and_large_for_a_cycle():
    one = phase_spread(np.full(5, 6.2))
    assert one["trigger_phase_spread"] == pytest.approx(0.0, abs=1e-6)
    assert one["trigger_phase_mean"] == pytest.approx(6.2)
    wrapped = phase_spread(np.array([0.1, 2 * np.pi - 0.1]))
    assert wrapped["trigger_phase_mean"] == pytest.approx(0.0, abs=1e-9) or wrapped[
        "trigger_phase_mean"
    ] == pytest.approx(2 * np.pi)
    assert wrapped["trigger_phase_spread"] == pytest.approx(0.1, rel=0.01)
    assert phase_spread(np.linspace(0, 2 * np.pi, 12, endpoint=False))["trigger_phase_spread"] > 3
    assert np.isnan(phase_spread(np.array([]))["trigger_phase_spread"])


def test_layouts_cycle_over_gap_starts_and_sizes():
    grid = layouts((2.0, 2.5), (0.5, 0.9), 6)
    assert grid.tolist() == [[2.0, 0.5], [2.5, 0.5], [2.0, 0.9], [2.5, 0.9], [2.0, 0.5], [2.5, 0.5]]


def test_a_gap_start_range_draws_each_generations_starts_uniformly():
    args = leap_search.Args(gap_start_range=(2.0, 3.0), gap_sizes=(0.5, 0.9), gap_size=0.7)
    rng = np.random.default_rng(0)
    first, second = leap_search._layouts(args, 400, rng), leap_search._layouts(args, 400, rng)
    for grid in (first, second):
        assert (grid[:, 0] >= 2.0).all() and (grid[:, 0] <= 3.0).all()
        assert abs(grid[:, 0].mean() - 2.5) < 0.05 and grid[:, 0].std() > 0.25  # U(2, 3): std 0.29
        assert grid[:4, 1].tolist() == [0.5, 0.9, 0.5, 0.9]  # the sizes cycled, as without the range
    assert not np.allclose(first[:, 0], second[:, 0])
    evaluation = leap_search._layouts(args, 5, rng, evaluation=True)
    assert (evaluation[:, 1] == 0.7).all() and len(set(evaluation[:, 0].tolist())) == 5
    fixed = leap_search._layouts(leap_search.Args(gap_start=2.3), 3, rng, evaluation=True)
    assert fixed.tolist() == [[2.3, 0.9]] * 3


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--population", "0"], "--population must be positive"),
        (["--gap-start-range", "3.0", "2.0"], "--gap-start-range must be low <= high"),
        (["--action-noise", "-0.1"], "--action-noise must be a finite std"),
        (["--gap-start-range", "2.0", "5.0"], "leaves no room"),
        (["--gap-sizes", "3.8"], "leaves no room"),
        (["--gap-starts", "1.2"], "trigger distance"),
        (["--evaluate", "/nonexistent/best.json"], "cannot read"),
        (["--course", "hurdle", "--gap-sizes", "0.08"], "wider than its 0.1 m hurdle"),
        (["--sync-phase", "7"], "--sync-phase must be in"),
        (["--landing-phase", "-1"], "--landing-phase must be in"),
        (["--sync-max-offset", "-1"], "--sync-max-offset must be non-negative"),
        (["--feedback-terms", "pitch_knee_p"], "--feedback-terms: unknown"),
        (["--hurdle-height", "0.1"], "--hurdle-height needs --course hurdle"),
        (["--hurdle-touch-cost", "0.5"], "--hurdle-touch-cost needs --course hurdle"),
        (["--searched", "knot9_height"], "--searched: unknown ['knot9_height']"),
        (["--searched"], "--searched needs the name of at least one number"),
        (["--course", "hurdle", "--gap-sizes", "0.45", "--hurdle-height", "0"], "positive height"),
    ],
)
def test_a_bad_option_is_one_error_line(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        leap_search.main([*argv, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]


@pytest.mark.slow
def test_search_writes_a_program_that_evaluate_runs(tmp_path, capsys):
    out = tmp_path / "leap"
    common = ["--seconds", "0.3", "--family.trigger-distance", "1.9", "1.9", "--gap-starts", "2.0"]
    leap_search.main(
        [
            *common,
            "--out",
            str(out),
            "--population",
            "2",
            "--starts",
            "2",
            "--generations",
            "2",
            "--final-candidates",
            "2",
            "--gap-sizes",
            "0.5",
            "--sync-max-offset",
            "2.5",
        ]
    )
    best = json.loads((out / "best.json").read_text())
    assert best["leap"]["family"]["sync_max_offset"] == 2.5
    assert len(best["pmtg"]["gait"]) == GAIT_DIM and best["final_starts"] == 2
    assert len(best["leap"]["theta"]) == LeapFamily().dim == len(best["leap"]["layout"])
    assert best["env_steps"] > 0 and best["wall_s"] > 0
    assert (out / "generations.csv").read_text().count("\n") == 3
    assert "gen   1" in capsys.readouterr().out
    report = tmp_path / "eval.json"
    leap_search.main(
        [
            *common,
            "--evaluate",
            str(out / "best.json"),
            "--gap-size",
            "0.7",
            "--evaluation-starts",
            "3",
            "--evaluation-seconds",
            "0.3",
            "--frequency",
            "1.5",
            "6.0",
            "--json",
            str(report),
        ]
    )
    result = json.loads(report.read_text())
    assert result["starts"] == 3 and result["gap_size"] == 0.7
    # the report is a program file of the program as it ran: in the wider range, run the same again
    assert result["pmtg"]["frequency"] == [1.5, 6.0]
    assert prior_config(report).frequency == (1.5, 6.0)
    again = tmp_path / "again.json"
    argv = [*common, "--evaluate", str(report), "--gap-size", "0.7", "--evaluation-starts", "3"]
    leap_search.main([*argv, "--evaluation-seconds", "0.3", "--json", str(again)])
    assert json.loads(again.read_text())["by_start"] == result["by_start"]
    assert json.loads(again.read_text())["leap"]["theta"] == result["leap"]["theta"]
    assert result["gap_start"] == 2.0 and result["by_start"]["gap_start"] == [2.0] * 3
    for key in ("cleared_rate", "crossed_rate", "fell_rate", "triggered_rate"):
        assert 0.0 <= result[key] <= 1.0
    assert len(result["by_start"]["cleared"]) == 3
    assert result["fell_forward_rate"] + result["fell_sideways_rate"] <= result["fell_rate"] + 1e-9
    fell = np.array(result["by_start"]["fell"])
    assert np.isnan(np.array(result["by_start"]["fall_pitch"], dtype=float)[~fell]).all()
    knee = result["motors"]["episode"]["knee"]
    assert 0.0 <= knee["saturated_share"] <= 1.0
    assert 0.0 < knee["max_torque"] <= result["actuator"]["peak_torque"] + 1e-4
    # the same program over the hurdle course
    leap_search.main(
        [
            *common,
            "--evaluate",
            str(out / "best.json"),
            "--course",
            "hurdle",
            "--gap-size",
            "0.45",
            "--evaluation-starts",
            "2",
            "--evaluation-seconds",
            "0.3",
            "--json",
            str(report),
        ]
    )
    result = json.loads(report.read_text())
    assert result["course"] == "hurdle" and result["gap_size"] == 0.45 and result["starts"] == 2
    # over random gap starts, as stages 2 and 3 draw them
    leap_search.main(
        [*common, "--evaluate", str(out / "best.json"), "--gap-start-range", "2.0", "3.0"]
        + ["--evaluation-starts", "2", "--evaluation-seconds", "0.3", "--json", str(report)]
    )
    result = json.loads(report.read_text())
    assert result["gap_start"] is None and result["gap_start_range"] == [2.0, 3.0]
    assert all(2.0 <= g <= 3.0 for g in result["by_start"]["gap_start"])
    assert "at U(2, 3) m" in capsys.readouterr().out
    assert result["action_noise"] == 0.0


def test_wider_pmtg_ranges_keep_the_gaits_joint_targets():
    from agile_newton.pmtg import PMTG, PMTGConfig

    gait = PMTGConfig(leg_offsets=(0.0, 0.0, 0.5, 0.5), gait=tuple(BASE * 0.4))  # no residual sum clipped
    wide = with_ranges(gait, residual=0.6, height=(-0.5, 0.5))
    assert wide.residual == 0.6 and wide.height == (-0.5, 0.5)
    targets = []
    for config in (gait, wide):
        tg, out = PMTG(1, device=torch.device("cpu"), config=config), torch.zeros(1, 12)
        for _ in range(7):
            tg.step(torch.zeros(1, 15), DT, out)
        targets.append(out.clone())
    assert torch.allclose(targets[0], targets[1], atol=1e-5)
    with pytest.raises(ValueError, match="at least"):
        with_ranges(gait, residual=0.2, height=None)


@pytest.mark.slow
def test_env_with_a_leap_prior_runs_the_program_at_zero_action(tmp_path, monkeypatch):
    """``PMTGConfig.leap`` in the env gives, at zero action, the steps of the controller driven by hand."""
    from agile_newton.env import MentorEnv
    from agile_newton.task import make_task

    family = LeapFamily(
        knot_count=2,
        trigger_distance=(1.98, 1.98),
        knot_spacing=(0.05, 0.05),
        phase_sync=True,
        landing_reset=True,
        attitude_feedback=True,
    )
    theta = np.zeros(family.dim)
    theta[len(HEADER_LAYOUT) + KNOT_LAYOUT.index("height")] = 0.8  # knot 0 raises the walking height
    theta[family.sync_index] = 0.3  # trigger phase
    theta[family.landing_index] = -0.6  # landing phase
    theta[family.feedback_index :] = np.linspace(-0.3, 0.3, len(FEEDBACK_LAYOUT))
    gait = PMTGConfig(leg_offsets=(0.0, 0.0, 0.5, 0.5), gait=tuple(0.2 * np.sin(np.arange(GAIT_DIM))))
    prior = LeapPrior(family=family, theta=tuple(theta))
    task = make_task("1")
    by_prior = MentorEnv(2, task=task, seed=3, pmtg_config=dataclasses.replace(gait, leap=prior))
    by_hand = MentorEnv(2, task=task, seed=3, pmtg_config=gait)
    control = LeapController(
        family,
        gait.gait,
        np.tile(theta, (2, 1)),
        dt=by_hand.dt,
        device=by_hand.device,
        frequency_range=gait.frequency,
    )
    gap_start = torch.as_tensor(wp.to_torch(by_hand.course.gap_start))
    gap_size = torch.as_tensor(wp.to_torch(by_hand.course.gap_size))
    for env in (by_prior, by_hand):  # the feet read a flight, then a touchdown far ahead: a landing
        force_landing(env, monkeypatch, flight_from=2, land_at=45)  # the trigger fires at step 27
    by_prior.reset(seed=3)
    by_hand.reset(seed=3)
    zero = torch.zeros(2, by_prior.action_dim)
    moved = fed = False
    for _ in range(60):
        executed = control.act(by_hand.pmtg, zero, by_hand.sensor_view)
        fed |= bool(executed.abs().max() > 1e-3)
        _, _, hand_terminated, hand_truncated, hand = by_hand.step(executed)
        near = gap_start - hand["trunk_x"]  # the course's edges: the mentor is observed (stage 1)
        control.sense(
            by_hand.sensor_view, by_hand.pmtg.phase, edge_distance=near, far_edge_distance=near + gap_size
        )
        control.reset(hand_terminated | hand_truncated)  # the env's reset episodes
        _, _, _, _, info = by_prior.step(zero)
        assert torch.equal(info["trunk_x"], hand["trunk_x"])
        moved |= not torch.allclose(
            by_prior.pmtg.gait, torch.tensor(gait.gait, dtype=torch.float32).expand(2, -1)
        )
    assert moved and fed  # the sync and the knots changed the gait program, the feedback the residuals
    assert torch.equal(by_prior.prev_action, zero)  # the observation holds the policy's own action
    assert (by_prior.leap.trigger_step >= 0).all() and torch.equal(
        by_prior.leap.trigger_step, control.trigger_step
    )
    assert torch.equal(by_prior.pmtg.gait, by_hand.pmtg.gait)
    assert by_prior.leap.landed.all() and torch.equal(by_prior.leap.landed_phase, control.landed_phase)


def test_prior_config_takes_the_files_gait_ranges_and_program(tmp_path):
    family = LeapFamily(knot_count=1)
    theta = np.linspace(-0.5, 0.5, family.dim)
    path = tmp_path / "best.json"
    path.write_text(
        json.dumps(
            {
                "pmtg": {
                    "leg_offsets": [0, 0, 0.5, 0.5],
                    "gait": BASE.tolist(),
                    "residual": 0.6,
                    "height": [-0.4, 0.5],
                    "frequency": [1.5, 6.0],
                },
                "leap": {"family": dataclasses.asdict(family), "theta": theta.tolist()},
            }
        )
    )
    config = prior_config(path)
    assert config.residual == 0.6 and config.height == (-0.4, 0.5) and config.frequency == (1.5, 6.0)
    assert config.leg_offsets == (0, 0, 0.5, 0.5) and config.gait == pytest.approx(tuple(BASE))
    assert config.leap.family == family and config.leap.theta == pytest.approx(tuple(theta))
    assert not config.leap.lidar_edge
    searched = json.loads(path.read_text()) | {"search": {"lidar_edge": True}}
    path.write_text(json.dumps(searched))
    assert prior_config(path).leap.lidar_edge  # searched on the LiDAR's edge, run on it
    with pytest.raises(ValueError, match="runs over a gait"):
        PMTGConfig(leap=config.leap)
    with pytest.raises(ValueError, match="in \\[-1, 1\\]"):
        LeapPrior(family=family, theta=(2.0,) * family.dim)


def test_action_noise_moves_the_runs_and_repeats_with_the_seed():
    from agile_newton.pmtg import PMTGConfig

    args = leap_search.Args(seconds=0.3, gap_starts=(2.0,))
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    runner = LeapRunner(2, args, PMTGConfig(gait=tuple(BASE * 0.1)), family)

    def run(noise: float, seed: int) -> np.ndarray:
        runner.args = dataclasses.replace(args, action_noise=noise)
        layout = layouts((2.0,), (0.9,), 2)
        return runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=seed)["max_x"]

    plain = run(0.0, 0)
    assert np.allclose(plain, run(0.0, 1))  # without noise, the reset's seed changes nothing here
    noisy = run(0.5, 0)
    assert not np.allclose(noisy, plain)
    assert np.array_equal(noisy, run(0.5, 0)) and not np.allclose(noisy, run(0.5, 1))


def test_attitude_feedback_moves_the_runs_and_zero_gains_do_not():
    from agile_newton.pmtg import PMTGConfig

    args = leap_search.Args(seconds=0.3, gap_starts=(2.0,))
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    fed_family, zero_gains = with_attitude_feedback(family, np.zeros(family.dim))
    layout = layouts((2.0,), (0.9,), 2)
    gait = PMTGConfig(gait=tuple(BASE * 0.1))

    def run(run_family, programs) -> np.ndarray:
        runner = LeapRunner(len(programs) * 2, args, gait, run_family)
        return runner.run(programs, layout, np.random.default_rng(0), seed=0)["max_x"]

    plain = run(family, np.zeros((2, family.dim)))  # the same world and draws as below
    strong = zero_gains.copy()
    strong[fed_family.feedback_index :] = 1.0
    fed = run(fed_family, np.stack([zero_gains, strong]))
    assert np.array_equal(fed[0], plain[0]) and not np.allclose(fed[1], plain[0])


def test_landing_reset_moves_the_runs_and_records_the_landing(monkeypatch):
    from agile_newton.pmtg import PMTGConfig

    args = leap_search.Args(seconds=0.5, gap_starts=(2.0,))
    family = LeapFamily(knot_count=1, trigger_distance=(2.5, 2.5))  # fires in the first step
    layout = layouts((2.0,), (0.9,), 2)
    gait = PMTGConfig(gait=tuple(BASE * 0.1))

    def run(run_family, programs) -> dict:
        runner = LeapRunner(len(programs) * 2, args, gait, run_family)
        # the feet read a flight, then a touchdown far ahead: the landing is at step 10
        force_landing(runner.env, monkeypatch)
        return runner.run(programs, layout, np.random.default_rng(0), seed=0)

    plain = run(family, np.zeros((1, family.dim)))
    reset_family, reset = with_landing_reset(family, np.zeros(family.dim), 3.0)
    moved = run(reset_family, reset[None])
    assert plain["triggered"].all() and np.isfinite(plain["landing_phase"]).all()  # recorded without a reset
    assert np.array_equal(moved["landing_phase"], plain["landing_phase"])  # the phase before the reset
    assert not np.allclose(moved["max_x"], plain["max_x"])


def test_hurdle_touch_cost_lowers_the_score_of_the_episodes_that_touched(monkeypatch):
    from agile_newton.pmtg import PMTGConfig

    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    layout = layouts((2.0,), (0.45,), 2)
    gait = PMTGConfig(gait=tuple(BASE * 0.1))

    def run(cost: float) -> dict:
        args = leap_search.Args(seconds=0.2, gap_starts=(2.0,), course="hurdle", hurdle_touch_cost=cost)
        runner = LeapRunner(2, args, gait, family)
        touch = torch.tensor([True, False])  # env 0 touches the hurdle's top in every step
        monkeypatch.setattr(runner.env, "hurdle_touch", lambda: touch)
        return runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=0)

    free, costly = run(0.0), run(0.3)
    assert costly["touched_hurdle"].tolist() == [[True, False]]
    assert costly["score"] == pytest.approx(free["score"] - [[0.3, 0.0]])


def test_flight_bonus_pays_each_episode_for_its_longest_flight(monkeypatch):
    from agile_newton.pmtg import PMTGConfig

    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    layout = layouts((2.0,), (0.9,), 2)
    gait = PMTGConfig(gait=tuple(BASE * 0.1))
    flights = torch.tensor([0.25, 0.1])  # env 0's longest flight 0.25 s, env 1's 0.1 s

    def run(bonus: float) -> dict:
        args = leap_search.Args(seconds=0.2, gap_starts=(2.0,), flight_bonus=bonus)
        runner = LeapRunner(2, args, gait, family)
        step = runner.env.step

        def stepped(action):
            *out, info = step(action)
            return (*out, {**info, "longest_flight": flights})

        monkeypatch.setattr(runner.env, "step", stepped)
        return runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=0)

    plain, paid = run(0.0), run(2.0)
    assert paid["longest_flight"] == pytest.approx(np.array([[0.25, 0.1]]))
    assert paid["score"] == pytest.approx(plain["score"] + [[0.5, 0.2]])


class _SumRunner:
    """A stand-in for the :class:`~agile_newton.search.leap_runner.LeapRunner`: a program scores its sum."""

    def __init__(self, num_envs, args, gait, family):
        self.env_steps = 0
        self.programs = []

    def run(self, programs, layout, rng, *, seed, episode=False):
        self.programs.append(programs.copy())
        shape = (len(programs), len(layout))
        flag, nan = np.zeros(shape, dtype=bool), np.full(shape, math.nan)
        score = np.repeat(programs.sum(1, keepdims=True), len(layout), axis=1)
        flags = ("cleared", "success", "crossed", "fell", "fell_into_gap", "touched_hurdle", "overflow")
        out = {key: flag for key in (*flags, "triggered")} | {"score": score, "max_x": score}
        keys = ("edge_speed", "peak_speed", "longest_flight", "trigger_phase", "fall_roll", "fall_pitch")
        return out | {key: nan for key in keys}


def test_searched_numbers_are_the_only_ones_the_search_moves(monkeypatch, tmp_path):
    runners = []

    def runner(*args):
        runners.append(_SumRunner(*args))
        return runners[-1]

    monkeypatch.setattr(leap_search, "LeapRunner", runner)
    searched = ("knot_spacing", "knot0_height")
    args = leap_search.Args(
        out=tmp_path, population=8, starts=2, generations=3, final_candidates=2, searched=searched
    )
    best = leap_search.search(args)
    layout = best["leap"]["layout"]
    moved = np.isin(layout, searched)
    programs = np.concatenate(runners[0].programs)
    assert np.all(programs[:, ~moved] == 0.0)  # the start's values, the plain gait's zeros
    assert np.all(programs[:, moved].std(0) > 0.0)
    theta = np.array(best["leap"]["theta"])
    assert np.all(theta[~moved] == 0.0) and np.all(theta[moved] > 0.0)  # the sum pulled them up


def test_score_success_runs_the_search_episodes_on_and_gives_the_bonus_for_the_track_end():
    from agile_newton.pmtg import PMTGConfig

    args = leap_search.Args(seconds=0.05, evaluation_seconds=0.2, gap_starts=(2.0,), clear_bonus=5.0)
    family, gait = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5)), PMTGConfig(gait=tuple(BASE * 0.1))
    layout = layouts((2.0,), (0.9,), 2)
    steps = {}
    for score_success in (False, True):
        run_args = dataclasses.replace(args, score_success=score_success)
        runner = LeapRunner(2, run_args, gait, family)
        r = runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=0)
        steps[score_success] = runner.env_steps
        bonus = r["success"] if score_success else r["cleared"]
        fall = (r["fell"] | r["overflow"]).astype(float)
        expected = np.minimum(r["max_x"], CLEAR_MARGIN) + 5.0 * bonus - args.fall_cost * fall
        np.testing.assert_allclose(r["score"], expected, rtol=1e-6)
        assert not r["success"].any()  # 0.2 s from rest is far from the track end
    # a search episode ends at --seconds; scored on success it runs to --evaluation-seconds
    assert steps[True] == 4 * steps[False] == 2 * 20


def test_hurdle_height_lays_out_every_worlds_hurdle_at_it():
    from agile_newton.pmtg import PMTGConfig

    family, gait = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5)), PMTGConfig(gait=tuple(BASE * 0.1))
    layout = layouts((2.0,), (0.45,), 2)
    tops = {}
    for height in (None, 0.07):
        args = leap_search.Args(
            seconds=0.02, course="hurdle", gap_starts=(2.0,), gap_sizes=(0.45,), hurdle_height=height
        )
        runner = LeapRunner(2, args, gait, family)
        runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=0)
        course = runner.env.course
        hurdle = course.roles.index("hurdle")
        ids = course.shape_ids.numpy()[:, hurdle]
        model = course.model
        top = model.shape_transform.numpy()[ids, 2] + model.shape_scale.numpy()[ids, 2]
        np.testing.assert_allclose(course.hurdle_height.numpy(), top, atol=1e-6)
        tops[height] = top
    np.testing.assert_allclose(tops[None], 0.2, atol=1e-6)  # the task's hurdle
    np.testing.assert_allclose(tops[0.07], 0.07, atol=1e-6)


def test_lidar_edge_runs_find_the_near_edge_with_the_lidar():
    from agile_newton.pmtg import PMTGConfig

    args = leap_search.Args(seconds=0.05, lidar_edge=True, gap_starts=(2.0,))
    family = LeapFamily(knot_count=1, trigger_distance=(0.5, 0.5))
    runner = LeapRunner(2, args, PMTGConfig(gait=tuple(BASE * 0.1)), family)
    layout = np.array([[2.0, 0.9], [2.3, 0.9]])
    runner.run(np.zeros((1, family.dim)), layout, np.random.default_rng(0), seed=0)
    # from the start at x = 0 the forward rays already cross the surface over both holes, a ray
    # spacing or so beyond the edge (they come within 2 cm as the robot runs nearer): the distance
    # ahead of the trunk, in the robot's frame
    env = runner.env
    seen = env.leap_edge.distance - (torch.tensor([2.0, 2.3]) - env._q[:, 0])
    assert (seen >= -0.01).all() and (seen < 0.3).all(), seen
    assert torch.equal(env.sensor_view.edge_distance, env.leap_edge.distance)


def test_summary_sorts_the_falls_over_by_the_trunks_attitude():
    nan = math.nan
    row = {  # four starts: cleared, fell in, fell nose down, fell on its side
        "cleared": [True, False, False, False],
        "fell": [False, True, True, True],
        "fell_into_gap": [False, True, False, False],
        "fall_roll": [nan, 0.1, 0.2, -0.9],
        "fall_pitch": [nan, 0.9, 0.95, 0.3],
    }
    result = {key: np.array([v]) for key, v in row.items()}
    for key in ("score", "success", "crossed", "overflow", "triggered", "max_x", "edge_speed", "peak_speed"):
        result[key] = np.zeros((1, 4))
    result["longest_flight"] = np.zeros((1, 4))
    result["trigger_phase"] = np.full((1, 4), nan)
    result["touched_hurdle"] = np.array([[True, False, False, True]])
    rates = summary(result, 0)
    assert rates["fell_rate"] == 0.75 and rates["fell_into_gap_rate"] == 0.25
    assert rates["touched_hurdle_rate"] == 0.5
    assert rates["fell_forward_rate"] == 0.25 and rates["fell_sideways_rate"] == 0.25


def test_archive_ranks_a_rescored_program_by_its_mean_fitness():
    archive = ProgramArchive()
    lucky, steady = np.full(3, 0.5), np.full(3, -0.5)
    archive.add(2.0, lucky)
    archive.add(1.0, steady)
    assert archive.best().tolist() == lucky.tolist()
    archive.add(-1.0, lucky)  # carried over and scored again from new starts: mean 0.5
    archive.add(1.0, steady)
    assert archive.best().tolist() == steady.tolist() and len(archive) == 2
    assert [(m, n) for m, n, _ in archive.ranked()] == [(1.0, 2), (0.5, 2)]
    assert archive.distinct_best(3).tolist() == [steady.tolist(), lucky.tolist(), steady.tolist()]
    with pytest.raises(ValueError, match="no program"):
        ProgramArchive().best()
