"""Population-batched networks: batching equals per-member evaluation, members are independent."""

import numpy as np
import pytest
import torch

from agile_newton.learn.networks import (
    ARSPolicy,
    PopulationActorCritic,
    PopulationLinear,
    load_member_state_dict,
    member_state_dict,
)
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.seeding import MemberStreams

LAYOUT = {"goal": (0, 3), "lidar": (3, 23), "last_action": (23, 27)}
OBS_DIM = 27
ACTION_DIM = 5


def make_actor_critic(
    population: int, seed: int = 0, device: str = "cpu", init_noise_std: float | tuple[float, ...] = 1.0
) -> PopulationActorCritic:
    return PopulationActorCritic(
        LAYOUT,
        OBS_DIM,
        ACTION_DIM,
        population,
        init_noise_std=init_noise_std,
        streams=_streams(population, seed),
        device=device,
    )


def _streams(population: int, seed: int = 0) -> MemberStreams:
    return MemberStreams(seed, range(population), purpose="init", device="cpu")


def test_initial_std_is_one_value_for_every_action_or_one_per_action():
    one = make_actor_critic(2, init_noise_std=0.3).action_std
    assert torch.allclose(one, torch.full((2, ACTION_DIM), 0.3))
    per_action = (0.3, 0.3, 0.1, 0.1, 0.1)
    std = make_actor_critic(2, init_noise_std=per_action).action_std
    assert torch.allclose(std, torch.tensor([per_action, per_action]))
    with pytest.raises(ValueError, match="one value or 5"):
        make_actor_critic(2, init_noise_std=(0.3, 0.1))


def test_population_linear_matches_matmul_per_member():
    layer = PopulationLinear(4, 6, 3, gain=1.0, streams=_streams(4), device="cpu")
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(4, 10, 6)
    out = layer(x)
    for p in range(4):
        torch.testing.assert_close(out[p], x[p] @ layer.weight[p] + layer.bias[p])


def test_paper_sizes_and_shapes():
    net = make_actor_critic(3)
    assert [layer.weight.shape[1:] for layer in net.actor_lidar.layers if hasattr(layer, "weight")] == [
        (20, 32),
        (32, 16),
        (16, 4),
    ]
    assert [layer.weight.shape[2] for layer in net.policy.layers if hasattr(layer, "weight")] == [256, 128, 5]
    assert [layer.weight.shape[2] for layer in net.value_head.layers if hasattr(layer, "weight")] == [
        512,
        256,
        1,
    ]
    assert net.actor_proprio.layers[0].weight.shape == (3, OBS_DIM - 20, 128)
    obs = torch.randn(3, 7, OBS_DIM)
    assert net.action_mean(obs).shape == (3, 7, ACTION_DIM)
    assert net.value(obs).shape == (3, 7)
    assert net.action_std.shape == (3, ACTION_DIM)


def test_batched_output_equals_member_alone(device):
    population = 3
    net = make_actor_critic(population, device=device)
    obs = torch.randn(population, 9, OBS_DIM, device=device)
    mean, value = net.action_mean(obs), net.value(obs)
    for p in range(population):
        single = make_actor_critic(1, seed=99, device=device)
        load_member_state_dict(single, member_state_dict(net, p))
        torch.testing.assert_close(single.action_mean(obs[p : p + 1])[0], mean[p])
        torch.testing.assert_close(single.value(obs[p : p + 1])[0], value[p])
        torch.testing.assert_close(single.action_std[0], net.action_std[p])


def test_members_do_not_share_gradients(device):
    net = make_actor_critic(2, device=device)
    obs = torch.randn(2, 5, OBS_DIM, device=device)
    (net.action_mean(obs)[0].sum() + net.value(obs)[0].sum()).backward()
    for name, param in net.named_parameters():
        if name == "log_std":
            continue
        assert param.grad[1].abs().max() == 0, name
        assert param.grad[0].abs().max() > 0, name


def test_encoders_split_lidar_from_proprioception():
    net = make_actor_critic(1)
    obs = torch.randn(1, 4, OBS_DIM)
    lidar_changed, proprio_changed = obs.clone(), obs.clone()
    lidar_changed[..., 10] += 1.0
    proprio_changed[..., 25] += 1.0
    lidar_out = net.actor_lidar(obs[..., 3:23])
    proprio_index = [i for i in range(OBS_DIM) if not 3 <= i < 23]
    proprio_out = net.actor_proprio(obs[..., proprio_index])
    torch.testing.assert_close(net.actor_proprio(lidar_changed[..., proprio_index]), proprio_out)
    torch.testing.assert_close(net.actor_lidar(proprio_changed[..., 3:23]), lidar_out)
    assert not torch.equal(net.action_mean(lidar_changed), net.action_mean(obs))
    assert not torch.equal(net.action_mean(proprio_changed), net.action_mean(obs))


def test_members_and_seeds_initialise_differently():
    a, b, a_again = make_actor_critic(2, seed=0), make_actor_critic(2, seed=1), make_actor_critic(2, seed=0)
    weight = a.value_head.layers[0].weight
    assert not torch.equal(weight[0], weight[1])
    assert not torch.equal(weight, b.value_head.layers[0].weight)
    for (name, x), (_, y) in zip(a.state_dict().items(), a_again.state_dict().items(), strict=True):
        assert torch.equal(x, y), name


def test_load_member_into_subset_of_members():
    source, target = make_actor_critic(3, seed=0), make_actor_critic(4, seed=1)
    before = {k: v.clone() for k, v in target.state_dict().items()}
    load_member_state_dict(target, member_state_dict(source, 2), members=[1, 3])
    for name, tensor in target.state_dict().items():
        for p in (1, 3):
            assert torch.equal(tensor[p], source.state_dict()[name][2]), name
        for p in (0, 2):
            assert torch.equal(tensor[p], before[name][p]), name


def test_load_member_into_all_members():
    source, target = make_actor_critic(3, seed=0), make_actor_critic(5, seed=1)
    load_member_state_dict(target, member_state_dict(source, 1))
    obs = torch.randn(1, 6, OBS_DIM)
    expected = source.action_mean(obs.expand(3, -1, -1))[1]
    out = target.action_mean(obs.expand(5, -1, -1))
    for p in range(5):
        torch.testing.assert_close(out[p], expected)


def test_ars_policy_matches_unflattened_layers():
    policy = ARSPolicy(7, 3, hidden_dims=(32, 32))
    assert policy.num_params == 7 * 32 + 32 + 32 * 32 + 32 + 32 * 3 + 3
    params = torch.randn(6, policy.num_params)
    obs = torch.randn(6, 4, 7)
    out = policy(params, obs)
    assert out.shape == (6, 4, 3)
    for m in range(6):
        flat, x, offset = params[m], obs[m], 0
        for i, (fan_in, fan_out) in enumerate(policy.layer_shapes):
            weight = flat[offset : offset + fan_in * fan_out].view(fan_in, fan_out)
            offset += fan_in * fan_out
            x = x @ weight + flat[offset : offset + fan_out]
            offset += fan_out
            if i < 2:
                x = torch.tanh(x)
        torch.testing.assert_close(out[m], x)


def test_ars_initial_policy_outputs_zero():
    policy = ARSPolicy(7, 3)
    params = policy.init_params(4, streams=_streams(4), device="cpu")
    assert params.shape == (4, policy.num_params)
    assert not torch.equal(params[0], params[1])
    assert torch.equal(policy(params, torch.randn(4, 5, 7)), torch.zeros(4, 5, 3))


@pytest.mark.parametrize("masked", [False, True])
def test_normalizer_matches_numpy(masked):
    rng = np.random.default_rng(0)
    population, dim = 3, 4
    normalizer = RunningNormalizer(population, dim, clip=None, device="cpu")
    seen = [[] for _ in range(population)]
    for _ in range(5):
        x = rng.normal(2.0, 3.0, size=(population, 17, dim)).astype(np.float32)
        mask = rng.random((population, 17)) < 0.6 if masked else np.ones((population, 17), dtype=bool)
        normalizer.update(torch.from_numpy(x), torch.from_numpy(mask) if masked else None)
        for p in range(population):
            seen[p].append(x[p][mask[p]])
    for p in range(population):
        data = np.concatenate(seen[p])
        assert normalizer.count[p].item() == len(data)
        np.testing.assert_allclose(normalizer.mean[p].numpy(), data.mean(0), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(normalizer.var[p].numpy(), data.var(0), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(
            normalizer(torch.from_numpy(data[None].repeat(population, 0)))[p].numpy(),
            (data - data.mean(0)) / np.sqrt(data.var(0) + normalizer.epsilon),
            rtol=1e-4,
            atol=1e-4,
        )


def test_normalizer_clip_and_state_dict():
    normalizer = RunningNormalizer(2, 3, clip=2.0, device="cpu")
    normalizer.update(torch.randn(2, 50, 3))
    assert normalizer(torch.full((2, 1, 3), 1e3)).max() == 2.0
    other = RunningNormalizer(2, 3, clip=2.0, device="cpu")
    other.load_state_dict(normalizer.state_dict())
    x = torch.randn(2, 4, 3)
    torch.testing.assert_close(other(x), normalizer(x))
