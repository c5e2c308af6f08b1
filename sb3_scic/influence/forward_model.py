"""Gaussian forward models ``p(s^j_{t+1} | s^i_t, a^i_t)`` for every ordered pair of agents ``i != j``, and their training."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import NamedTuple

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP, make_activation
from sb3_scic.common.validation import integer, real
from sb3_scic.influence.config_checks import check_fields, flag, freeze_net_arch, network_checks
from sb3_scic.influence.numerics import random_subset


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


@dataclasses.dataclass(frozen=True)
class ForwardModelConfig:
    """
    Settings of the pairwise forward models: their networks, normalisation and training.

    :param net_arch: Hidden layer sizes of each pairwise forward model (at least one).
    :param activation_fn: Activation function of the forward models.
    :param learning_rate: Adam learning rate.
    :param weight_decay: Decoupled weight decay of the action-input weights only (each step shrinks them by
        ``learning_rate * weight_decay``, then takes the Adam step); the rest of the models is not decayed.
        A plug-in estimate of the mutual information reads every dependence of the fitted model on the action
        as influence: a dependence that the data keep renewing survives the decay, one fitted to a few
        samples fades. Decaying the state pathway as well would also smooth where an influence starts and
        stops. ``0``: plain Adam. With held-out validation (:class:`ActionValidationConfig`) this is each
        pair's smallest decay, where it starts.
    :param batch_size: Number of transitions of each training batch on which the models take their gradient
        step (a random subset; the normalisation statistics still see the whole batch); the whole batch if
        ``None``.
    :param min_std: Floor of the predicted standard deviation, in normalised target units. It bounds how
        sharp a prediction can be, hence the influence reported for deterministic dynamics.
    :param max_std: Ceiling of the predicted standard deviation, in normalised target units.
    :param clip_obs: Normalised observations and targets are clipped to ``[-clip_obs, clip_obs]``.
    :param point_mass_at_zero: Every target dimension gets a learned probability of being exactly zero (slots
        of entities out of view, padding) next to the Gaussian of its non-zero values, and is normalised with
        the statistics of its non-zero values: a plain Gaussian on such slots invents influence (see
        :class:`PairwiseGaussianForwardModel`). ``False``: plain Gaussians.
    :param context_dim: Size of a per-transition context the models read while they are fitted, ``0`` for
        none; influence is scored at context 0. A replay buffer mixes the transitions of many behaviour
        policies, and which one acted shows in agent ``i``'s action and in agent ``j``'s next observation
        alike: fitted without it, the models read that common cause as an effect of ``a^i``. Given each
        transition's age in the buffer (0 for the newest), influence at context 0 is that of the newest
        policy's transitions, where ``a^i`` varies given ``s^i`` only by exploration noise.
    """

    net_arch: Sequence[int] = (64, 64)
    activation_fn: type[nn.Module] = nn.ReLU
    learning_rate: float = 1e-3
    weight_decay: float = 3.0
    batch_size: int | None = None
    min_std: float = 1e-2
    max_std: float = 10.0
    clip_obs: float = 10.0
    point_mass_at_zero: bool = True
    context_dim: int = 0

    def __post_init__(self) -> None:
        check_fields(
            self,
            {
                **network_checks(),
                "weight_decay": real(low=0.0),
                "min_std": real(low=0.0, low_open=True),
                "max_std": real(low=0.0, low_open=True),
                "clip_obs": real(low=0.0, low_open=True),
                "point_mass_at_zero": flag(),
                "context_dim": integer(minimum=0),
            },
        )
        if not self.min_std < self.max_std:
            raise ValueError(f"ForwardModelConfig needs min_std < max_std, got {self.min_std} and {self.max_std}")
        freeze_net_arch(self)


class Prediction(NamedTuple):
    """
    Predicted distribution of every target dimension: ``zero_probability * delta_0 + (1 - zero_probability) * N(mean, var)``.

    ``mean`` and ``var`` are in normalised target units; ``zero_logit`` is the logit of the probability
    that the raw target is exactly zero, or ``None`` when the model has no point mass (a plain Gaussian).
    """

    mean: th.Tensor
    var: th.Tensor
    zero_logit: th.Tensor | None


class PairwiseGaussianForwardModel(nn.Module):
    """
    One diagonal-Gaussian forward model ``p(s^j_{t+1} | s^i_t, a^i_t)`` per ordered agent pair ``(i, j)``.

    All ``N * (N - 1)`` models are evaluated together (stacked weights, one batched matmul per layer).
    Inputs are normalised per agent and targets per target agent with running statistics kept as
    buffers (so they travel with ``state_dict()``), and normalised values are clipped: extreme
    observations then give finite predictions, and the predicted Gaussians live in a space where a
    variance floor has the same meaning for every dimension. Mutual information is invariant to the
    per-dimension affine map, so estimators can work directly in the normalised target space.

    With ``point_mass_at_zero`` every target dimension also gets a learned probability of being
    exactly zero. Observations of partially observed tasks hold slots that are exactly zero while an
    entity is out of view (and padding that is always zero). A Gaussian density cannot represent
    such an atom: where the model is sure a slot stays empty, maximum likelihood drives the
    predicted variance to the floor, and the rare non-empty samples then give huge gradients that
    shake the predicted mean. Those action-independent wiggles, divided by a floor-sized variance,
    read as large mutual information between the action and the target even where there is none.
    Modelling the atom separately (a Bernoulli "is zero" with a bounded cross-entropy loss, and the
    Gaussian fitted only to non-zero values) removes the cause. The same reason sets the
    normalisation: means and variances are taken over the non-zero values of each dimension, so
    the visible values of a mostly empty slot are not scaled far beyond the clip, and the networks
    receive, for every observation entry, the normalised value and an "is zero" indicator.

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
    :param point_mass_at_zero: Model an atom at exactly zero in every target dimension (see above);
        if false, a plain diagonal Gaussian normalised with the statistics of all values.
    :param epsilon: Added to running variances before taking square roots.
    :param context_dim: Size of an optional per-transition context read by the first layer next to the state
        (the same for every pair), ``0`` for none. A missing context counts as zeros, so a model trained with a
        context predicts for context 0 whenever none is given.
    """

    source_agents: th.Tensor
    target_agents: th.Tensor
    target_indices: th.Tensor
    obs_mean: th.Tensor
    obs_var: th.Tensor
    obs_count: th.Tensor
    target_mean: th.Tensor
    target_var: th.Tensor
    target_count: th.Tensor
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
        point_mass_at_zero: bool = True,
        epsilon: float = 1e-8,
        context_dim: int = 0,
    ) -> None:
        super().__init__()
        if context_dim < 0:
            raise ValueError(f"context_dim must be non-negative, got {context_dim}")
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
        self.point_mass_at_zero = point_mass_at_zero
        self.epsilon = epsilon

        sources, targets = ordered_pairs(n_agents)
        self.register_buffer("source_agents", th.tensor(sources, dtype=th.long), persistent=False)
        self.register_buffer("target_agents", th.tensor(targets, dtype=th.long), persistent=False)
        self.register_buffer("target_indices", th.tensor(list(target_indices), dtype=th.long), persistent=False)
        # Running statistics in float64: a batch with huge (but finite) values must not overflow them.
        # Counts are per dimension: with point_mass_at_zero only non-zero values are counted.
        self.register_buffer("obs_mean", th.zeros(n_agents, obs_dim, dtype=th.float64))
        self.register_buffer("obs_var", th.ones(n_agents, obs_dim, dtype=th.float64))
        self.register_buffer("obs_count", th.zeros(n_agents, obs_dim, dtype=th.float64))
        self.register_buffer("target_mean", th.zeros(n_agents, self.target_dim, dtype=th.float64))
        self.register_buffer("target_var", th.ones(n_agents, self.target_dim, dtype=th.float64))
        self.register_buffer("target_count", th.zeros(n_agents, self.target_dim, dtype=th.float64))
        self.register_buffer("normalization_count", th.zeros((), dtype=th.float64))

        width = net_arch[0]
        self.input_dim = 2 * obs_dim if point_mass_at_zero else obs_dim
        self.context_dim = context_dim
        fan_in = self.input_dim + action_dim + context_dim
        self.n_outputs = 3 if point_mass_at_zero else 2
        self.state_layer = BatchedLinear(self.n_pairs, self.input_dim, width, fan_in=fan_in)
        self.action_layer = BatchedLinear(self.n_pairs, action_dim, width, bias=False, fan_in=fan_in)
        self.context_layer = (
            BatchedLinear(self.n_pairs, context_dim, width, bias=False, fan_in=fan_in) if context_dim > 0 else None
        )
        self.activation = make_activation(activation_fn)
        self.trunk = BatchedMLP(self.n_pairs, width, self.n_outputs * self.target_dim, net_arch[1:], activation_fn)

    @classmethod
    def from_config(
        cls, n_agents: int, obs_dim: int, action_dim: int, target_indices: Sequence[int], config: ForwardModelConfig
    ) -> PairwiseGaussianForwardModel:
        """
        The forward models of a team with the network and normalisation settings of ``config``.

        :param n_agents: Number of agents ``N``.
        :param obs_dim: Size of every agent's (zero-padded) observation.
        :param action_dim: Size of every agent's action.
        :param target_indices: Indices of agent ``j``'s next observation that form the predicted target.
        :param config: The settings (its training settings are :class:`ForwardModelTrainer`'s).
        :return: The untrained models, initialised from the global random stream.
        """
        return cls(
            n_agents,
            obs_dim,
            action_dim,
            target_indices,
            net_arch=config.net_arch,
            activation_fn=config.activation_fn,
            min_std=config.min_std,
            max_std=config.max_std,
            clip_obs=config.clip_obs,
            point_mass_at_zero=config.point_mass_at_zero,
            context_dim=config.context_dim,
        )

    # --- data plumbing -------------------------------------------------------------------------------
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

        With ``point_mass_at_zero`` only the non-zero values of each dimension are folded in.

        :param obs: Observations ``(B, N, obs_dim)``.
        :param target: Targets ``(B, N, target_dim)`` (already sliced with :meth:`select_target`).
        """
        for data, mean, var, count in (
            (obs, self.obs_mean, self.obs_var, self.obs_count),
            (target, self.target_mean, self.target_var, self.target_count),
        ):
            data64 = data.to(th.float64)
            weight = (data64 != 0).to(th.float64) if self.point_mass_at_zero else th.ones_like(data64)
            batch_count = weight.sum(dim=0)
            safe_count = batch_count.clamp(min=1.0)
            batch_mean = (data64 * weight).sum(dim=0) / safe_count
            batch_var = ((data64 - batch_mean).square() * weight).sum(dim=0) / safe_count
            total = count + batch_count
            safe_total = total.clamp(min=1.0)
            delta = batch_mean - mean
            new_mean = mean + delta * batch_count / safe_total
            m2 = var * count + batch_var * batch_count + delta.square() * count * batch_count / safe_total
            # A dimension with no value counted yet keeps the identity normalisation.
            seen = total > 0
            mean.copy_(th.where(seen, new_mean, mean))
            var.copy_(th.where(seen, m2 / safe_total, var))
            count.copy_(total)
        self.normalization_count.add_(float(obs.shape[0]))

    def normalize_obs(self, obs: th.Tensor) -> th.Tensor:
        """
        :param obs: Raw observations ``(B, N, obs_dim)``.
        :return: The network input, normalised and clipped, in the dtype of the model: ``(B, N, obs_dim)``,
            or with ``point_mass_at_zero`` ``(B, N, 2 * obs_dim)``, the normalised values (zero where the
            raw value is zero) followed by the "is zero" indicators.
        """
        normalized = self._normalize(obs, self.obs_mean, self.obs_var)
        if not self.point_mass_at_zero:
            return normalized
        return th.cat([normalized, (obs == 0).to(normalized.dtype)], dim=-1)

    def normalize_target(self, target: th.Tensor) -> th.Tensor:
        """
        :param target: Raw targets ``(B, N, target_dim)``.
        :return: Normalised and clipped targets, same shape (zero where the raw value is zero, with
            ``point_mass_at_zero``).
        """
        return self._normalize(target, self.target_mean, self.target_var)

    def _normalize(self, x: th.Tensor, mean: th.Tensor, var: th.Tensor) -> th.Tensor:
        # Done in float64 so that |x| near the float32 limit cannot overflow before clipping.
        x64 = x.to(th.float64)
        normalized = ((x64 - mean) / th.sqrt(var + self.epsilon)).clamp(-self.clip_obs, self.clip_obs)
        if self.point_mass_at_zero:
            normalized = normalized.masked_fill(x64 == 0, 0.0)
        return normalized.to(self.state_layer.weight.dtype)

    # --- model ---------------------------------------------------------------------------------------
    def forward(self, pair_obs: th.Tensor, pair_actions: th.Tensor, context: th.Tensor | None = None) -> Prediction:
        """
        Predict the normalised target of every pair for ``K`` actions per state.

        :param pair_obs: Network inputs per pair (from :meth:`normalize_obs`), ``(M, B, input_dim)``.
        :param pair_actions: Source actions per pair, ``(M, B, K, action_dim)``.
        :param context: Per-transition context ``(B, context_dim)``; ``None`` counts as zeros.
        :return: Mean, variance and "is zero" logit (``None`` without point mass), each
            ``(M, B, K, target_dim)``, in normalised target units.
        """
        state_part = self.state_layer(pair_obs)
        if context is not None and self.context_layer is not None:
            state_part = state_part + self.context_layer(context.expand(self.n_pairs, *context.shape))
        # In place on the fresh action projection: saves one (M, B, K, width) allocation.
        hidden = self.action_layer(pair_actions).add_(state_part.unsqueeze(2))
        out = self.trunk(self.activation(hidden))
        # Contiguous parts: elementwise kernels on a strided last dimension (a split view) lose
        # vectorisation, and softplus becomes ten times slower than the matmuls around it.
        parts = [part.contiguous() for part in out.split(self.target_dim, dim=-1)]
        var = (F.softplus(parts[1]) + self.min_var).clamp(max=self.max_var)
        return Prediction(parts[0], var, parts[2] if self.point_mass_at_zero else None)

    def negative_log_likelihood(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor, context: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        Negative log-likelihood of observed transitions, for all pairs.

        With ``point_mass_at_zero`` the likelihood is taken with respect to Lebesgue measure plus a
        unit atom at zero: ``-log p0`` for a zero target, ``-log(1 - p0) - log N(target)`` otherwise.

        :param obs: Raw observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Raw next observations ``(B, N, obs_dim)``.
        :param context: Per-transition context ``(B, context_dim)``; ``None`` counts as zeros.
        :return: Per pair, each ``(M,)``: the NLL (summed over target dimensions, averaged over the batch),
            and, detached, the squared error of the Gaussian part on non-zero targets and its predicted
            standard deviation in normalised units (averaged over the batch and dimensions).
        """
        nll, squared_error, var, non_zero = self._transition_nll(obs, actions, next_obs, context)
        count = non_zero.sum(dim=(1, 2)).clamp(min=1.0)
        fitted_error = (squared_error.detach() * non_zero).sum(dim=(1, 2)) / count
        return nll.sum(dim=-1).mean(dim=1), fitted_error, var.detach().sqrt().mean(dim=(1, 2))

    def transition_negative_log_likelihood(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor, context: th.Tensor | None = None
    ) -> th.Tensor:
        """
        Negative log-likelihood of every transition for every pair (as :meth:`negative_log_likelihood`).

        :param obs: Raw observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Raw next observations ``(B, N, obs_dim)``.
        :param context: Per-transition context ``(B, context_dim)``; ``None`` counts as zeros.
        :return: ``(M, B)``: each pair's NLL of each transition, summed over target dimensions.
        """
        return self._transition_nll(obs, actions, next_obs, context)[0].sum(dim=-1)

    def _transition_nll(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor, context: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Per pair, transition and target dimension ``(M, B, D)``: NLL, squared error, variance, non-zero mask."""
        pair_obs = self.by_source(self.normalize_obs(obs))
        pair_actions = self.by_source(actions).unsqueeze(2)
        raw_target = self.by_target(self.select_target(next_obs))
        target = self.by_target(self.normalize_target(self.select_target(next_obs)))
        prediction = self(pair_obs, pair_actions, context)
        mean, var, zero_logit = (part.squeeze(2) if part is not None else None for part in prediction)
        assert mean is not None and var is not None
        squared_error = (target - mean).square()
        gaussian_nll = 0.5 * (th.log(var) + squared_error / var + math.log(2.0 * math.pi))
        if zero_logit is None:
            return gaussian_nll, squared_error, var, th.ones_like(target)
        non_zero = (raw_target != 0).to(target.dtype)
        # -log p0 where the target is zero, -log(1 - p0) + Gaussian NLL elsewhere.
        nll = non_zero * (gaussian_nll + F.softplus(zero_logit)) + (1.0 - non_zero) * F.softplus(-zero_logit)
        return nll, squared_error, var, non_zero


class ForwardModelTrainer:
    """
    Gradient steps of the forward models: Gaussian negative log-likelihood on replay transitions, with Adam
    and the decoupled decay of the action-input weights (:attr:`ForwardModelConfig.weight_decay`).

    The decay is applied by hand before the Adam step rather than through an optimizer option: it acts on
    the action weights only, with one strength per pair when held-out validation sets them, and the
    optimizer stays one plain Adam group whatever the decay.

    :param model: The forward models to train (the optimizer is made for its parameters, on their device).
    :param config: Training settings: ``learning_rate``, ``weight_decay`` and ``batch_size``.
    """

    def __init__(self, model: PairwiseGaussianForwardModel, config: ForwardModelConfig) -> None:
        self.model = model
        self.config = config
        self.optimizer = th.optim.Adam(model.parameters(), lr=config.learning_rate)

    def step(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        context: th.Tensor | None,
        action_weight_decay: th.Tensor | None,
        generator: th.Generator | None,
    ) -> dict[str, float]:
        """
        One gradient step on a batch of transitions (a random subset of ``batch_size`` of them, if larger).

        :param obs: Observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :param context: Per-transition context ``(B, context_dim)``, or ``None`` (zeros).
        :param action_weight_decay: Per-pair decay ``(M,)`` of the action weights (set by held-out validation),
            or ``None`` for the config's fixed ``weight_decay``.
        :param generator: Generator of the subset; the global one if ``None``.
        :return: ``forward_model_nll`` (mean over pairs, summed over target dimensions), ``forward_model_mse``
            and ``forward_model_std`` (normalised units); empty for an empty batch, which takes no step.
        """
        batch_size = obs.shape[0]
        if batch_size == 0:
            return {}
        if self.config.batch_size is not None and batch_size > self.config.batch_size:
            subset = random_subset(batch_size, self.config.batch_size, generator, obs.device)
            obs, actions, next_obs = obs[subset], actions[subset], next_obs[subset]
            context = None if context is None else context[subset]
        nll, squared_error, std = self.model.negative_log_likelihood(obs, actions, next_obs, context)
        # Pairs have separate parameters: summing keeps each pair's gradient independent of N.
        self.optimizer.zero_grad(set_to_none=True)
        nll.sum().backward()
        self.decay_action_weights(action_weight_decay)
        self.optimizer.step()
        return {
            "forward_model_nll": nll.mean().item(),
            "forward_model_mse": squared_error.mean().item(),
            "forward_model_std": std.mean().item(),
        }

    @th.no_grad()
    def decay_action_weights(self, action_weight_decay: th.Tensor | None) -> None:
        """
        Shrink the action-input weights by ``learning_rate * decay`` (decoupled weight decay, as AdamW).

        :param action_weight_decay: Per-pair decay ``(M,)``, or ``None`` for the config's ``weight_decay``.
        """
        learning_rate = self.optimizer.param_groups[0]["lr"]
        if action_weight_decay is not None:
            shrink = 1.0 - learning_rate * action_weight_decay
            self.model.action_layer.weight.mul_(shrink.view(-1, 1, 1))
        elif self.config.weight_decay > 0.0:
            self.model.action_layer.weight.mul_(1.0 - learning_rate * self.config.weight_decay)
