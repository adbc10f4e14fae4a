"""Analysis: kinematics, contact and flight detection, cost of transport, and the CLI's outputs."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from agile_newton.analysis import (
    RobotGeometry,
    cost_of_transport,
    flight_phases,
    range_once_faster,
    robot_com,
    world_points,
)
from agile_newton.env import ACTION_DIM, OBS_DIM, OBS_LAYOUT
from agile_newton.feet import foot_contacts
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import A1Sim, SimConfig
from train import checkpoint
from train.analyze import AnalyzeArgs, analyze, format_summary

DT = 0.01
RADIUS = np.full(4, 0.02)


def test_world_points_of_numpy_poses():
    half = math.sqrt(0.5)
    pose = np.array([1.0, 2.0, 3.0, 0.0, 0.0, half, half], np.float32)  # +90 deg about z, xyzw
    point = world_points(pose, np.array([0.0, -1.0, 0.5]))
    assert isinstance(point, np.ndarray)
    np.testing.assert_allclose(point, [2.0, 2.0, 3.5], atol=1e-6)


def test_robot_com_weights_body_coms():
    identity = [0.0, 0.0, 0.0, 1.0]
    body_q = np.array([[[0.0, 0.0, 0.0, *identity], [1.0, 0.0, 0.0, *identity]]])
    com = robot_com(body_q, np.array([3.0, 1.0]), np.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(com, [[0.25, 0.0, 0.3]])


def contacts_of(feet: np.ndarray, **kwargs) -> np.ndarray:
    """:func:`~agile_newton.feet.foot_contacts` of NumPy feet with :data:`RADIUS`."""
    return foot_contacts(torch.as_tensor(feet), torch.as_tensor(RADIUS), **kwargs).numpy()


def synthetic_run(steps=300, flight=(155, 170)):
    """Four feet trotting on flat ground (diagonal pairs alternate every 10 steps), one full flight."""
    t = np.arange(steps) * DT
    feet = np.zeros((steps, 4, 3))
    feet[:, :, 0] = np.linspace(0.0, 3.0, steps)[:, None] + np.array([0.18, 0.18, -0.18, -0.18])
    feet[:, :, 2] = 0.02  # sphere resting on the ground
    swing_pair = (np.arange(steps) // 10) % 2  # FR+RL, then FL+RR
    for leg, pair in enumerate((0, 1, 1, 0)):
        feet[swing_pair == pair, leg, 2] = 0.07
    feet[flight[0]:flight[1], :, 2] = 0.2
    return t, feet


def test_flight_phase_detection_on_a_synthetic_trot():
    t, feet = synthetic_run()
    contacts = contacts_of(feet, gap_start=5.0, gap_size=0.5, clearance=0.01)
    assert contacts[:150].sum(axis=1).tolist() == [2] * 150  # a diagonal pair always touches
    phases = flight_phases(~contacts.any(axis=1), t, DT)
    assert len(phases) == 1
    np.testing.assert_allclose(phases[0], (1.55, 1.70), atol=1e-12)


def test_feet_over_the_gap_are_not_in_contact():
    _, feet = synthetic_run(flight=(0, 0))
    feet[:, :, 2] = 0.02
    contacts = contacts_of(feet, gap_start=1.0, gap_size=0.9, clearance=0.01)
    over = (feet[..., 0] > 1.0) & (feet[..., 0] < 1.9)
    assert not contacts[over].any() and contacts[~over].all()
    # a foot just above the ground is in contact within the threshold, not beyond it
    feet[:, 0, 2] = 0.029
    assert contacts_of(feet[:1], gap_start=9.0, gap_size=0.5, clearance=0.01)[0, 0]
    assert not contacts_of(feet[:1], gap_start=9.0, gap_size=0.5, clearance=0.005)[0, 0]


def test_flight_phases_at_the_edges():
    flight = np.array([True, True, False, False, True, False, True])
    t = np.arange(7) * DT
    phases = flight_phases(flight, t, DT)
    np.testing.assert_allclose(phases, [(0.0, 0.02), (0.04, 0.05), (0.06, 0.07)], atol=1e-12)
    assert flight_phases(np.zeros(5, bool), t[:5], DT) == []


def test_cost_of_transport_known_values():
    mass = 12.458
    power = np.zeros((4, 12))
    power[:, :6] = 10.0  # six motors deliver 10 W each ...
    power[:, 6:] = -5.0  # ... six brake, which is not recovered
    speed = np.array([2.0, 1.0, 0.0, -0.5])
    cot = cost_of_transport(power, speed, mass)
    np.testing.assert_allclose(cot[:2], [60.0 / (mass * 9.81 * 2.0), 60.0 / (mass * 9.81)])
    assert np.isnan(cot[2:]).all()
    assert cost_of_transport(np.zeros((1, 12)), np.array([3.0]), mass)[0] == 0.0


def test_range_once_faster():
    speed = np.array([0.2, 0.8, 1.2, 0.9, 1.5])
    values = np.array([9.0, 8.0, 2.0, np.nan, 0.5])
    assert range_once_faster(values, speed, 1.0) == (0.5, 2.0)  # from the first v > 1 on, NaN ignored
    assert range_once_faster(values, speed, 2.0) is None


def test_robot_geometry_from_the_a1_model():
    sim = A1Sim(1)
    robot = RobotGeometry.from_model(sim.model, sim.bodies_per_env)
    assert robot.foot_names == ("FR", "FL", "RR", "RL")
    np.testing.assert_allclose(robot.foot_radius, 0.02)
    assert robot.mass == pytest.approx(12.458, abs=1e-3)
    body_q = sim.state.body_q.numpy()[None, : sim.bodies_per_env]
    feet = robot.feet(body_q)[0]
    # standing pose: toes under the hips (x = +-0.183 m, y = +-0.13 m), about 0.27 m below the trunk
    np.testing.assert_allclose(np.abs(feet[:, 0]), 0.183, atol=0.03)
    np.testing.assert_allclose(np.abs(feet[:, 1]), 0.132, atol=0.01)
    assert np.all((feet[:, 2] > 0.0) & (feet[:, 2] < 0.06))
    com = robot_com(body_q, robot.body_mass, robot.body_com)[0]
    assert abs(com[0]) < 0.03 and 0.2 < com[2] < 0.3


def test_analyze_writes_figures_and_summary(tmp_path, device):
    config = PPOConfig(proprio_hidden_dims=(32,), policy_hidden_dims=(32,), value_hidden_dims=(32,))
    ppo = PPO(OBS_LAYOUT, OBS_DIM, ACTION_DIM, 1, 1, config=config, device="cpu", seed=0)
    path = tmp_path / "best.pt"
    checkpoint.save({"algo": "ppo", "stage": "3", "course": "gap", "member": 0,
                     "policy": ppo.member_state_dict(0),
                     "mentor": np.array([0.5, 0.0, 0.1, 0.0, 0.3], np.float32),
                     "config": dataclasses.asdict(config), "sim": dataclasses.asdict(SimConfig()),
                     "pmtg": dataclasses.asdict(PMTGConfig()), "eval_return": 0.0}, path)
    out = tmp_path / "analysis"
    summary = analyze(AnalyzeArgs(checkpoint=path, out_dir=out, gap_starts=(2.15,), motors_gap_start=2.15,
                                  episode_seconds=0.2, device=device))
    for name in ("trajectories.png", "motors.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    motors = summary["motors"]
    assert motors["gap_start"] == 2.15 and motors["duration"] == pytest.approx(0.2)
    assert 0.0 < motors["mean_motor_torque_range"][1] <= motors["max_motor_torque"] <= 12.5
    assert motors["com_peak_height_over_gap"] is None  # never reached the gap
    # the initial drop from 0.30 m is not a flight phase
    assert all(start > 0.0 for start, _ in motors["flight_phases"])
    assert len(summary["episodes"]) == 1
    assert "peak forward speed" in format_summary(summary)
