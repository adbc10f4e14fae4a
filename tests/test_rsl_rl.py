"""rsl_rl adapter: OnPolicyRunner trains on the mentor task; observation copies, time-outs, statistics."""

import dataclasses

import pytest
import torch
from rsl_rl.runners import OnPolicyRunner

from agile_newton.env import OBS_DIM, MentorEnv
from agile_newton.learn.ppo import PPOConfig
from agile_newton.pmtg import ACTION_DIM
from agile_newton.task import make_task
from benchmarks.rsl_rl_env import RslRlMentorEnv, runner_config

EPISODE_STEPS = 3
TINY = PPOConfig(num_steps_per_env=4, num_learning_epochs=1, num_mini_batches=1, policy_hidden_dims=(16,),
                 value_hidden_dims=(16,))


@pytest.fixture(scope="module")
def task():
    return dataclasses.replace(make_task("1"), episode_seconds=EPISODE_STEPS * 0.01)


def test_runner_trains_two_iterations(task, device, tmp_path, capsys):
    env = RslRlMentorEnv(MentorEnv(2, task=task, device=device, seed=0), seed=0)
    runner = OnPolicyRunner(env, runner_config(TINY), log_dir=str(tmp_path), device=device)
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    statistics = []
    runner.iteration_callbacks.append(lambda *_: statistics.append(env.episode_statistics()))
    runner.learn(2)
    assert runner.current_learning_iteration == 1
    assert env.env.total_env_steps == 2 * 2 * TINY.num_steps_per_env
    assert any(not torch.equal(a, b) for a, b in zip(before, runner.alg.actor.parameters(), strict=True))
    # 3-step episodes in 4-step rollouts: 2 envs finish 2 episodes each over 8 steps
    assert sum(s["count"] for s in statistics) == 4
    assert all(s["success_rate"] == 0.0 for s in statistics)
    assert (tmp_path / "model_1.pt").is_file()
    policy = runner.get_inference_policy(device=device)
    with torch.inference_mode():
        actions = policy(env.get_observations())
    assert actions.shape == (2, ACTION_DIM) and torch.isfinite(actions).all()
    capsys.readouterr()


def test_step_returns_copies_and_time_outs(task, device):
    env = RslRlMentorEnv(MentorEnv(2, task=task, device=device, seed=1), seed=1)
    assert env.num_envs == 2 and env.num_actions == ACTION_DIM and env.max_episode_length == EPISODE_STEPS
    first = env.get_observations()
    assert first["policy"].shape == (2, OBS_DIM)
    kept = first["policy"].clone()
    actions = torch.zeros(2, ACTION_DIM, device=env.device)
    for step in range(1, EPISODE_STEPS + 1):
        obs, rewards, dones, extras = env.step(actions)
        assert rewards.shape == (2,) and dones.shape == (2,)
        assert obs["policy"].data_ptr() != env.env.obs.data_ptr()
        expected = step == EPISODE_STEPS
        assert dones.tolist() == [int(expected)] * 2
        assert extras["time_outs"].tolist() == [expected] * 2
        assert extras["final_obs"]["policy"].shape == (2, OBS_DIM)
    torch.testing.assert_close(first["policy"], kept)  # the env's in-place updates do not reach old copies
    stats = env.episode_statistics()
    assert stats["count"] == 2 and stats["success_rate"] == 0.0
    assert env.episode_statistics()["count"] == 0


def test_random_episode_lengths_reach_the_env(task, device):
    env = RslRlMentorEnv(MentorEnv(2, task=task, device=device, seed=2), seed=2)
    env.episode_length_buf = torch.full((2,), EPISODE_STEPS - 1, dtype=torch.long, device=env.device)
    _, _, dones, extras = env.step(torch.zeros(2, ACTION_DIM, device=env.device))
    assert dones.tolist() == [1, 1] and extras["time_outs"].all()


def test_population_must_be_one(task):
    with pytest.raises(ValueError, match="population"):
        RslRlMentorEnv(MentorEnv(2, population=2, task=task))
