"""The mentor environment: reward, checkpoint, dropout, resets, zero copy, population, curricula."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from agile_newton.env import GOAL_DUMMY, OBS_DIM, OBS_LAYOUT, MentorEnv
from agile_newton.pmtg import PMTG, PMTGConfig
from agile_newton.robot import STANDING_POSE, joint_limits
from agile_newton.sim import SimConfig
from agile_newton.task import Schedule, final_task, fixed, make_task

TG_RANGES = PMTGConfig(frequency=(0.0, 4.0), amplitude=(0.0, 1.0), height=(-0.3, 0.3))
"""Ranges whose zero action is f = 2 Hz, I = 0.5 and h = 0."""
MENTORS = np.array([[0.5, 0.0, 0.1, 0.0, 0.3], [0.2, 0.1, 0.3, 0.05, 0.2]], np.float32)


@pytest.fixture(scope="module")
def env():
    e = MentorEnv(4, population=2, task=make_task("1"), mentors=MENTORS, seed=3)
    e.reset()
    return e


def standing_action(env, amplitude_zero=True):
    a = torch.zeros(env.num_envs, env.action_dim)
    if amplitude_zero:
        a[:, 1] = -1.0  # amplitude I = 0
    return a


def teleport(env, dx: float, *, env_ids=None):
    ids = slice(None) if env_ids is None else env_ids
    env._q[ids, 0] += dx


def test_observation_layout_and_zero_copy(env):
    assert env.obs.shape == (4, OBS_DIM) and OBS_DIM == 437
    assert env.obs.data_ptr() == env._obs_wp.ptr
    assert OBS_LAYOUT["lidar"][1] - OBS_LAYOUT["lidar"][0] == 400
    lidar = env.obs[:, slice(*OBS_LAYOUT["lidar"])]
    assert torch.all((lidar >= 0) & (lidar <= 1))
    # the straight-down ray sees the ground beneath the trunk, not a miss
    assert torch.all(lidar[:, 0] < 0.2)


def test_mentor_target_formula(env):
    env.reset()
    cp = env.mentor_target()
    gx, gs = env._gap_start, env._gap_size
    m = torch.as_tensor(MENTORS).repeat_interleave(2, dim=0)
    torch.testing.assert_close(cp[:, 0], gx + gs * m[:, 0] + m[:, 1])
    torch.testing.assert_close(cp[:, 2], 0.3 + gs * m[:, 2] + m[:, 3])
    torch.testing.assert_close(env.target, cp)
    # stage 1 at progress 0: g_x = 2.0, g_s = 0.3
    torch.testing.assert_close(gx, torch.full((4,), 2.0))
    torch.testing.assert_close(gs, torch.full((4,), 0.3))
    assert cp[0, 0].item() == pytest.approx(2.0 + 0.3 * 0.5)


def test_progress_reward_sign(env):
    env.reset()
    teleport(env, 0.2)
    _, reward, *_ = env.step(standing_action(env))
    assert torch.all(reward > 0.1)
    teleport(env, -0.4)
    _, reward, *_ = env.step(standing_action(env))
    assert torch.all(reward < -0.1)


def test_bonus_paid_once_then_target_is_track_end(env):
    env.reset()
    cp = env.mentor_target()
    radius = env._env_mentor[:, 4]
    # just outside the radius: no bonus
    env._q[:, 0] = cp[:, 0] - radius - 0.05
    env._q[:, 2] = cp[:, 2]
    _, _, _, _, info = env.step(standing_action(env))
    assert not info["mentor_target_reached"].any()
    # inside: bonus once
    env._q[:, 0] = cp[:, 0]
    env._q[:, 2] = cp[:, 2]
    _, reward, _, _, info = env.step(standing_action(env))
    assert info["mentor_target_reached"].all()
    progress_part = reward - env.task.mentor_target_bonus
    assert torch.all((progress_part > 0.0) & (progress_part < 0.5))
    torch.testing.assert_close(env.target, torch.tensor([[6.0, 0.0, 0.3]]).expand(4, 3))
    _, reward, _, _, info = env.step(standing_action(env))
    assert not info["mentor_target_reached"].any() and torch.all(reward < 1.0)


def test_dropout_all_or_nothing():
    goal = slice(*OBS_LAYOUT["goal"])
    always = MentorEnv(2, task=dataclasses.replace(make_task("1"), dropout=fixed(1.0)))
    never = MentorEnv(2, task=make_task("1"))
    for e in (always, never):
        e.reset()
    dummy = torch.tensor(GOAL_DUMMY).expand(2, 3)
    for _ in range(3):
        obs, *_ = always.step(standing_action(always))
        torch.testing.assert_close(obs[:, goal], dummy)
        obs, *_ = never.step(standing_action(never))
        assert torch.all(obs[:, goal][:, 0] > 1.0)  # the true distance to the checkpoint



def test_one_observation_and_one_dropout_draw_per_step():
    env = MentorEnv(4, task=dataclasses.replace(make_task("1"), dropout=fixed(0.5)))
    env.reset(seed=0)
    draws = []
    rand = env.streams.rand
    env.streams.rand = lambda *shape: draws.append(shape) or rand(*shape)
    env.step(standing_action(env))
    assert draws == [(4,), (2, 4)]  # the dropout, then the course draws of the envs that reset
    env._q[2, 0] = float("nan")  # env 2 ends this step and resets
    draws.clear()
    obs, _, terminated, _, info = env.step(standing_action(env))
    assert terminated.tolist() == [False, False, True, False]
    assert draws == [(4,), (2, 4)]  # still one dropout draw
    # the envs that went on show the observation written once, with the step's dropout
    torch.testing.assert_close(obs[[0, 1, 3]], info["final_obs"][[0, 1, 3]])
    assert not torch.equal(obs[2], info["final_obs"][2])

def test_only_done_envs_reset_and_nan_is_isolated(env):
    env.reset()
    for _ in range(3):
        env.step(standing_action(env))
    before_q = env._q.clone()
    before_steps = env.episode_step.clone()
    env._q[2, 0] = float("nan")
    obs, reward, terminated, truncated, info = env.step(standing_action(env))
    assert terminated.tolist() == [False, False, True, False]
    assert info["nonfinite"].tolist() == [False, False, True, False]
    assert torch.isfinite(obs).all() and torch.isfinite(reward).all()
    assert env.episode_step.tolist() == [before_steps[0] + 1, before_steps[1] + 1, 0, before_steps[3] + 1]
    np.testing.assert_allclose(env._q[2].numpy(), env.sim.initial_q.numpy()[2], atol=1e-6)
    # the other envs kept moving from where they were
    assert torch.allclose(env._q[[0, 1, 3], :2], before_q[[0, 1, 3], :2], atol=0.05)
    # and the reset env simulates normally afterwards
    for _ in range(3):
        _, _, terminated, *_ = env.step(standing_action(env))
    assert not terminated.any() and torch.isfinite(env._q).all()


def test_a_buffer_overflow_ends_the_episode_as_a_physics_fault():
    # 8 constraint rows per world: a robot standing on its 4 toes needs 16
    e = MentorEnv(2, population=2, task=make_task("1"), sim_config=SimConfig(njmax=8))
    e._initial_q[1, 2] = 2.0  # env 1 starts 2 m up and is still in the air after 0.3 s
    e.reset()
    for _ in range(30):
        _, reward, terminated, truncated, info = e.step(standing_action(e))
        if terminated.any():
            break
    assert terminated.tolist() == [True, False] and not truncated.any()
    assert info["overflow"].tolist() == [True, False]
    for ending in ("nonfinite", "fell_into_gap", "fell_over", "success", "cleared_gap"):
        assert not info[ending].any(), ending
    assert reward[0] == 0.0
    assert e.episode_step[0] == 0  # env 0 was reset
    stats = e.episode_statistics()
    assert stats["episodes"].tolist() == [1.0, 0.0]
    assert stats["overflow_rate"][0] == 1.0 and np.isnan(stats["overflow_rate"][1])


def test_a_normal_world_ends_no_episode_by_overflow(env):
    env.reset()
    env.episode_statistics()
    for _ in range(20):
        _, _, terminated, _, info = env.step(standing_action(env))
        assert not info["overflow"].any() and not terminated.any()
    env._q[1, 0] = 6.1  # env 1 stands past the course end: one episode of member 0 ends
    _, _, terminated, _, info = env.step(standing_action(env))
    assert info["success"].tolist() == [False, True, False, False] and terminated.tolist() == [
        False,
        True,
        False,
        False,
    ]
    assert not info["overflow"].any()
    stats = env.episode_statistics()
    assert stats["episodes"].tolist() == [1.0, 0.0] and stats["overflow_rate"][0] == 0.0


def test_fall_into_gap_terminates(env):
    env.reset()
    env._q[1, 0] = env._gap_start[1] + 0.5 * env._gap_size[1]
    env._q[1, 2] = -0.1
    _, _, terminated, _, info = env.step(standing_action(env))
    assert info["fell_into_gap"].tolist() == [False, True, False, False]
    assert terminated[1]


def test_tipping_over_above_the_gap_is_a_fall_into_it(env):
    env.reset()
    env._q[:2, 0] = env._gap_start[:2] + 0.5 * env._gap_size[:2]  # envs 0, 1 above their gap
    env._q[:, 3:7] = torch.tensor([0.0, math.sin(0.75), 0.0, math.cos(0.75)])  # pitched 1.5 rad
    _, _, terminated, _, info = env.step(standing_action(env))
    assert info["fell_into_gap"].tolist() == [True, True, False, False]
    assert info["fell_over"].tolist() == [False, False, True, True]
    assert terminated.all()


def test_time_limit_truncates():
    task = dataclasses.replace(make_task("1"), episode_seconds=0.05)
    e = MentorEnv(2, task=task)
    e.reset()
    flags = []
    for _ in range(5):
        _, _, terminated, truncated, info = e.step(standing_action(e))
        flags.append((terminated.any().item(), truncated.all().item()))
        if truncated.all():
            final_len = info["episode_length"]
    assert flags[4] == (False, True)
    assert final_len.tolist() == [5, 5]
    assert e.episode_step.tolist() == [0, 0]


def test_population_groups_have_their_own_mentor(env):
    em = env._env_mentor
    torch.testing.assert_close(em[:2], torch.as_tensor(MENTORS[0]).expand(2, 5))
    torch.testing.assert_close(em[2:], torch.as_tensor(MENTORS[1]).expand(2, 5))
    r = env.mentor_target()
    assert not torch.allclose(r[0], r[2])


def test_curricula_values():
    s1, s2, s3 = make_task("1"), make_task("2"), make_task("3")
    assert [s1.curriculum_at(p)["gap_size_high"] for p in (0, 0.5, 1)] == pytest.approx([0.3, 0.6, 0.9])
    assert [s2.curriculum_at(p)["gap_start_high"] for p in (0, 0.5, 1)] == pytest.approx([2.0, 2.5, 3.0])
    assert [s3.curriculum_at(p)["dropout"] for p in (0, 0.5, 1)] == pytest.approx([0.0, 0.5, 1.0])
    assert s1.curriculum_at(0.7)["gap_start_high"] == 2.0
    final = final_task(s3)
    assert final.curriculum_at(0.0) == final.curriculum_at(1.0)
    assert final.curriculum_at(0.0)["dropout"] == 1.0
    assert Schedule(start=1.0, end=3.0).at(2.0) == 3.0


def test_curriculum_reaches_the_sampled_layout():
    e = MentorEnv(8, task=make_task("2"), seed=1)
    e.set_progress(1.0)
    e.reset()
    assert torch.all((e._gap_start >= 2.0) & (e._gap_start <= 3.0))
    assert e._gap_start.std() > 0.05
    torch.testing.assert_close(e._gap_size, torch.full((8,), 0.9))
    with pytest.raises(ValueError, match="progress"):
        e.set_progress(1.5)


def test_bad_construction_raises():
    with pytest.raises(ValueError, match="num_envs"):
        MentorEnv(0)
    with pytest.raises(ValueError, match="divide"):
        MentorEnv(3, population=2)
    with pytest.raises(ValueError, match="mentors"):
        MentorEnv(2, population=2, mentors=np.ones((3, 5)))


def test_pmtg_phase_and_standing_pose():
    pmtg = PMTG(3, device=torch.device("cpu"), config=TG_RANGES)
    out = torch.zeros(3, 12)
    a = torch.zeros(3, 15)
    a[:, 0] = 0.0  # f = 2 Hz
    a[:, 1] = -1.0  # I = 0
    for _ in range(10):
        pmtg.step(a, 0.01, out)
    assert pmtg.phase[0].item() == pytest.approx(2 * math.pi * 2.0 * 0.1, rel=1e-5)
    torch.testing.assert_close(out, torch.tensor(STANDING_POSE).expand(3, 12))
    obs = pmtg.observation()
    assert torch.all((obs >= 0) & (obs <= 1))
    extreme = torch.tensor([[1.0] * 15, [-1.0] * 15, [1.0, 1.0, -1.0] + [-1.0, 1.0] * 6])
    lower, upper = joint_limits()
    for _ in range(30):
        pmtg.step(extreme, 0.01, out)
        assert torch.all(out >= torch.as_tensor(lower) - 1e-6) and torch.all(
            out <= torch.as_tensor(upper) + 1e-6
        )


def test_pmtg_swing_moves_feet_in_opposite_phase():
    pmtg = PMTG(1, device=torch.device("cpu"), config=TG_RANGES)
    out = torch.zeros(1, 12)
    a = torch.zeros(1, 15)
    a[:, 0] = -1.0  # f = 0: phase stays 0
    a[:, 1] = 1.0  # I = 1
    pmtg.step(a, 0.01, out)
    hips = out[0, 1::3]
    # FR and RL at phase pi (swing start), FL and RR at 0 (stance start): a trot
    assert hips[0].item() == pytest.approx(hips[3].item())
    assert hips[1].item() == pytest.approx(hips[2].item())
    assert hips[1] < hips[0]  # the stance-start legs are forward (smaller hip angle)


def test_zero_action_is_a_forward_trot():
    """The TG ranges are centred on a running gait: zero actions move the robot forward upright."""
    env = MentorEnv(2, task=make_task("1"), seed=0)
    env.reset()
    for _ in range(100):  # 1 s
        _, _, terminated, _, info = env.step(torch.zeros(2, env.action_dim))
        assert not terminated.any()
    assert torch.all(info["trunk_x"] > 0.3)


def test_the_sims_graph_gives_the_same_episodes_through_resets_and_new_gaps():
    """Graph replay on and off: the same observations and rewards over episodes that end and
    restart on new gap positions (the course's shapes move between replays)."""
    task = dataclasses.replace(make_task("2"), episode_seconds=0.05)

    def run(graph: bool):
        env = MentorEnv(3, task=task, seed=5, sim_config=SimConfig(graph=graph))
        obs = env.reset(seed=5)
        generator = torch.Generator().manual_seed(0)
        out = [obs.clone()]
        for _ in range(14):  # three episodes of 5 steps
            obs, reward, *_ = env.step(torch.rand(3, env.action_dim, generator=generator) * 2.0 - 1.0)
            out += [obs.clone(), reward.clone()]
        return out, env.course.gap_start.numpy()

    (with_graph, gaps), (without, gaps_plain) = run(True), run(False)
    np.testing.assert_array_equal(gaps, gaps_plain)
    for a, b in zip(with_graph, without, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_physics_randomization_draws_friction_and_trunk_mass_per_env_at_its_reset():
    from agile_newton.task import PhysicsRandomization

    plain_task = make_task("1")
    drawn = PhysicsRandomization(friction=(0.4, 1.0), trunk_mass=(-0.5, 1.0))
    task = dataclasses.replace(plain_task, randomization=drawn)
    plain, env = (MentorEnv(4, population=2, task=t, seed=3) for t in (plain_task, task))
    plain.reset(seed=3)
    env.reset(seed=3)
    base = float(plain.trunk_mass[0])
    assert torch.equal(plain.friction, torch.full((4,), 0.5)) and (plain.trunk_mass == base).all()
    assert ((env.friction >= 0.4) & (env.friction <= 1.0)).all() and len(set(env.friction.tolist())) == 4
    added = env.trunk_mass - base
    assert ((added >= -0.5 - 1e-5) & (added <= 1.0 + 1e-5)).all()
    # the solver simulates them: every geom of a world has its env's friction, its trunk its mass
    geom = env.sim.solver.mjw_model.geom_friction.numpy()[..., 0]
    np.testing.assert_allclose(geom, env.friction.numpy()[:, None].repeat(geom.shape[1], 1), rtol=1e-6)
    np.testing.assert_allclose(
        env.sim.solver.mjw_model.body_mass.numpy()[:, 1], env.trunk_mass.numpy(), rtol=1e-6
    )
    # their own stream: the gap layouts are the ones drawn without them
    assert torch.equal(env._gap_start, plain._gap_start) and torch.equal(env._gap_size, plain._gap_size)
    # an env's reset draws its own again, the others keep theirs
    before = env.friction.clone()
    env._mask.copy_(torch.tensor([True, False, False, False]))
    env._reset_masked()
    assert env.friction[0] != before[0] and torch.equal(env.friction[1:], before[1:])
    assert final_task(task).randomization == PhysicsRandomization()  # evaluations keep the simulation's
    with pytest.raises(ValueError, match="randomization.friction"):
        PhysicsRandomization(friction=(1.0, 0.4))
