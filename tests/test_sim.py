"""The A1 model, the batched simulation, standing, world isolation and input checks."""

import dataclasses
import json
from types import SimpleNamespace

import newton
import numpy as np
import pytest
import warp as wp

from agile_newton import robot
from agile_newton.actuator import MotorDrive
from agile_newton.robot import STANDING_POSE
from agile_newton.sim import PASSIVE_OFF_BITS, A1Sim, SimConfig, configure_solver


def test_a1_model_matches_urdf():
    builder = newton.ModelBuilder()
    robot.add_a1(builder)
    assert sum(builder.body_mass) == pytest.approx(12.458, abs=0.01)
    assert builder.body_count == 13
    assert builder.joint_dof_count == 18
    names = [label.rsplit("/", 1)[-1] for label in builder.joint_label[1:]]
    assert tuple(names) == robot.JOINT_NAMES
    lower, upper = robot.joint_limits()
    np.testing.assert_allclose(builder.joint_limit_lower[6:], lower, rtol=1e-6)
    np.testing.assert_allclose(builder.joint_limit_upper[6:], upper, rtol=1e-6)
    np.testing.assert_allclose(lower[:3], [-0.802851455917, -1.0471975512, -2.69653369433], rtol=1e-6)
    np.testing.assert_allclose(upper[:3], [0.802851455917, 4.18879020479, -0.916297857297], rtol=1e-6)
    assert builder.joint_q[7:] == list(robot.STANDING_POSE)
    effort = int(newton.JointTargetMode.EFFORT)
    assert all(builder.joint_target_mode[d] == effort for d in range(6, 18))
    assert all(builder.joint_target_ke[d] == 0.0 for d in range(6, 18))


def test_collision_geometry_is_primitives_only():
    builder = newton.ModelBuilder()
    robot.add_a1(builder)
    primitive = {int(newton.GeoType.BOX), int(newton.GeoType.CYLINDER), int(newton.GeoType.SPHERE)}
    assert set(int(t) for t in builder.shape_type) <= primitive
    assert "<visual" not in robot.collision_urdf()


def test_a1_stands_for_two_seconds(device):
    sim = A1Sim(3, device=device)
    q0 = sim.joint_q.numpy()
    assert np.allclose(q0[:, 2], 0.30)
    assert np.allclose(q0[:, 7:], robot.STANDING_POSE)
    steps = round(2.0 / sim.policy_dt)
    for _ in range(steps):
        sim.step()
    q = sim.joint_q.numpy()
    height = q[:, 2]
    quat = q[:, 3:7]  # x, y, z, w
    # tilt: angle between the trunk's z axis and the world's z axis
    up_z = 1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2)
    tilt = np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))
    assert np.all((height > 0.22) & (height < 0.32)), height
    assert np.all(tilt < 10.0), tilt
    torque = sim.drive.torque.numpy()
    assert np.all(np.isfinite(torque)) and np.abs(torque).max() < 12.5


def _trajectory(device, perturb_env0: bool, steps: int = 20, config: SimConfig = SimConfig()) -> np.ndarray:
    """Joint coordinates per policy step of two worlds; world 0 stumbles if ``perturb_env0``."""
    sim = A1Sim(2, device=device, config=config)
    if perturb_env0:
        target = sim.drive.target_q.numpy()
        target[0] += np.array([0.3, -0.4, 0.5] * 4, np.float32)
        sim.drive.target_q.assign(target)
    frames = []
    for _ in range(steps):
        sim.step()
        frames.append(sim.joint_q.numpy())
    return np.stack(frames)


def test_worlds_are_isolated(device):
    base = _trajectory(device, perturb_env0=False)
    perturbed = _trajectory(device, perturb_env0=True)
    assert not np.allclose(base[:, 0], perturbed[:, 0], atol=1e-3)  # env 0 did move differently
    np.testing.assert_array_equal(base[:, 1], perturbed[:, 1])


def test_reset_envs_only_touches_masked_envs(device):
    sim = A1Sim(2, device=device)
    target = sim.drive.target_q.numpy()
    target += 0.3
    sim.drive.target_q.assign(target)
    for _ in range(5):
        sim.step()
    before = sim.joint_q.numpy()
    sim.reset_envs(wp.array([True, False], dtype=bool, device=device))
    after = sim.joint_q.numpy()
    np.testing.assert_allclose(after[0], sim.initial_q.numpy()[0])
    np.testing.assert_array_equal(after[1], before[1])
    assert np.all(sim.joint_qd.numpy()[0] == 0.0)
    assert np.all(sim.drive.current.numpy()[0] == 0.0)
    np.testing.assert_allclose(sim.drive.target_q.numpy()[0], robot.STANDING_POSE)
    trunk = sim.body_q.numpy()[0, robot.TRUNK_BODY]
    np.testing.assert_allclose(trunk[:3], [0.0, 0.0, 0.30], atol=1e-6)


@pytest.mark.parametrize("num_envs", [0, -3])
def test_bad_num_envs_raises(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        A1Sim(num_envs, device="cpu")


def test_unknown_device_raises():
    with pytest.raises(ValueError, match="device"):
        A1Sim(1, device="tpu:7")


def test_bad_gain_shape_raises():
    with pytest.raises(ValueError, match="gains"):
        MotorDrive(1, device="cpu", gains=(np.ones((2, 12)), np.ones(12)))


def test_bad_action_repeat_raises():
    with pytest.raises(ValueError, match="action_repeat"):
        A1Sim(1, device="cpu", config=SimConfig(action_repeat=0))


def _one_landed_one_airborne(device, config: SimConfig) -> A1Sim:
    """Two worlds: world 0 drops the 3 cm onto the ground and stands, world 1 starts 2 m up."""
    sim = A1Sim(2, device=device, config=config)
    q = sim.initial_q.numpy()
    q[1, 2] = 2.0  # a 2 m drop lasts 0.6 s: in the air for the whole test
    sim.initial_q.assign(q)
    sim.reset_envs(wp.full(2, True, dtype=bool, device=device))
    return sim


def test_a_constraint_row_overflow_is_flagged_in_its_world(device):
    # four toes on the ground are 4 contacts x 4 pyramid rows = 16 rows, over a capacity of 8
    sim = _one_landed_one_airborne(device, SimConfig(njmax=8))
    flags, rows = [], []
    for _ in range(15):
        sim.step()
        flags.append(sim.overflow.numpy().tolist())
        rows.append(sim.solver.mjw_data.nefc.numpy().tolist())
    assert flags[0] == [False, False]  # both in the air at first
    assert flags[-1] == [True, False]
    assert rows[-1][0] > 8 and rows[-1][1] == 0
    # the flags are the last policy step's: a world lifted off the ground is no longer flagged
    q = sim.initial_q.numpy()
    q[0, 2] = 2.0
    sim.initial_q.assign(q)
    sim.reset_envs(wp.array([True, False], dtype=bool, device=device))
    sim.step()
    assert sim.overflow.numpy().tolist() == [False, False]


def test_a_standing_world_is_not_flagged(device):
    sim = _one_landed_one_airborne(device, SimConfig())
    for _ in range(15):
        sim.step()
        assert not sim.overflow.numpy().any()
    rows = sim.solver.mjw_data.nefc.numpy()
    assert rows[0] >= 16 and rows[0] <= sim.config.njmax  # it stands on its toes


def test_capacities_are_no_physics():
    assert SimConfig(njmax=128, nconmax=64).same_physics(SimConfig())
    assert SimConfig(njmax=128).physics() == SimConfig()
    assert not SimConfig(contact_gap=0.02).same_physics(SimConfig())
    assert not SimConfig(njmax=128, physics_dt=2e-3).same_physics(SimConfig(physics_dt=2e-3, action_repeat=5))


def test_capacities_do_not_change_a_trajectory():
    """While nothing overflows, other buffer sizes give the same motion to the bit."""

    def trajectory(config: SimConfig) -> np.ndarray:
        sim = A1Sim(2, config=config)
        target = sim.drive.target_q.numpy()
        target[0] += np.array([0.3, -0.4, 0.5] * 4, np.float32)  # world 0 stumbles
        sim.drive.target_q.assign(target)
        frames = []
        for _ in range(20):
            sim.step()
            assert not sim.overflow.numpy().any()
            frames.append(sim.joint_q.numpy())
        return np.stack(frames)

    np.testing.assert_array_equal(
        trajectory(SimConfig(njmax=128, nconmax=128)), trajectory(SimConfig(njmax=320, nconmax=64))
    )


def test_execution_settings_are_no_physics():
    assert SimConfig(graph=False).same_physics(SimConfig())
    assert not SimConfig(integrator="implicitfast").same_physics(SimConfig())


def _stumbling_trajectory(config: SimConfig, steps: int = 20) -> np.ndarray:
    return _trajectory("cpu", perturb_env0=True, steps=steps, config=config)


SLOW_REFERENCE = SimConfig(integrator="implicitfast", passive_forces=True, graph=False)
"""Newton's integrator, MuJoCo's passive forces and every kernel launched from Python."""


@pytest.mark.parametrize(
    "change",
    [{"integrator": "euler"}, {"passive_forces": False}, {"graph": True}],
    ids=lambda c: next(iter(c)),
)
def test_each_fast_default_alone_steps_the_same_motion_to_the_bit(change):
    fast = dataclasses.replace(SLOW_REFERENCE, **change)
    np.testing.assert_array_equal(_stumbling_trajectory(fast), _stumbling_trajectory(SLOW_REFERENCE))


def test_the_fast_defaults_together_differ_by_float_rounding_only():
    """Euler without damping skips its second solve of M: the accelerations round differently."""
    diff = np.abs(_stumbling_trajectory(SimConfig(), 40) - _stumbling_trajectory(SLOW_REFERENCE, 40))
    per_step = diff.reshape(40, -1).max(axis=1)
    assert per_step.max() < 1e-6
    assert per_step[-10:].max() <= per_step[:10].max()  # it does not grow


def test_the_graph_replays_after_resets_and_target_changes():
    graph, plain = A1Sim(2), A1Sim(2, config=SimConfig(graph=False))
    rng = np.random.default_rng(0)
    for step in range(12):
        offset = rng.normal(0.0, 0.3, (2, 12)).astype(np.float32)
        for sim in (graph, plain):
            sim.drive.target_q.assign(np.asarray(STANDING_POSE, np.float32) + offset)
            if step == 6:
                sim.reset_envs(wp.array([True, False], dtype=bool))
            sim.step()
        np.testing.assert_array_equal(graph.joint_q.numpy(), plain.joint_q.numpy())
    assert graph._graph is not None and plain._graph is None


def test_passive_forces_are_only_skipped_where_there_are_none():
    def solver(damping):
        opt = SimpleNamespace(disableflags=0)
        mj = SimpleNamespace(
            jnt_stiffness=np.zeros(13), dof_damping=np.asarray(damping), body_gravcomp=np.zeros(13), opt=opt
        )
        return SimpleNamespace(mj_model=mj, mjw_model=SimpleNamespace(opt=SimpleNamespace(disableflags=0)))

    with pytest.raises(ValueError, match="joint damping"):
        configure_solver(solver([0.0, 0.5]), SimConfig())
    kept = solver([0.0, 0.5])
    configure_solver(kept, SimConfig(passive_forces=True))
    assert kept.mj_model.opt.disableflags == 0
    none = solver([0.0, 0.0])
    configure_solver(none, SimConfig())
    assert none.mj_model.opt.disableflags == PASSIVE_OFF_BITS == none.mjw_model.opt.disableflags
    # the A1 has none: its models run with them off
    sim = A1Sim(1)
    assert sim.solver.mjw_model.opt.disableflags & PASSIVE_OFF_BITS == PASSIVE_OFF_BITS


@pytest.mark.parametrize(
    "field, value, match",
    [("iterations", 0, "iterations"), ("ls_iterations", 0, "iterations"), ("tolerance", -1.0, "tolerance")],
)
def test_bad_solver_settings_raise(field, value, match):
    with pytest.raises(ValueError, match=match):
        A1Sim(1, config=SimConfig(**{field: value}))


def test_a_saved_sim_config_without_the_mujoco_options_loads_at_their_defaults():
    from train.stage_result import config_from_dict

    saved = json.loads(json.dumps(dataclasses.asdict(SimConfig())))
    for name in ("integrator", "passive_forces", "graph", "solver", "iterations", "ls_iterations",
                 "tolerance", "cone", "jacobian"):
        del saved[name]
    assert config_from_dict(SimConfig, saved, where="best.pt: sim") == SimConfig()
    del saved["njmax"]  # a field the code has always had is still required
    with pytest.raises(Exception, match="missing fields \\['njmax'\\]"):
        config_from_dict(SimConfig, saved, where="best.pt: sim")
