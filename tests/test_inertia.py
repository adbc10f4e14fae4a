"""Link inertias of the A1: the URDF's, or PyBullet's default recomputation, combined across fixed joints."""

import dataclasses

import newton
import numpy as np
import pybullet as p
import pytest

from agile_newton import robot
from agile_newton.actuator import PDGains
from agile_newton.sim import A1Sim, SimConfig
from benchmarks.pybullet_a1 import PyBulletA1


def _model(inertia: str) -> newton.Model:
    builder = newton.ModelBuilder()
    robot.add_a1(builder, inertia=inertia)
    return builder.finalize(device="cpu")


def _combine(parts):
    """Mass, centre of mass and inertia about it of rigidly joined parts ``(mass, com, tensor)``."""
    mass = sum(m for m, _, _ in parts)
    com = sum(m * np.asarray(c) for m, c, _ in parts) / mass
    tensor = sum(
        np.asarray(t) + m * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com))
        for m, c, t in parts
    )
    return mass, com, tensor


def _pybullet_links(names):
    """``(mass, com, tensor)`` of the named links as PyBullet's default ``loadURDF`` gives them."""
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(robot.urdf_path(), physicsClientId=client)
        index = {p.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            index[p.getJointInfo(body, j, physicsClientId=client)[12].decode()] = j
        parts = []
        for name in names:
            info = p.getDynamicsInfo(body, index[name], physicsClientId=client)
            assert info[4] == (0.0, 0.0, 0.0, 1.0)  # the inertial frame is not rotated for the A1
            parts.append((info[0], np.array(info[3]), np.diag(info[2])))
        return parts
    finally:
        p.disconnect(client)


# From a1.urdf: the trunk, its IMU (fixed at the trunk origin), a shank and its toe (fixed 0.2 m
# below the knee).
URDF_TRUNK = (
    4.713,
    np.array([0.012731, 0.002186, 0.000515]),
    np.array(
        [
            [0.01683993, 8.3902e-05, 0.000597679],
            [8.3902e-05, 0.056579028, 2.5134e-05],
            [0.000597679, 2.5134e-05, 0.064713601],
        ]
    ),
)
URDF_IMU = (0.001, np.zeros(3), 1e-4 * np.eye(3))
URDF_SHANK = (
    0.166,
    np.array([0.006435, 0.0, -0.107388]),
    np.array([[0.002997972, 0.0, -0.000141163], [0.0, 0.003014022, 0.0], [-0.000141163, 0.0, 3.2426e-05]]),
)
URDF_TOE = (0.06, np.array([0.0, 0.0, -0.2]), 9.6e-6 * np.eye(3))


def _assert_body(model, body, expected):
    mass, com, tensor = expected
    assert model.body_mass.numpy()[body] == pytest.approx(mass, rel=1e-6)
    np.testing.assert_allclose(model.body_com.numpy()[body], com, atol=1e-7)
    np.testing.assert_allclose(model.body_inertia.numpy()[body], tensor, rtol=1e-5, atol=1e-9)


def test_urdf_inertia_reproduces_the_urdf():
    model = _model("urdf")
    assert model.body_mass.numpy().sum() == pytest.approx(12.458, abs=1e-4)
    _assert_body(model, robot.TRUNK_BODY, _combine([URDF_TRUNK, URDF_IMU]))
    # the shank with its toe, combined about their joint centre of mass (Newton's own
    # collapse_fixed_joints would give 5.4e-3 kg m^2 about x here, not 3.4e-3)
    shank = _combine([URDF_SHANK, URDF_TOE])
    assert shank[2][0, 0] == pytest.approx(3.3856e-3, rel=1e-4)
    _assert_body(model, 3, shank)


def test_pybullet_inertia_matches_pybullet_and_keeps_the_masses():
    model = _model("pybullet")
    urdf = _model("urdf")
    assert model.body_mass.numpy().sum() == pytest.approx(12.458, abs=1e-4)
    np.testing.assert_array_equal(model.body_mass.numpy(), urdf.body_mass.numpy())
    np.testing.assert_allclose(model.body_com.numpy(), urdf.body_com.numpy(), atol=1e-7)
    trunk = _combine(_pybullet_links(["trunk", "imu_link"]))
    _assert_body(model, robot.TRUNK_BODY, trunk)
    # the URDF's: 0.017, 0.057, 0.065
    np.testing.assert_allclose(np.diag(trunk[2]), [0.02037, 0.03370, 0.04351], rtol=1e-3)
    shank = _pybullet_links(["FR_lower", "FR_toe"])
    toe_mass, toe_com, toe_tensor = shank[1]
    shank[1] = (toe_mass, toe_com + np.array([0.0, 0.0, -0.2]), toe_tensor)  # toe frame -> shank frame
    _assert_body(model, 3, _combine(shank))


def test_sim_config_picks_the_inertia():
    assert dataclasses.asdict(SimConfig())["robot_inertia"] == "pybullet"
    for inertia in ("pybullet", "urdf"):
        sim = A1Sim(1, config=SimConfig(robot_inertia=inertia))
        expected = _model(inertia).body_inertia.numpy()[robot.TRUNK_BODY]
        np.testing.assert_allclose(sim.model.body_inertia.numpy()[robot.TRUNK_BODY], expected, rtol=1e-6)
    default = A1Sim(1).model.body_inertia.numpy()[robot.TRUNK_BODY]
    np.testing.assert_allclose(default, _model("pybullet").body_inertia.numpy()[robot.TRUNK_BODY], rtol=1e-6)


def test_unknown_inertia_source_raises():
    with pytest.raises(ValueError, match="inertia"):
        robot.collision_urdf("mesh")


def _free_fall_joint_angles(inertia: str | None, steps: int = 40) -> np.ndarray:
    """Joint angles every 10 ms of an A1 in free fall (no contact) after a step in every target.

    ``inertia=None`` runs PyBullet's default A1 (1 kHz PD in Python, torque clipped at 12 N m);
    otherwise ``A1Sim`` with that ``robot_inertia``.
    """
    target = np.asarray(robot.STANDING_POSE) + np.array([0.25, 0.5, -0.5] * 4)
    if inertia is not None:
        sim = A1Sim(1, config=SimConfig(base_height=2.0, robot_inertia=inertia))
        sim.drive.target_q.assign(target[None].astype(np.float32))
        angles = []
        for _ in range(steps):
            sim.step()
            angles.append(sim.joint_q.numpy()[0, 7:].copy())
        return np.array(angles)
    kp, kd = (g.astype(np.float64) for g in PDGains().per_motor())
    angles = []
    with PyBulletA1(base_position=(0.0, 0.0, 2.0), plane=False) as a1:
        for _ in range(steps):
            for _ in range(10):
                q, qd = a1.joint_state()
                a1.step(np.clip(kp * (target - q) - kd * qd, -12.0, 12.0))
            angles.append(a1.joint_state()[0])
    return np.array(angles)


def test_pybullet_inertia_swings_the_legs_as_pybullet_does():
    reference = _free_fall_joint_angles(None)
    rms = {
        src: np.sqrt(np.mean((_free_fall_joint_angles(src) - reference) ** 2)) for src in ("pybullet", "urdf")
    }
    assert rms["pybullet"] < 3e-4, rms  # measured 0.1 mrad
    assert rms["urdf"] > 1e-3, rms  # measured 2.2 mrad: the inertias make the difference
