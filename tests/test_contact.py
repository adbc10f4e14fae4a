"""Contact materials: the SimConfig option reaches MuJoCo's geoms and contacts with the max rule."""

import dataclasses

import numpy as np
import pytest

from agile_newton.contact import ContactMaterial, effective_friction
from agile_newton.sim import A1Sim, SimConfig


def _contact_friction(sim: A1Sim) -> tuple[np.ndarray, np.ndarray]:
    """Sliding friction and geom pair of every active MuJoCo contact."""
    data = sim.solver.mjw_data
    count = int(data.nacon.numpy()[0])
    return data.contact.friction.numpy()[:count, 0], data.contact.geom.numpy()[:count]


def test_default_foot_ground_friction_is_pybullets():
    config = SimConfig()
    # PyBullet: A1 links 0.5 x plane 1.0 (product); MuJoCo: the larger of the two
    assert effective_friction(config.robot_contact, config.course_contact) == pytest.approx(0.5)
    sim = A1Sim(1, config=config)
    np.testing.assert_allclose(sim.model.shape_material_mu.numpy(), 0.5)
    np.testing.assert_allclose(sim.solver.mjw_model.geom_friction.numpy()[..., 0], 0.5)


def test_materials_reach_mujoco_contacts(device):
    config = SimConfig(robot_contact=ContactMaterial(mu=0.8), course_contact=ContactMaterial(mu=0.3))
    sim = A1Sim(2, device=device, config=config)
    mu = sim.model.shape_material_mu.numpy().reshape(2, -1)
    robot_shapes = len(mu[0]) - 1  # the flat ground box is the last shape of each world
    np.testing.assert_allclose(mu[:, :robot_shapes], 0.8)
    np.testing.assert_allclose(mu[:, robot_shapes:], 0.3)
    for _ in range(30):  # 0.3 s: the robot has landed
        sim.step()
    friction, geoms = _contact_friction(sim)
    ground = np.isclose(sim.solver.mjw_model.geom_friction.numpy()[0, :, 0], 0.3)
    foot_ground = ground[geoms[:, 0]] ^ ground[geoms[:, 1]]
    assert foot_ground.sum() >= 4  # four feet on the ground
    np.testing.assert_allclose(friction[foot_ground], 0.8, rtol=1e-6)  # max(0.8, 0.3)


def test_lower_friction_lets_a_foot_slide():
    """A trunk pushed sideways slides further on a low-friction ground."""
    slid = []
    for mu in (0.1, 1.0):
        material = ContactMaterial(mu=mu)
        sim = A1Sim(1, config=SimConfig(robot_contact=material, course_contact=material))
        for _ in range(30):
            sim.step()
        y0 = sim.joint_q.numpy()[0, 1]
        qd = sim.joint_qd.numpy()
        qd[0, 1] = 1.0  # 1 m/s sideways
        sim.joint_qd.assign(qd)
        for _ in range(30):
            sim.step()
        slid.append(sim.joint_q.numpy()[0, 1] - y0)
    assert slid[0] > slid[1] + 0.02, slid


def test_material_is_a_plain_frozen_option():
    config = SimConfig(course_contact=ContactMaterial(mu=0.7))
    as_dict = dataclasses.asdict(config)
    assert as_dict["robot_contact"] == {"mu": 0.5, "mu_torsional": 0.005, "mu_rolling": 0.0001}
    assert as_dict["course_contact"]["mu"] == 0.7
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.robot_contact.mu = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="mu"):
        A1Sim(1, config=SimConfig(robot_contact=ContactMaterial(mu=-0.1)))
