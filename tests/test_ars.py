"""ARS V2-t: learns the toy task, implements the update formula, keeps members independent."""

import io

import numpy as np
import torch
from toy_env import PointMassEnv

from agile_newton.learn.ars import ARSConfig
from agile_newton.learn.first_episodes import run_first_episodes
from agile_newton.learn.trainer import ARSTrainer as ARS
from agile_newton.seeding import MemberStreams

torch.set_num_threads(1)


class BanditEnv:
    """One-step episodes with a constant observation; reward -|a - target_p|^2 for member p's envs."""

    obs_dim = 3
    action_dim = 2
    obs_layout = {"lidar": (0, 3)}
    first_member = 0

    def __init__(self, population: int, envs_per_member: int, targets: torch.Tensor, device: str = "cpu"):
        self.population = population
        self.num_envs = population * envs_per_member
        self.device = torch.device(device)
        obs = torch.randn(self.num_envs, self.obs_dim, generator=torch.Generator().manual_seed(0))
        self.obs = obs.to(self.device)
        self.targets = targets.to(self.device).repeat_interleave(envs_per_member, dim=0)

    def reset(self, *, seed=None):
        return self.obs.clone()

    def step(self, actions):
        reward = -(actions - self.targets).square().sum(-1)
        done = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        return self.obs.clone(), reward, done, ~done, {"final_obs": self.obs.clone()}


class CountingEnv:
    """Env i's first episode terminates after i + 1 steps with reward 1 per step; later steps pay 100."""

    obs_dim = 1
    action_dim = 1
    obs_layout = {"lidar": (0, 1)}
    first_member = 0

    def __init__(self, num_envs: int):
        self.num_envs = num_envs
        self.population = 1
        self.device = torch.device("cpu")

    def reset(self, *, seed=None):
        self.t = 0
        return torch.zeros(self.num_envs, 1)

    def step(self, actions):
        self.t += 1
        index = torch.arange(self.num_envs)
        first = self.t <= index + 1
        reward = torch.where(first, 1.0, 100.0)
        terminated = self.t == index + 1
        success = terminated & (index % 2 == 0)
        return (
            torch.zeros(self.num_envs, 1),
            reward,
            terminated,
            torch.zeros_like(terminated),
            {"success": success},
        )


def test_learns_toy_task_to_near_optimum(device):
    eval_env = PointMassEnv(256, seed=1, device=device)
    optimum = run_first_episodes(eval_env, eval_env.optimal_actions, horizon=50, seed=2).per_member(1)
    config = ARSConfig(num_directions=16, num_top_directions=16, step_size=0.03, noise_std=0.05, horizon=50)
    ars = ARS(PointMassEnv.obs_dim, PointMassEnv.action_dim, 1, config=config, device=device, seed=0)
    env = PointMassEnv(ars.num_envs, seed=0, device=device)
    for _ in range(60):
        ars.train_iteration(env)
    result = ars.evaluate(eval_env, seed=2)
    # Scripted time-optimal controller: return about 1.94; the initial (zero-action) policy scores 0.
    assert result["return_mean"].item() >= 0.95 * optimum["return_mean"].item(), (result, optimum)
    assert result["success_rate"].item() >= 0.95


def test_update_matches_reference_formula():
    population, n, b, alpha, nu = 2, 4, 2, 0.05, 0.1
    config = ARSConfig(
        num_directions=n, num_top_directions=b, step_size=alpha, noise_std=nu, hidden_dims=(8,)
    )
    ars = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, population, config=config, device="cpu", seed=0)
    ars.params.normal_(generator=torch.Generator().manual_seed(3))
    env = BanditEnv(population, 2 * n, torch.tensor([[0.5, -0.5], [1.0, 2.0]]))
    theta = ars.params.clone().numpy()
    replay = MemberStreams(0, range(population), purpose="ars", device="cpu")
    replay.set_state(ars.streams.get_state())
    deltas = replay.randn(n, ars.policy.num_params)

    _, metrics = ars.train_iteration(env)

    obs = env.obs.view(population, 2 * n, -1) / np.sqrt(1.0 + ars.normalizer.epsilon)
    expected = theta.copy()
    for p in range(population):
        returns = np.zeros((n, 2))
        for k in range(n):
            for s, sign in enumerate((1.0, -1.0)):
                params = torch.from_numpy(theta[p]) + sign * nu * deltas[p, k]
                env_index = 2 * k + s
                action = ars.policy(params[None], obs[p, env_index][None, None])[0, 0]
                returns[k, s] = -(action - env.targets[p * 2 * n + env_index]).square().sum().item()
        top = np.argsort(-returns.max(axis=1), kind="stable")[:b]
        sigma = returns[top].std()
        step = sum((returns[k, 0] - returns[k, 1]) * deltas[p, k].numpy() for k in top)
        expected[p] += alpha / (b * sigma) * step
        np.testing.assert_allclose(metrics["reward_std"][p].item(), sigma, rtol=1e-5)
    np.testing.assert_allclose(ars.params.numpy(), expected, rtol=1e-4, atol=1e-6)
    # The states seen in the rollouts were merged into the statistics after the rollout.
    torch.testing.assert_close(ars.normalizer.mean, env.obs.view(population, 2 * n, -1).mean(dim=1))
    assert ars.normalizer.count.tolist() == [2 * n, 2 * n]


def test_members_are_independent(device):
    """Changing member 0's task changes only member 0's parameters and statistics."""
    config = ARSConfig(num_directions=4, num_top_directions=2, hidden_dims=(8,))
    trained = []
    for target0 in ([0.5, -0.5], [-3.0, 1.0]):
        ars = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 2, config=config, device=device, seed=0)
        env = BanditEnv(2, 8, torch.tensor([target0, [1.0, 2.0]]), device=device)
        for _ in range(3):
            ars.train_iteration(env)
        trained.append(ars)
    a, b = trained
    assert torch.equal(a.params[1], b.params[1])
    assert not torch.equal(a.params[0], b.params[0])
    assert torch.equal(a.normalizer.var[1], b.normalizer.var[1])


def test_first_episode_returns_ignore_steps_after_reset():
    env = CountingEnv(5)
    seen = []
    outcome = run_first_episodes(
        env, lambda obs: torch.zeros(5, 1), horizon=10, observe=lambda obs, alive: seen.append(alive.clone())
    )
    assert outcome.returns.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert outcome.lengths.tolist() == [1, 2, 3, 4, 5]
    assert outcome.finished.all()
    assert outcome.success.tolist() == [True, False, True, False, True]
    assert len(seen) == 5 and seen[2].tolist() == [False, False, True, True, True]
    cut = run_first_episodes(env, lambda obs: torch.zeros(5, 1), horizon=2)
    assert cut.returns.tolist() == [1.0, 2.0, 2.0, 2.0, 2.0]
    assert cut.finished.tolist() == [True, True, False, False, False]


def test_evaluate_uses_unperturbed_policies():
    config = ARSConfig(num_directions=2, num_top_directions=1, hidden_dims=(8,))
    ars = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 2, config=config, device="cpu", seed=0)
    ars.params.normal_(generator=torch.Generator().manual_seed(1))
    env = BanditEnv(2, 3, torch.tensor([[0.0, 0.0], [1.0, 1.0]]))
    result = ars.evaluate(env)
    actions = ars.act_deterministic(env.obs)
    returns = -(actions - env.targets).square().sum(-1).view(2, 3)
    torch.testing.assert_close(result["return_mean"], returns.mean(dim=1))
    single = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 1, config=config, device="cpu", seed=5)
    single.load_member_state_dict(ars.member_state_dict(1))
    torch.testing.assert_close(single.act_deterministic(env.obs[3:]), actions[3:])


def test_state_dict_round_trip_and_warm_start(device):
    config = ARSConfig(num_directions=4, num_top_directions=2, hidden_dims=(8,))
    ars = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 2, config=config, device=device, seed=0)
    env = BanditEnv(2, 8, torch.tensor([[0.5, -0.5], [1.0, 2.0]]), device=device)
    for _ in range(2):
        ars.train_iteration(env)
    buffer = io.BytesIO()
    torch.save(ars.state_dict(), buffer)
    buffer.seek(0)
    restored = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 2, config=config, device=device, seed=9)
    restored.load_state_dict(torch.load(buffer))
    assert torch.equal(restored.act_deterministic(env.obs), ars.act_deterministic(env.obs))
    ars.train_iteration(env)
    restored.train_iteration(env)
    assert torch.equal(restored.params, ars.params)

    warm = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 3, config=config, device=device, seed=4)
    warm.load_member_state_dict(ars.member_state_dict(0))
    obs = env.obs[:8]
    expected = ars.act_deterministic(env.obs)[:8]
    actions = warm.act_deterministic(obs.repeat(3, 1)).view(3, 8, -1)
    for p in range(3):
        torch.testing.assert_close(actions[p], expected)


def test_seeds_repeat_and_differ():
    config = ARSConfig(num_directions=4, num_top_directions=2, hidden_dims=(8,))

    def train(seed):
        ars = ARS(BanditEnv.obs_dim, BanditEnv.action_dim, 2, config=config, device="cpu", seed=seed)
        env = BanditEnv(2, 8, torch.tensor([[0.5, -0.5], [1.0, 2.0]]))
        for _ in range(2):
            ars.train_iteration(env)
        return ars.params

    first, again, other = train(0), train(0), train(1)
    assert torch.equal(first, again)
    assert not torch.allclose(first, other)
    assert not torch.allclose(first[0], first[1])
