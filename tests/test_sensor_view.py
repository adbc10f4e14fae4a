"""The sensor view (:mod:`agile_newton.sensors`): the legs' kinematics and odometry, the foot force
sensors, and a stage-3 evaluation that runs the same episodes with its ground truth poisoned."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from agile_newton.env import OBS_LAYOUT, MentorEnv
from agile_newton.rotation import quat_rotate_inverse
from agile_newton.sensors import FOOT_CONTACT_FORCE, foot_positions, level_rotation
from agile_newton.task import UniformCurriculum, fixed, make_task

ROOT = Path(__file__).resolve().parents[1]


def test_forward_kinematics_and_the_view_match_the_simulated_robot():
    env = MentorEnv(2, task=make_task("1"), seed=0)
    env.reset(seed=0)
    zero = torch.zeros(2, env.action_dim)
    speed_errors = []
    for _ in range(80):
        env.step(zero)
        view, q = env.sensor_view, env._q
        feet = env.toe_positions()  # world frame, from the simulator's bodies
        local = quat_rotate_inverse(q[:, None, 3:7].expand(2, 4, 4), feet - q[:, None, :3])
        assert torch.allclose(
            foot_positions(view.joint_angles, env.sensors.odometry.geometry), local, atol=1e-5
        )
        level = torch.einsum("eij,efj->efi", level_rotation(view.imu[:, 0], view.imu[:, 1]), local)
        assert torch.allclose(view.foot_positions, level, atol=1e-5)
        # the observation's sensor parts are the view's
        assert torch.equal(env.obs[:, slice(*OBS_LAYOUT["imu"])], view.imu)
        assert torch.equal(env.obs[:, slice(*OBS_LAYOUT["joints"])], view.joint_angles)
        assert torch.equal(env.obs[:, slice(*OBS_LAYOUT["lidar"])], view.lidar)
        speed_errors.append(view.speed - env._qd[:, 0])
    # standing and trotting off at 0.9 m/s, the legs' odometry (its feet slip) within 0.5 m/s on average
    assert torch.stack(speed_errors[20:]).mean().abs() < 0.5


def test_the_foot_sensors_carry_the_robots_weight_standing():
    env = MentorEnv(1, task=make_task("1"), seed=0)
    env.reset(seed=0)
    assert not env.sensor_view.foot_contact.any()  # a reset foot sensor has measured nothing yet
    for _ in range(50):  # the PD holds the standing pose the reset set as its target
        env.sim.step()
    env.sensors.read()
    force = env.sensor_view.foot_force
    mass = float(env.sim.model.body_mass.numpy()[: env.sim.bodies_per_env].sum())
    assert force.sum().item() == pytest.approx(mass * 9.81, rel=0.05)
    assert env.sensor_view.foot_contact.all() and (force > FOOT_CONTACT_FORCE).all()


class PoisonedEnv(MentorEnv):
    """A MentorEnv whose ground truth, as the task code reads it, is NaN: the trunk's pose and velocity
    (:meth:`_trunk`) and, after :meth:`poison_layout`, the course's gap start, size and hurdle height.
    The physics, the LiDAR and the sensors run as they do."""

    def _trunk(self):
        truth = super()._trunk()
        nan = torch.full_like(truth.x, math.nan)
        return truth._replace(
            pos=torch.full_like(truth.pos, math.nan),
            x=nan,
            z=nan,
            tilt=nan,
            over_gap=torch.zeros_like(truth.over_gap),
            forward_velocity=nan,
        )

    def poison_layout(self) -> None:
        for view in (self._gap_start, self._gap_size, self._hurdle_height):
            view.fill_(math.nan)


def _run(policy, env: MentorEnv, steps: int, *, poison: bool) -> dict:
    trainer = policy.trainer(env.device)
    obs = env.reset(seed=0)
    if poison:
        env.poison_layout()
    actions, joints, done = [], [], []
    for _ in range(steps):
        action = trainer.act_deterministic(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action.clone())
        joints.append(env._q[:, 7:].clone())
        done.append((terminated | truncated).clone())
    return {
        "action": torch.stack(actions),
        "joints": torch.stack(joints),
        "done": torch.stack(done),
        "reward": reward,
        "triggered": env.leap.trigger_step >= 0,
        "landed": env.leap.landed.clone(),
    }


@pytest.mark.slow
@pytest.mark.parametrize("result", ["paper", "paper_hurdle"])
def test_a_stage3_evaluation_runs_the_same_episodes_with_its_ground_truth_poisoned(result):
    """The leap program under the stage-3 policy reads only the sensor view: NaN in the trunk's true
    pose and velocity and in the course's layout (what only the ground truth knows) leaves every action
    and joint trajectory as it was, through the trigger and, on the hurdle, the landing reset."""
    from train.evaluation_task import evaluation_task
    from train.stage_result import load_checkpoint

    policy = load_checkpoint(ROOT / "results" / result, stage="3")
    assert policy.pmtg.leap.theta and policy.pmtg.leap.family.landing_reset == (result == "paper_hurdle")
    task = evaluation_task("3", policy.course)
    task = dataclasses.replace(
        task, gap_start=UniformCurriculum(low=2.0, high=fixed(2.2))  # near: short runs
    )
    runs = {}
    for poison in (False, True):
        cls = PoisonedEnv if poison else MentorEnv
        env = cls(2, task=task, seed=0, mentors=policy.mentor, sim_config=policy.sim, pmtg_config=policy.pmtg)
        runs[poison] = _run(policy, env, 230, poison=poison)
    clean, poisoned = runs[False], runs[True]
    assert clean["triggered"].all() and poisoned["triggered"].all()
    if result == "paper_hurdle":
        assert clean["landed"].all() and poisoned["landed"].all()  # the landing reset took place
    assert torch.isnan(poisoned["reward"]).all()  # the task code did read the poison
    # every step before an env's first episode ended in the clean run (the poisoned one ends none)
    ended = clean["done"].cumsum(0) > 0
    before = torch.cat((torch.zeros_like(ended[:1]), ended[:-1]), 0) == 0
    assert before.sum() > 300
    for name in ("action", "joints"):
        assert torch.equal(clean[name][before], poisoned[name][before]), name
    np.testing.assert_array_equal(clean["landed"].numpy(), poisoned["landed"].numpy())
