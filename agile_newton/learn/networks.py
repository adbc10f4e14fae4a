"""Population-batched networks: every layer holds the weights of all P members stacked.

A population of P independent policies is evaluated in one batched matrix product per layer
(``torch.baddbmm``) instead of a Python loop over members. Inputs are laid out as
``(P, B, features)``: member ``p`` sees only its own batch ``x[p]``. A vectorised environment
with ``E`` envs grouped contiguously per member (member ``p`` owns envs
``[p * E / P, (p + 1) * E / P)``) turns its ``(E, obs_dim)`` observations into this layout with
``obs.view(P, E // P, obs_dim)``.

Two families live here:

* :class:`PopulationActorCritic`, the PPO network of Iscen et al. (LiDAR encoder + proprioceptive
  encoder feeding a Gaussian policy head and a value head);
* :class:`ARSPolicy`, the small fully connected policy used with Augmented Random Search, which
  evaluates flat parameter vectors so that perturbations can be applied directly to them.

:func:`member_state_dict` and :func:`load_member_state_dict` extract one member's tensors from a
population module and copy a single member's tensors into any subset of members (checkpoints and
warm starts).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import nn

from agile_newton.seeding import MemberStreams

__all__ = [
    "ARSPolicy",
    "PopulationActorCritic",
    "PopulationLinear",
    "PopulationMLP",
    "load_member_state_dict",
    "member_state_dict",
]


def _check_streams(population: int, streams: MemberStreams) -> None:
    if len(streams) != population or streams.device.type != "cpu":
        raise ValueError(
            f"initialisation needs {population} CPU member streams, got {len(streams)} on {streams.device}"
        )


def _orthogonal(
    population: int, rows: int, cols: int, *, gain: float, streams: MemberStreams
) -> torch.Tensor:
    """Draws ``population`` independent (semi-)orthogonal matrices of shape ``(rows, cols)``.

    Args:
        population: Number of matrices P.
        rows: Rows of each matrix.
        cols: Columns of each matrix.
        gain: Scale applied to each matrix.
        streams: CPU random streams, one per member; matrix ``p`` comes from stream ``p``.

    Returns:
        Tensor of shape ``(P, rows, cols)`` on the CPU.
    """
    _check_streams(population, streams)
    tall = rows >= cols
    q, r = torch.linalg.qr(streams.randn(rows, cols) if tall else streams.randn(cols, rows))
    q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1)).unsqueeze(-2)
    return gain * (q if tall else q.transpose(-2, -1))


class PopulationLinear(nn.Module):
    """Affine layer with one independent weight matrix and bias per population member.

    Weights are initialised orthogonally (independently per member) and biases to zero.

    Attributes:
        weight: Parameter of shape ``(P, in_features, out_features)``.
        bias: Parameter of shape ``(P, out_features)``.
    """

    def __init__(
        self,
        population: int,
        in_features: int,
        out_features: int,
        *,
        gain: float,
        streams: MemberStreams,
        device: torch.device | str,
    ) -> None:
        """Creates the layer.

        Args:
            population: Number of members P.
            in_features: Input width.
            out_features: Output width.
            gain: Orthogonal initialisation gain.
            streams: CPU random streams of the members, used for initialisation.
            device: Device of the parameters.
        """
        super().__init__()
        weight = _orthogonal(population, in_features, out_features, gain=gain, streams=streams)
        self.weight = nn.Parameter(weight.to(device))
        self.bias = nn.Parameter(torch.zeros(population, out_features, device=device))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Applies every member's layer to its own batch.

        Args:
            x: Input of shape ``(P, B, in_features)``.

        Returns:
            Output of shape ``(P, B, out_features)``.

        A one-wide output (the value head) is a product and a sum instead of a batched matrix
        product: a matrix-vector product rounds differently for one member than for several,
        and a member's result must not depend on how many members share the batch.
        """
        if self.weight.shape[-1] == 1:
            return (x * self.weight.transpose(1, 2)).sum(dim=-1, keepdim=True) + self.bias.unsqueeze(1)
        return torch.baddbmm(self.bias.unsqueeze(1), x, self.weight)


class PopulationMLP(nn.Module):
    """Stack of :class:`PopulationLinear` layers with ReLU activations.

    Every layer but the last is followed by a ReLU; the last one is followed by a ReLU only when
    ``activate_output`` is set (encoders), and is linear otherwise (output heads).
    """

    def __init__(
        self,
        population: int,
        dims: Sequence[int],
        *,
        activate_output: bool,
        output_gain: float,
        streams: MemberStreams,
        device: torch.device | str,
    ) -> None:
        """Creates the network.

        Args:
            population: Number of members P.
            dims: Widths ``(in, hidden_1, ..., out)``; at least two entries.
            activate_output: Whether a ReLU follows the last layer.
            output_gain: Orthogonal initialisation gain of the last layer (hidden layers use
                ``sqrt(2)``, the ReLU gain).
            streams: CPU random streams of the members, used for initialisation.
            device: Device of the parameters.
        """
        super().__init__()
        if len(dims) < 2:
            raise ValueError(f"an MLP needs an input and an output width, got {tuple(dims)}")
        layers: list[nn.Module] = []
        for i, (fan_in, fan_out) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            last = i == len(dims) - 2
            gain = output_gain if last else math.sqrt(2.0)
            layers.append(
                PopulationLinear(population, fan_in, fan_out, gain=gain, streams=streams, device=device)
            )
            if not last or activate_output:
                layers.append(nn.ReLU())
        self.layers = nn.Sequential(*layers)
        self.out_features = dims[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Evaluates the network.

        Args:
            x: Input of shape ``(P, B, dims[0])``.

        Returns:
            Output of shape ``(P, B, dims[-1])``.
        """
        return self.layers(x)


class PopulationActorCritic(nn.Module):
    """Gaussian actor-critic of Iscen et al. for a population of P members.

    Architecture (per member, all activations ReLU):

    * LiDAR encoder: the ``obs_layout["lidar"]`` slice through ``lidar_hidden_dims``
      (paper: ``(32, 16, 4)``, a 4-unit bottleneck), ReLU after every layer.
    * Proprioceptive encoder: every observation entry outside the LiDAR slice (goal, IMU, joint
      angles, last action, TG state, ...) through ``proprio_hidden_dims`` (the paper leaves the size
      open; default ``(128, 64)``), ReLU after every layer.
    * Policy head: the concatenated encodings through ``policy_hidden_dims`` (paper ``(256, 128)``)
      and a linear layer to the action mean (initialised with gain 0.01 so initial means are near 0).
    * Value head: the concatenated encodings through ``value_hidden_dims`` (paper ``(512, 256)``)
      and a linear layer to a scalar.

    Actor and critic do not share encoders (rsl_rl style): each has its own LiDAR and
    proprioceptive encoder, so value-loss gradients never reach the policy's features.

    The action distribution is a diagonal Gaussian with a learnable, state-independent log
    standard deviation per member and action dimension. Actions are unbounded; the environment
    clips them.

    Attributes:
        log_std: Parameter of shape ``(P, action_dim)``.
    """

    def __init__(
        self,
        obs_layout: Mapping[str, tuple[int, int]],
        obs_dim: int,
        action_dim: int,
        population: int,
        *,
        lidar_hidden_dims: Sequence[int] = (32, 16, 4),
        proprio_hidden_dims: Sequence[int] = (128, 64),
        policy_hidden_dims: Sequence[int] = (256, 128),
        value_hidden_dims: Sequence[int] = (512, 256),
        init_noise_std: float | Sequence[float],
        policy_output_gain: float = 0.01,
        streams: MemberStreams,
        device: torch.device | str,
    ) -> None:
        """Creates the network.

        Args:
            obs_layout: Observation layout ``name -> (start, stop)``; must contain ``"lidar"``.
            obs_dim: Observation width.
            action_dim: Action width.
            population: Number of members P.
            lidar_hidden_dims: Widths of the LiDAR encoder layers.
            proprio_hidden_dims: Widths of the proprioceptive encoder layers.
            policy_hidden_dims: Hidden widths of the policy head.
            value_hidden_dims: Hidden widths of the value head.
            init_noise_std: Initial action standard deviation (in normalised action units), one
                value for every action or one per action.
            policy_output_gain: Orthogonal gain of the policy head's last layer (0: every action
                mean starts at exactly 0).
            streams: CPU random streams of the members, used for initialisation.
            device: Device of the parameters.
        """
        super().__init__()
        if "lidar" not in obs_layout:
            raise ValueError(f"obs_layout needs a 'lidar' entry, got keys {sorted(obs_layout)}")
        start, stop = obs_layout["lidar"]
        if not 0 <= start < stop <= obs_dim or stop - start == obs_dim:
            raise ValueError(f"lidar slice {(start, stop)} must be a non-empty strict part of [0, {obs_dim})")
        self.population = population
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self._lidar = slice(start, stop)
        proprio = [i for i in range(obs_dim) if not start <= i < stop]
        self.register_buffer("_proprio_index", torch.tensor(proprio, device=device), persistent=False)

        def encoders() -> tuple[PopulationMLP, PopulationMLP]:
            lidar = PopulationMLP(
                population,
                (stop - start, *lidar_hidden_dims),
                activate_output=True,
                output_gain=math.sqrt(2.0),
                streams=streams,
                device=device,
            )
            proprio_encoder = PopulationMLP(
                population,
                (len(proprio), *proprio_hidden_dims),
                activate_output=True,
                output_gain=math.sqrt(2.0),
                streams=streams,
                device=device,
            )
            return lidar, proprio_encoder

        self.actor_lidar, self.actor_proprio = encoders()
        self.critic_lidar, self.critic_proprio = encoders()
        features = lidar_hidden_dims[-1] + proprio_hidden_dims[-1]
        self.policy = PopulationMLP(
            population,
            (features, *policy_hidden_dims, action_dim),
            activate_output=False,
            output_gain=policy_output_gain,
            streams=streams,
            device=device,
        )
        self.value_head = PopulationMLP(
            population,
            (features, *value_hidden_dims, 1),
            activate_output=False,
            output_gain=1.0,
            streams=streams,
            device=device,
        )
        std = torch.as_tensor(init_noise_std, dtype=torch.float32, device=device)
        if std.dim() > 1 or std.numel() not in (1, action_dim):
            raise ValueError(f"init_noise_std needs one value or {action_dim}, got {tuple(std.shape)}")
        self.log_std = nn.Parameter(
            std.log().expand(population, action_dim).clone()
        )

    def _features(self, obs: torch.Tensor, lidar: PopulationMLP, proprio: PopulationMLP) -> torch.Tensor:
        return torch.cat(
            (lidar(obs[..., self._lidar]), proprio(obs.index_select(-1, self._proprio_index))), dim=-1
        )

    def action_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean of the action distribution.

        Args:
            obs: Normalised observations of shape ``(P, B, obs_dim)``.

        Returns:
            Action means of shape ``(P, B, action_dim)``.
        """
        return self.policy(self._features(obs, self.actor_lidar, self.actor_proprio))

    @property
    def action_std(self) -> torch.Tensor:
        """Action standard deviation of shape ``(P, action_dim)``."""
        return self.log_std.exp()

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """State value.

        Args:
            obs: Normalised observations of shape ``(P, B, obs_dim)``.

        Returns:
            Values of shape ``(P, B)``.
        """
        return self.value_head(self._features(obs, self.critic_lidar, self.critic_proprio)).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """Diagonal Gaussian action distribution (sum log-probabilities over the last axis).

        Args:
            obs: Normalised observations of shape ``(P, B, obs_dim)``.

        Returns:
            A ``Normal`` with batch shape ``(P, B, action_dim)``.
        """
        mean = self.action_mean(obs)
        std = self.action_std.unsqueeze(1).expand_as(mean)
        return torch.distributions.Normal(mean, std, validate_args=False)


class ARSPolicy:
    """Fully connected policy evaluated from flat parameter vectors (for ARS).

    All observation entries are concatenated and passed through ``hidden_dims`` (paper: two layers
    of 32) with tanh activations, then a linear output layer. tanh keeps the hidden features
    bounded under the large parameter perturbations ARS applies. The module holds no parameters:
    :meth:`__call__` evaluates M parameter sets at once, ``params`` of shape ``(M, num_params)``
    (e.g. M = P members x 2N perturbations). Flat layout per layer: weight ``(in, out)`` row-major,
    then bias ``(out,)``.
    """

    def __init__(self, obs_dim: int, action_dim: int, *, hidden_dims: Sequence[int] = (32, 32)) -> None:
        """Creates the policy description.

        Args:
            obs_dim: Observation width.
            action_dim: Action width.
            hidden_dims: Hidden layer widths.
        """
        dims = (obs_dim, *hidden_dims, action_dim)
        self.layer_shapes: tuple[tuple[int, int], ...] = tuple(zip(dims[:-1], dims[1:], strict=True))
        self.num_params = sum(fan_in * fan_out + fan_out for fan_in, fan_out in self.layer_shapes)

    def init_params(
        self, population: int, *, streams: MemberStreams, device: torch.device | str
    ) -> torch.Tensor:
        """Draws initial parameters.

        Hidden weights are Gaussian with standard deviation ``1 / sqrt(fan_in)``; biases and the
        output layer start at zero, so every initial policy outputs the zero action.

        Args:
            population: Number of parameter sets.
            streams: CPU random streams, one per parameter set.
            device: Device of the result.

        Returns:
            Tensor of shape ``(population, num_params)``.
        """
        _check_streams(population, streams)
        chunks = []
        for i, (fan_in, fan_out) in enumerate(self.layer_shapes):
            if i == len(self.layer_shapes) - 1:
                weight = torch.zeros(population, fan_in * fan_out)
            else:
                weight = streams.randn(fan_in * fan_out) / math.sqrt(fan_in)
            chunks += [weight, torch.zeros(population, fan_out)]
        return torch.cat(chunks, dim=1).to(device)

    def __call__(self, params: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Evaluates M policies, each on its own batch.

        Args:
            params: Flat parameters of shape ``(M, num_params)``.
            obs: Normalised observations of shape ``(M, B, obs_dim)``.

        Returns:
            Actions of shape ``(M, B, action_dim)``.
        """
        m = params.shape[0]
        x = obs
        offset = 0
        for i, (fan_in, fan_out) in enumerate(self.layer_shapes):
            weight = params[:, offset : offset + fan_in * fan_out].reshape(m, fan_in, fan_out)
            offset += fan_in * fan_out
            bias = params[:, offset : offset + fan_out]
            offset += fan_out
            x = torch.baddbmm(bias.unsqueeze(1), x, weight)
            if i < len(self.layer_shapes) - 1:
                x = torch.tanh(x)
        return x


def member_state_dict(module: nn.Module, index: int) -> dict[str, torch.Tensor]:
    """Copies one member's slice of every persistent tensor of a population module.

    Works for any module whose parameters and persistent buffers all have the population as their
    leading dimension (:class:`PopulationActorCritic`,
    :class:`~agile_newton.learn.normalizer.RunningNormalizer`).

    Args:
        module: Population module.
        index: Member index.

    Returns:
        ``name -> tensor`` without the population dimension (cloned, so later training does not
        change it).
    """
    return {name: tensor[index].detach().clone() for name, tensor in module.state_dict().items()}


@torch.no_grad()
def load_member_state_dict(
    module: nn.Module,
    state: Mapping[str, torch.Tensor],
    members: Sequence[int] | torch.Tensor | None = None,
) -> None:
    """Copies a single member's tensors into some (default: all) members of a population module.

    Args:
        module: Population module to write into.
        state: Output of :func:`member_state_dict` (of a module with the same layer sizes; the
            population sizes may differ).
        members: Indices of the members to overwrite; ``None`` overwrites every member.
    """
    own = module.state_dict()
    if own.keys() != state.keys():
        raise KeyError(
            f"state keys differ: missing {own.keys() - state.keys()}, extra {state.keys() - own.keys()}"
        )
    for name, tensor in own.items():
        value = state[name].to(device=tensor.device, dtype=tensor.dtype)
        if members is None:
            tensor.copy_(value.expand_as(tensor))
        else:
            index = torch.as_tensor(members, device=tensor.device, dtype=torch.long)
            tensor.index_copy_(0, index, value.unsqueeze(0).expand(len(index), *value.shape).contiguous())
