"""The teacher: a leap program read as policy actions, returns of recorded episodes, the fit, the CLI."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from agile_newton.leap_program import LeapFamily
from agile_newton.learn import PPOConfig, make_trainer
from agile_newton.learn.imitation import ImitationConfig, discounted_returns, fit_demonstrations
from agile_newton.pmtg import GAIT_DIM, PMTG, PMTGConfig
from train import teach

BASE = tuple(float(v) for v in np.linspace(-0.6, 0.6, GAIT_DIM))
SMALL = PPOConfig(num_steps_per_env=4, lidar_hidden_dims=(8, 4), proprio_hidden_dims=(16,),
                  policy_hidden_dims=(16,), value_hidden_dims=(16,), init_noise_std=0.1)


def test_a_gait_program_reads_as_the_action_that_gives_its_targets():
    config = PMTGConfig(leg_offsets=(0.0, 0.0, 0.5, 0.5), gait=BASE)
    generator = torch.Generator().manual_seed(0)
    other = torch.tensor(BASE) + 0.3 * torch.randn(5, GAIT_DIM, generator=generator)
    with_base, with_other = (PMTG(5, device=torch.device("cpu"), config=config) for _ in range(2))
    with_other.set_gait(other)
    phase = torch.rand(5, generator=generator) * 2 * math.pi
    for pmtg in (with_base, with_other):
        pmtg.phase.copy_(phase)
    for _ in range(3):
        action = with_base.action_for_gait(with_other.gait, 0.01)
        a, b = torch.zeros(5, 12), torch.zeros(5, 12)
        with_base.step(action, 0.01, a)
        with_other.step(torch.zeros(5, 15), 0.01, b)
        torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
        torch.testing.assert_close(with_base.phase, with_other.phase, rtol=0, atol=1e-6)
    same = with_base.action_for_gait(with_base.gait, 0.01)
    torch.testing.assert_close(same, torch.zeros_like(same), rtol=0, atol=1e-6)


def test_returns_restart_after_an_episode_ends_and_are_not_bootstrapped():
    rewards = torch.tensor([[1.0], [1.0], [1.0], [1.0]])
    terminated = torch.tensor([[False], [True], [False], [False]])
    truncated = torch.tensor([[False], [False], [False], [True]])
    returns = discounted_returns(rewards, terminated, truncated, gamma=0.5)
    torch.testing.assert_close(returns[:, 0], torch.tensor([1.5, 1.0, 1.5, 1.0]))


def _env():
    from agile_newton.env import MentorEnv

    return MentorEnv(2, seed=0)


def test_the_fit_moves_the_policy_mean_and_the_critic_to_the_demonstrations():
    env = _env()
    trainer = make_trainer("ppo", env, config=SMALL, seed=0)
    generator = torch.Generator().manual_seed(1)
    obs = torch.randn(512, env.obs_dim, generator=generator) * 3.0 + 1.0
    actions = torch.tanh(obs[:, :15])
    returns = obs[:, 0].clone()
    std = trainer.actor_critic.action_std.clone()

    def errors():
        x = trainer.normalizer(obs[None])
        with torch.no_grad():
            return (
                float((trainer.actor_critic.action_mean(x)[0] - actions).square().mean()),
                float((trainer.actor_critic.value(x)[0] - returns).square().mean()),
            )

    before = errors()
    config = ImitationConfig(epochs=60, batch_size=128)
    fit = fit_demonstrations(trainer, obs, actions, returns, config=config)
    after = errors()
    assert after[0] < 0.5 * before[0] and after[1] < 0.5 * before[1], (before, after)
    assert fit["samples"] == 512 and fit["action_mse"] == pytest.approx(after[0], rel=0.5)
    torch.testing.assert_close(trainer.normalizer.mean[0], obs.mean(0), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(trainer.actor_critic.action_std, std)


def test_bad_options_are_option_errors(tmp_path):
    from agile_newton.errors import OptionError

    program = tmp_path / "p.json"
    for options, match in (({"noise_std": -1.0}, "--noise-std"), ({"gap_starts": (2.0, 5.8)}, "--gap-starts"),
                           ({"imitation": ImitationConfig(epochs=0)}, "--imitation.epochs")):
        with pytest.raises(OptionError, match=match):
            dataclasses.replace(teach.TeachArgs(program=program), **options).validate()


def _program(path):
    family = LeapFamily()
    data = {
        "pmtg": {"leg_offsets": [0.0, 0.0, 0.5, 0.5], "gait": list(BASE)},
        "leap": {"family": dataclasses.asdict(family), "theta": [0.0] * family.dim},
    }
    path.write_text(json.dumps(data))
    return path


@pytest.mark.slow
def test_teach_writes_a_student_that_a_stage_can_start_from(tmp_path, capsys):
    out = tmp_path / "teach"
    teach.main(["--program", str(_program(tmp_path / "best.json")), "--out", str(out), "--num-envs", "2",
                "--seconds", "0.05", "--eval-episodes", "1", "--gap-size", "0.5", "--imitation.epochs", "1",
                "--ppo.num-steps-per-env", "4"])
    saved = json.loads((out / "teach.json").read_text())
    assert saved["recording"]["env_steps"] == 10 and saved["fit"]["samples"] == 10
    assert set(saved["evaluation"]) == {"1", "2"}
    assert "student in" in capsys.readouterr().out
    from train.stage_result import load_checkpoint

    student = load_checkpoint(out / "stage_1" / "best.pt")
    assert student.stage == "1" and student.pmtg.gait == BASE
