"""Gaussian forward models ``p(s^j_{t+1} | s^i_t, a^i_t)`` for every ordered pair of agents ``i != j``."""

import math
from collections.abc import Sequence

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP, make_activation


def ordered_pairs(n_agents: int) -> tuple[list[int], list[int]]:
    """
    Source and target agent of every ordered pair ``(i, j)``, ``i != j``, sorted by source then target.

    :param n_agents: Number of agents ``N``.
    :return: Two lists of length ``N * (N - 1)``: the source agents ``i`` and the target agents ``j``.
    """
    sources, targets = [], []
    for i in range(n_agents):
        for j in range(n_agents):
            if i != j:
                sources.append(i)
                targets.append(j)
    return sources, targets


class PairwiseGaussianForwardModel(nn.Module):
    """
    One diagonal-Gaussian forward model ``p(s^j_{t+1} | s^i_t, a^i_t)`` per ordered agent pair ``(i, j)``.

    All ``N * (N - 1)`` models are evaluated together (stacked weights, one batched matmul per layer).
    Inputs are normalised per agent and targets per target agent with running statistics kept as
    buffers (so they travel with ``state_dict()``), and normalised values are clipped: extreme
    observations then give finite predictions, and the predicted Gaussians live in a space where a
    variance floor has the same meaning for every dimension. Mutual information is invariant to the
    per-dimension affine map, so estimators can work directly in the normalised target space.

    The first layer is factorised into a state part and an action part (their sum equals one linear
    layer on the concatenation), so that when ``K`` candidate actions are scored for the same state
    the state projection is computed once instead of ``K`` times.

    :param n_agents: Number of agents ``N``.
    :param obs_dim: Size of every agent's (zero-padded) observation.
    :param action_dim: Size of every agent's action (number of categories for one-hot discrete actions).
    :param target_indices: Indices of agent ``j``'s next observation that form the predicted target.
    :param net_arch: Hidden layer sizes (at least one).
    :param activation_fn: Activation function.
    :param min_std: Floor of the predicted standard deviation, in normalised target units.
    :param max_std: Ceiling of the predicted standard deviation, in normalised target units.
    :param clip_obs: Normalised inputs and targets are clipped to ``[-clip_obs, clip_obs]``.
    :param epsilon: Added to running variances before taking square roots.
    """

    source_agents: th.Tensor
    target_agents: th.Tensor
    target_indices: th.Tensor
    obs_mean: th.Tensor
    obs_var: th.Tensor
    target_mean: th.Tensor
    target_var: th.Tensor
    normalization_count: th.Tensor

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        target_indices: Sequence[int],
        net_arch: Sequence[int] = (64, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
        min_std: float = 1e-2,
        max_std: float = 10.0,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
    ) -> None:
        super().__init__()
        if len(net_arch) < 1:
            raise ValueError(f"net_arch must have at least one hidden layer, got {list(net_arch)}")
        if not 0.0 < min_std < max_std:
            raise ValueError(f"Need 0 < min_std < max_std, got min_std={min_std}, max_std={max_std}")
        self.n_agents = n_agents
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.target_dim = len(target_indices)
        self.n_pairs = n_agents * (n_agents - 1)
        self.min_var = min_std**2
        self.max_var = max_std**2
        self.clip_obs = clip_obs
        self.epsilon = epsilon

        sources, targets = ordered_pairs(n_agents)
        self.register_buffer("source_agents", th.tensor(sources, dtype=th.long), persistent=False)
        self.register_buffer("target_agents", th.tensor(targets, dtype=th.long), persistent=False)
        self.register_buffer("target_indices", th.tensor(list(target_indices), dtype=th.long), persistent=False)
        # Running statistics in float64: a batch with huge (but finite) values must not overflow them.
        self.register_buffer("obs_mean", th.zeros(n_agents, obs_dim, dtype=th.float64))
        self.register_buffer("obs_var", th.ones(n_agents, obs_dim, dtype=th.float64))
        self.register_buffer("target_mean", th.zeros(n_agents, self.target_dim, dtype=th.float64))
        self.register_buffer("target_var", th.ones(n_agents, self.target_dim, dtype=th.float64))
        self.register_buffer("normalization_count", th.zeros((), dtype=th.float64))

        width = net_arch[0]
        fan_in = obs_dim + action_dim
        self.state_layer = BatchedLinear(self.n_pairs, obs_dim, width, fan_in=fan_in)
        self.action_layer = BatchedLinear(self.n_pairs, action_dim, width, bias=False, fan_in=fan_in)
        self.activation = make_activation(activation_fn)
        self.trunk = BatchedMLP(self.n_pairs, width, 2 * self.target_dim, net_arch[1:], activation_fn)

    # ----------------------------------------------------------------------------------------------
    # Data plumbing
    # ----------------------------------------------------------------------------------------------
    def by_source(self, x: th.Tensor) -> th.Tensor:
        """
        Rearrange per-agent data ``(B, N, ...)`` into per-pair data ``(M, B, ...)`` of each pair's source agent.

        :param x: Tensor whose second dimension indexes agents.
        :return: Tensor whose first dimension indexes ordered pairs.
        """
        return x.index_select(1, self.source_agents).movedim(1, 0)

    def by_target(self, x: th.Tensor) -> th.Tensor:
        """
        Rearrange per-agent data ``(B, N, ...)`` into per-pair data ``(M, B, ...)`` of each pair's target agent.

        :param x: Tensor whose second dimension indexes agents.
        :return: Tensor whose first dimension indexes ordered pairs.
        """
        return x.index_select(1, self.target_agents).movedim(1, 0)

    def select_target(self, next_obs: th.Tensor) -> th.Tensor:
        """
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :return: The modelled slice of every agent's next observation, ``(B, N, target_dim)``.
        """
        return next_obs.index_select(2, self.target_indices)

    @th.no_grad()
    def update_normalization(self, obs: th.Tensor, target: th.Tensor) -> None:
        """
        Fold a batch into the running mean and variance (parallel Welford update, as SB3's ``RunningMeanStd``).

        :param obs: Observations ``(B, N, obs_dim)``.
        :param target: Targets ``(B, N, target_dim)`` (already sliced with :meth:`select_target`).
        """
        batch_count = float(obs.shape[0])
        total = self.normalization_count + batch_count
        for data, mean, var in ((obs, self.obs_mean, self.obs_var), (target, self.target_mean, self.target_var)):
            data64 = data.to(th.float64)
            batch_mean = data64.mean(dim=0)
            batch_var = data64.var(dim=0, unbiased=False)
            delta = batch_mean - mean
            new_mean = mean + delta * batch_count / total
            m2 = var * self.normalization_count + batch_var * batch_count
            m2 = m2 + delta.square() * self.normalization_count * batch_count / total
            mean.copy_(new_mean)
            var.copy_(m2 / total)
        self.normalization_count.copy_(total)

    def normalize_obs(self, obs: th.Tensor) -> th.Tensor:
        """
        :param obs: Raw observations ``(B, N, obs_dim)``.
        :return: Normalised and clipped observations, same shape, in the dtype of the model.
        """
        return self._normalize(obs, self.obs_mean, self.obs_var)

    def normalize_target(self, target: th.Tensor) -> th.Tensor:
        """
        :param target: Raw targets ``(B, N, target_dim)``.
        :return: Normalised and clipped targets, same shape.
        """
        return self._normalize(target, self.target_mean, self.target_var)

    def _normalize(self, x: th.Tensor, mean: th.Tensor, var: th.Tensor) -> th.Tensor:
        # Done in float64 so that |x| near the float32 limit cannot overflow before clipping.
        normalized = (x.to(th.float64) - mean) / th.sqrt(var + self.epsilon)
        return normalized.clamp(-self.clip_obs, self.clip_obs).to(self.state_layer.weight.dtype)

    # ----------------------------------------------------------------------------------------------
    # Model
    # ----------------------------------------------------------------------------------------------
    def forward(self, pair_obs: th.Tensor, pair_actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        Predict the normalised target of every pair for ``K`` actions per state.

        :param pair_obs: Normalised source observations per pair, ``(M, B, obs_dim)``.
        :param pair_actions: Source actions per pair, ``(M, B, K, action_dim)``.
        :return: Mean and variance, each ``(M, B, K, target_dim)``, in normalised target units.
        """
        # In place on the fresh action projection: saves one (M, B, K, width) allocation.
        hidden = self.action_layer(pair_actions).add_(self.state_layer(pair_obs).unsqueeze(2))
        out = self.trunk(self.activation(hidden))
        # Contiguous halves: elementwise kernels on a strided last dimension (a split view) lose
        # vectorisation, and softplus becomes ten times slower than the matmuls around it.
        mean, raw_var = (part.contiguous() for part in out.split(self.target_dim, dim=-1))
        var = (F.softplus(raw_var) + self.min_var).clamp(max=self.max_var)
        return mean, var

    def negative_log_likelihood(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        Gaussian negative log-likelihood of observed transitions, for all pairs.

        :param obs: Raw observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Raw next observations ``(B, N, obs_dim)``.
        :return: Per pair, each ``(M,)``: the NLL (summed over target dimensions, averaged over the batch),
            and, detached, the squared error and the predicted standard deviation in normalised units
            (averaged over the batch and dimensions).
        """
        pair_obs = self.by_source(self.normalize_obs(obs))
        pair_actions = self.by_source(actions).unsqueeze(2)
        target = self.by_target(self.normalize_target(self.select_target(next_obs)))
        mean, var = self(pair_obs, pair_actions)
        mean, var = mean.squeeze(2), var.squeeze(2)
        squared_error = (target - mean).square()
        nll = 0.5 * (th.log(var) + squared_error / var + math.log(2.0 * math.pi)).sum(dim=-1)
        return nll.mean(dim=1), squared_error.detach().mean(dim=(1, 2)), var.detach().sqrt().mean(dim=(1, 2))
