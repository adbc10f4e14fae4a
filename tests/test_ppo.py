"""PPO: learns the toy task, keeps members independent, bootstraps truncations, round-trips state."""

import io

import pytest
import torch
from toy_env import PointMassEnv

from agile_newton.learn.first_episodes import run_first_episodes
from agile_newton.learn.optimizer import PopulationAdam, clip_grad_norm_per_member_
from agile_newton.learn.ppo import PPOConfig
from agile_newton.learn.runner import ppo_rollout
from agile_newton.learn.trainer import PPOTrainer as PPO

torch.set_num_threads(1)

SMALL = dict(
    num_steps_per_env=8,
    num_learning_epochs=2,
    num_mini_batches=2,
    proprio_hidden_dims=(32,),
    policy_hidden_dims=(32, 32),
    value_hidden_dims=(32, 32),
)


def make_ppo(env: PointMassEnv, seed: int = 0, **overrides) -> PPO:
    return PPO.for_env(env, config=PPOConfig(**{**SMALL, **overrides}), seed=seed)


def test_learns_toy_task_to_near_optimum(device):
    env = PointMassEnv(64, seed=0, device=device)
    eval_env = PointMassEnv(256, seed=1, device=device)
    optimum = run_first_episodes(eval_env, eval_env.optimal_actions, horizon=50, seed=2).per_member(1)
    ppo = make_ppo(
        env,
        num_steps_per_env=16,
        num_learning_epochs=5,
        proprio_hidden_dims=(64,),
        policy_hidden_dims=(64, 64),
        value_hidden_dims=(128, 64),
    )
    obs = env.reset(seed=0)
    for _ in range(10):
        obs, _ = ppo.train_iteration(env, obs)
    result = ppo.evaluate(eval_env, horizon=50, seed=2)
    # The scripted controller is time-optimal (return about 1.94); a policy that reaches the target
    # in time scores within target_radius (0.1) of it, one that never moves scores 0.
    assert result["return_mean"].item() >= 0.97 * optimum["return_mean"].item(), (result, optimum)
    assert result["success_rate"].item() >= 0.95


def test_members_learn_only_from_their_own_envs(device):
    """Changing member 0's data changes member 0's update and leaves member 1's bit for bit."""
    trained = []
    for perturb in (False, True):
        env = PointMassEnv(8, population=2, seed=0, device=device)
        ppo = make_ppo(env)
        obs = ppo_rollout(ppo, env, env.reset(seed=0))
        if perturb:
            ppo.storage.rewards[:, :4] += 5.0 * torch.randn(
                8, 4, generator=torch.Generator().manual_seed(1)
            ).to(device)
            ppo.storage.observations[:, :4] *= -1.0
            ppo.compute_returns(obs)
        ppo.update()
        trained.append(ppo)
    a, b = trained
    for name, x in a.actor_critic.state_dict().items():
        assert torch.equal(x[1], b.actor_critic.state_dict()[name][1]), name
    assert not torch.equal(a.actor_critic.log_std[0], b.actor_critic.log_std[0])
    assert a.learning_rate[1] == b.learning_rate[1]


def test_adaptive_learning_rate_is_per_member(device):
    env = PointMassEnv(8, population=2, seed=0, device=device)
    ppo = make_ppo(env, num_learning_epochs=1, num_mini_batches=1)
    ppo_rollout(ppo, env, env.reset(seed=0))
    ppo.storage.action_mean[:, :4] += 1.0  # member 0's behaviour policy looks far from its current one
    metrics = ppo.update()
    lr = ppo.config.learning_rate
    assert metrics["kl"][0] > 2 * ppo.config.desired_kl > metrics["kl"][1]
    torch.testing.assert_close(ppo.learning_rate.cpu(), torch.tensor([lr / 1.5, lr * 1.5]))


def test_gradient_clipping_is_per_member():
    weight = torch.zeros(2, 3, 4, requires_grad=True)
    bias = torch.zeros(2, 4, requires_grad=True)
    weight.grad = torch.stack((torch.full((3, 4), 10.0), torch.full((3, 4), 0.01)))
    bias.grad = torch.stack((torch.full((4,), 10.0), torch.full((4,), 0.01)))
    small_before = (weight.grad[1].clone(), bias.grad[1].clone())
    norms = clip_grad_norm_per_member_([weight, bias], max_norm=1.0)
    torch.testing.assert_close(norms, torch.tensor([10.0 * 4.0, 0.01 * 4.0]))
    clipped = torch.cat((weight.grad[0].flatten(), bias.grad[0].flatten())).norm()
    torch.testing.assert_close(clipped, torch.tensor(1.0), atol=1e-5, rtol=0)
    assert torch.equal(weight.grad[1], small_before[0]) and torch.equal(bias.grad[1], small_before[1])


def test_population_adam_matches_torch_adam_per_member():
    generator = torch.Generator().manual_seed(0)
    init = torch.randn(2, 3, 4, generator=generator)
    lrs = [1e-2, 3e-3]
    param = torch.nn.Parameter(init.clone())
    optimizer = PopulationAdam([param], torch.tensor(lrs))
    references = [torch.nn.Parameter(init[p].clone()) for p in range(2)]
    torch_adams = [torch.optim.Adam([references[p]], lr=lrs[p]) for p in range(2)]
    for _ in range(5):
        grad = torch.randn(2, 3, 4, generator=generator)
        param.grad = grad.clone()
        optimizer.step()
        for p in range(2):
            references[p].grad = grad[p].clone()
            torch_adams[p].step()
    for p in range(2):
        torch.testing.assert_close(param.data[p], references[p].data)


def test_gae_bootstraps_truncation_but_not_termination():
    gamma, lam = 0.9, 0.8
    env = PointMassEnv(2, seed=0)
    ppo = make_ppo(env, num_steps_per_env=3, gamma=gamma, lam=lam)
    obs = env.reset(seed=0)
    final_obs = torch.randn(2, env.obs_dim)
    rewards = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    terminated = torch.tensor([[False, False], [False, True], [False, False]])
    truncated = torch.tensor([[False, False], [True, False], [False, False]])
    for t in range(3):
        ppo.act(obs)
        ppo.process_step(rewards[t], terminated[t], truncated[t], {"final_obs": final_obs})
    last_obs = torch.randn(2, env.obs_dim)
    ppo.compute_returns(last_obs)

    def value(x):
        return ppo.actor_critic.value(ppo.normalizer(x.view(1, 2, -1))).view(-1).detach()

    values = ppo.storage.values
    expected_rewards = rewards.clone()
    expected_rewards[1, 0] += gamma * value(final_obs)[0]
    torch.testing.assert_close(ppo.storage.rewards, expected_rewards)
    done = (terminated | truncated).float()
    advantages = torch.zeros(3, 2)
    next_value, running = value(last_obs), torch.zeros(2)
    for t in reversed(range(3)):
        delta = expected_rewards[t] + gamma * (1 - done[t]) * next_value - values[t]
        running = delta + gamma * lam * (1 - done[t]) * running
        advantages[t] = running
        next_value = values[t]
    torch.testing.assert_close(ppo.storage.advantages, advantages)
    torch.testing.assert_close(ppo.storage.returns, advantages + values)
    # Terminated env 1 at t=1: its advantage is the plain one-step TD error.
    torch.testing.assert_close(ppo.storage.advantages[1, 1], rewards[1, 1] - values[1, 1])


def test_state_dict_round_trip_gives_identical_actions(device):
    env = PointMassEnv(8, population=2, seed=0, device=device)
    ppo = make_ppo(env, seed=0)
    obs = env.reset(seed=0)
    for _ in range(2):
        obs, _ = ppo.train_iteration(env, obs)
    buffer = io.BytesIO()
    torch.save(ppo.state_dict(), buffer)
    buffer.seek(0)
    restored = make_ppo(PointMassEnv(8, population=2, seed=5, device=device), seed=123)
    restored.load_state_dict(torch.load(buffer))
    assert torch.equal(restored.act_deterministic(obs), ppo.act_deterministic(obs))
    assert torch.equal(restored.act(obs), ppo.act(obs))
    assert torch.equal(restored.learning_rate, ppo.learning_rate)


def test_warm_start_all_members_from_one(device):
    env = PointMassEnv(8, population=2, seed=0, device=device)
    source = make_ppo(env, seed=0)
    obs = env.reset(seed=0)
    for _ in range(2):
        obs, _ = source.train_iteration(env, obs)
    target_env = PointMassEnv(12, population=3, seed=0, device=device)
    target = make_ppo(target_env, seed=7)
    target.load_member_state_dict(source.member_state_dict(1))
    expected = source.act_deterministic(obs)[4:]
    actions = target.act_deterministic(obs[4:].repeat(3, 1)).view(3, 4, -1)
    for p in range(3):
        torch.testing.assert_close(actions[p], expected)
    assert torch.equal(target.learning_rate.cpu(), torch.full((3,), target.config.learning_rate))


def test_a_zero_output_gain_starts_the_mean_at_zero_and_then_learns(device):
    env = PointMassEnv(8, population=2, seed=0, device=device)
    ppo = make_ppo(env, seed=0, policy_output_gain=0.0)
    obs = env.reset(seed=0)
    assert torch.equal(ppo.act_deterministic(obs), torch.zeros(8, env.action_dim, device=device))
    default = make_ppo(env, seed=0)
    assert default.act_deterministic(obs).abs().max() > 0.0
    for _ in range(2):
        obs, _ = ppo.train_iteration(env, obs)
    assert ppo.act_deterministic(obs).abs().max() > 0.0  # the gradient reaches the zero layer
    with pytest.raises(ValueError, match="--ppo.policy-output-gain must be"):
        PPOConfig(policy_output_gain=-1.0).validate()


def test_seeds_repeat_and_differ():
    def train(seed):
        env = PointMassEnv(8, population=2, seed=0)
        ppo = make_ppo(env, seed=seed)
        obs = env.reset(seed=0)
        for _ in range(2):
            obs, _ = ppo.train_iteration(env, obs)
        return ppo.actor_critic.policy.layers[0].weight.detach()

    first, again, other = train(0), train(0), train(1)
    assert torch.equal(first, again)
    assert not torch.allclose(first, other)
    assert not torch.allclose(first[0], first[1])


def test_update_returns_per_member_metrics(device):
    env = PointMassEnv(8, population=2, seed=0, device=device)
    ppo = make_ppo(env)
    _, metrics = ppo.train_iteration(env, env.reset(seed=0))
    expected = {
        "surrogate_loss",
        "value_loss",
        "entropy",
        "kl",
        "clip_fraction",
        "grad_norm",
        "learning_rate",
        "action_std",
        "action_std_x",
        "action_std_y",
        "update_s",
    }
    episodes = {"count", "return_mean", "return_max", "length_mean", "success_rate"}  # NaN: none ended
    assert set(metrics) == expected | episodes
    for key, value in metrics.items():
        assert value.shape == (2,) and (key in episodes or torch.isfinite(value).all())
    std = ppo.actor_critic.action_std.detach()
    torch.testing.assert_close(metrics["action_std_y"], std[:, 1])  # the part (1, 2) of the layout


def test_episode_statistics_per_member():
    env = PointMassEnv(4, population=2, seed=0)
    ppo = make_ppo(env, num_steps_per_env=3)
    obs = env.reset(seed=0)
    no = torch.zeros(4, dtype=torch.bool)
    steps = [
        (torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([True, False, False, False])),
        (torch.tensor([1.0, 1.0, 1.0, 1.0]), torch.tensor([False, True, False, False])),
        (torch.tensor([5.0, 5.0, 5.0, 5.0]), torch.tensor([True, False, False, False])),
    ]
    for reward, terminated in steps:
        ppo.act(obs)
        ppo.process_step(reward, terminated, no, {"success": terminated})
    stats = ppo.episode_statistics()
    assert stats["count"].tolist() == [3.0, 0.0]
    assert stats["return_mean"][0].item() == pytest.approx((1 + 3 + 6) / 3)
    assert stats["return_max"][0].item() == 6.0
    assert stats["length_mean"][0].item() == pytest.approx((1 + 2 + 2) / 3)
    assert stats["success_rate"][0].item() == 1.0
    assert torch.isnan(stats["return_mean"][1])
    assert ppo.episode_statistics()["count"].tolist() == [0.0, 0.0]
