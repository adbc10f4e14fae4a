"""PD and AK80-6 actuator kernels against their specification and the numpy reference
(:func:`agile_newton.actuator.ak80_6_step`)."""

import numpy as np
import pytest
import warp as wp

from agile_newton.actuator import AK80_6Config, MotorDrive, PDGains, ak80_6_step
from agile_newton.robot import MOTOR_COUNT

CFG = AK80_6Config()
DOFS = 6 + MOTOR_COUNT


def run_actuator(device, tau_demand, speed, *, steps=1, current=None):
    """Run ``steps`` physics steps of the actuator kernel at fixed demand and speed."""
    tau_demand = np.atleast_2d(np.asarray(tau_demand, np.float32))
    num_envs = tau_demand.shape[0]
    drive = MotorDrive(num_envs, device=device)
    qd = np.zeros((num_envs, DOFS), np.float32)
    qd[:, 6:] = np.broadcast_to(speed, (num_envs, MOTOR_COUNT))
    joint_qd = wp.array(qd, dtype=float, device=device)
    joint_f = wp.zeros((num_envs, DOFS), dtype=float, device=device)
    drive.tau_demand.assign(tau_demand)
    if current is not None:
        drive.current.assign(np.asarray(current, np.float32))
    for _ in range(steps):
        drive.apply_actuators(joint_qd, joint_f, qd_offset=6)
    return drive, joint_f.numpy()


def test_saturates_at_peak_torque_at_zero_speed(device):
    drive, joint_f = run_actuator(device, np.full((1, MOTOR_COUNT), 200.0), 0.0, steps=5)
    torque = drive.torque.numpy()
    assert np.allclose(torque, 12.0, rtol=0.03)
    assert np.allclose(joint_f[:, 6:], torque)
    assert np.all(joint_f[:, :6] == 0.0)


def test_small_demand_is_tracked(device):
    drive, _ = run_actuator(device, np.full((1, MOTOR_COUNT), 3.0), 0.0, steps=5)
    assert np.allclose(drive.torque.numpy(), 3.0, rtol=1e-3)


@pytest.mark.parametrize("speed", [44.5, 45.0, 60.0, -44.5, -80.0])
def test_zero_torque_beyond_zero_torque_speed(device, speed):
    drive, _ = run_actuator(device, np.full((1, MOTOR_COUNT), 200.0), speed, steps=3)
    assert np.all(drive.torque.numpy() == 0.0)


def test_limit_falls_linearly_between_rated_and_zero_torque_speed(device):
    speeds = np.array([39.0, 40.0, 41.0, 42.0, 43.0, 44.0], np.float32)
    demand = np.full((len(speeds), MOTOR_COUNT), 200.0, np.float32)
    drive = MotorDrive(len(speeds), device=device)
    qd = np.zeros((len(speeds), DOFS), np.float32)
    qd[:, 6:] = speeds[:, None]
    joint_qd = wp.array(qd, dtype=float, device=device)
    joint_f = wp.zeros_like(joint_qd)
    drive.tau_demand.assign(demand)
    for _ in range(10):
        drive.apply_actuators(joint_qd, joint_f, qd_offset=6)
    limit = drive.torque.numpy()[:, 0]
    expected = CFG.peak_torque * (CFG.zero_torque_speed - speeds) / (CFG.zero_torque_speed - CFG.rated_speed)
    assert np.allclose(limit, expected, rtol=1e-3)
    slopes = np.diff(limit) / np.diff(speeds)
    assert np.allclose(slopes, slopes[0], rtol=1e-3)


def test_mechanical_power_never_exceeds_peak(device):
    rng = np.random.default_rng(0)
    num_envs = 64
    speeds = rng.uniform(-60.0, 60.0, size=(num_envs, MOTOR_COUNT)).astype(np.float32)
    demand = rng.uniform(-300.0, 300.0, size=(num_envs, MOTOR_COUNT)).astype(np.float32)
    drive = MotorDrive(num_envs, device=device)
    qd = np.zeros((num_envs, DOFS), np.float32)
    qd[:, 6:] = speeds
    joint_qd = wp.array(qd, dtype=float, device=device)
    joint_f = wp.zeros_like(joint_qd)
    drive.tau_demand.assign(demand)
    peak = 0.0
    for _ in range(10):
        drive.apply_actuators(joint_qd, joint_f, qd_offset=6)
        peak = max(peak, float(np.abs(drive.mechanical_power.numpy()).max()))
    assert CFG.peak_mechanical_power == pytest.approx(458.0, rel=0.01)
    assert peak <= CFG.peak_mechanical_power * (1 + 1e-5)
    assert peak > 0.8 * CFG.peak_mechanical_power  # the sweep does reach the high-power region


def test_kernel_matches_numpy_reference(device):
    rng = np.random.default_rng(1)
    num_envs = 32
    demand = rng.uniform(-40.0, 40.0, size=(num_envs, MOTOR_COUNT))
    speed = rng.uniform(-50.0, 50.0, size=(num_envs, MOTOR_COUNT))
    current = rng.uniform(-22.0, 22.0, size=(num_envs, MOTOR_COUNT))
    drive = MotorDrive(num_envs, device=device)
    qd = np.zeros((num_envs, DOFS), np.float32)
    qd[:, 6:] = speed
    joint_qd = wp.array(qd, dtype=float, device=device)
    joint_f = wp.zeros_like(joint_qd)
    drive.tau_demand.assign(demand.astype(np.float32))
    drive.current.assign(current.astype(np.float32))
    drive.apply_actuators(joint_qd, joint_f, qd_offset=6)
    torque, i, p_el, p_mech = ak80_6_step(
        demand.astype(np.float32), speed.astype(np.float32), current.astype(np.float32)
    )
    atol = 1e-5 * CFG.peak_torque
    np.testing.assert_allclose(drive.torque.numpy(), torque, rtol=1e-5, atol=atol)
    np.testing.assert_allclose(drive.current.numpy(), i, rtol=1e-5, atol=1e-5 * CFG.current_limit)
    np.testing.assert_allclose(drive.electrical_power.numpy(), p_el, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(drive.mechanical_power.numpy(), p_mech, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(drive.speed.numpy(), speed, rtol=1e-6)


def test_numpy_reference_carries_the_current_like_the_kernel(device):
    rng = np.random.default_rng(4)
    demand = rng.uniform(-40.0, 40.0, size=(8, MOTOR_COUNT))
    speed = rng.uniform(-45.0, 45.0, size=(8, MOTOR_COUNT))
    drive, _ = run_actuator(device, demand.astype(np.float32), speed.astype(np.float32), steps=5)
    current = np.zeros_like(demand)
    for _ in range(5):
        torque, current, _, _ = ak80_6_step(demand.astype(np.float32), speed.astype(np.float32), current)
    np.testing.assert_allclose(drive.torque.numpy(), torque, rtol=1e-5, atol=1e-5 * CFG.peak_torque)
    np.testing.assert_allclose(drive.current.numpy(), current, rtol=1e-5, atol=1e-5 * CFG.current_limit)


def test_numpy_reference_meets_the_specification():
    current = np.zeros(4)
    for _ in range(5):
        torque, current, _, _ = ak80_6_step(
            np.array([200.0, 3.0, 200.0, -200.0]), np.array([0.0, 0.0, 45.0, -41.35]), current
        )
    np.testing.assert_allclose(torque[:2], [CFG.peak_torque, 3.0], rtol=1e-3)
    assert torque[2] == 0.0
    np.testing.assert_allclose(torque[3], -0.5 * CFG.peak_torque, rtol=1e-3)  # halfway down the fall


def test_actuator_is_odd_symmetric(device):
    rng = np.random.default_rng(2)
    demand = rng.uniform(-40.0, 40.0, size=(8, MOTOR_COUNT))
    speed = rng.uniform(-50.0, 50.0, size=(8, MOTOR_COUNT))
    plus, _ = run_actuator(device, demand, speed, steps=3)
    minus, _ = run_actuator(device, -demand, -speed, steps=3)
    np.testing.assert_allclose(plus.torque.numpy(), -minus.torque.numpy(), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(plus.current.numpy(), -minus.current.numpy(), rtol=1e-6, atol=1e-6)


def test_pd_kernel_matches_formula(device):
    rng = np.random.default_rng(3)
    num_envs = 16
    gains = PDGains()
    kp, kd = gains.per_motor()
    q = rng.uniform(-2.0, 2.0, size=(num_envs, 7 + MOTOR_COUNT)).astype(np.float32)
    qd = rng.uniform(-20.0, 20.0, size=(num_envs, DOFS)).astype(np.float32)
    target = rng.uniform(-2.0, 2.0, size=(num_envs, MOTOR_COUNT)).astype(np.float32)
    drive = MotorDrive(num_envs, device=device, gains=gains)
    drive.target_q.assign(target)
    drive.compute_pd(
        wp.array(q, dtype=float, device=device),
        wp.array(qd, dtype=float, device=device),
        q_offset=7,
        qd_offset=6,
    )
    expected = kp * (target - q[:, 7:]) - kd * qd[:, 6:]
    np.testing.assert_allclose(drive.tau_demand.numpy(), expected, rtol=1e-5, atol=1e-4)
    assert kp.tolist() == [100.0] * 12
    assert kd.tolist() == [1.0, 2.0, 2.0] * 4


def test_bad_gains_and_num_envs_raise(device):
    with pytest.raises(ValueError, match="gains"):
        MotorDrive(2, device=device, gains=(np.ones(11), np.ones(12)))
    with pytest.raises(ValueError, match="num_envs"):
        MotorDrive(0, device=device)
    with pytest.raises(ValueError, match="rated_speed"):
        MotorDrive(1, device=device, actuator=AK80_6Config(rated_speed=50.0))
