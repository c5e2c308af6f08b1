"""MINE statistics networks ``T_psi(s^i, a^i, s'^j)`` for every ordered agent pair, and the Donsker-Varadhan bound.

Belghazi et al. (2018), "Mutual Information Neural Estimation": for any function ``T``,

    I(S'; A | S) >= E_joint[T] - log E_marginal[exp T],

with equality at ``T = log p(s' | s, a) / p(s' | s) + const``. The gradient of the log-denominator,
``E[exp(T) grad T] / E[exp T]``, is biased when the denominator is estimated on a mini-batch; MINE
replaces the denominator by an exponential moving average over batches. We keep that average in the
log domain so that large statistics never overflow.

:class:`MineTrainer` trains the statistics networks on targets drawn from the forward models for candidate
actions, and gives the per-state estimate of the Monte-Carlo scoring.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP, make_activation
from sb3_scic.common.validation import real
from sb3_scic.influence.config_checks import check_fields, flag, freeze_net_arch, network_checks
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel, Prediction
from sb3_scic.influence.numerics import log_mean_exp, logsumexp, random_subset

# Residual features are clipped to [-10, 10]: beyond that a target is simply implausible under the
# prediction, and unbounded inputs would make the first layer diverge.
_RESIDUAL_CLIP = 10.0


@dataclasses.dataclass(frozen=True)
class MineConfig:
    """
    Settings of the MINE statistics networks and their training.

    :param net_arch: Hidden layer sizes of each pairwise statistics network (at least one).
    :param activation_fn: Activation function of the statistics networks.
    :param learning_rate: Adam learning rate.
    :param batch_size: Number of states of each training batch on which the networks are trained (a random
        subset, each state with ``n_samples`` candidates); the whole batch if ``None``.
    :param moving_average_rate: Weight of the current batch in MINE's moving average of the denominator
        ``E[exp T]``, in ``(0, 1]``.
    :param residual_features: The networks also read, for every sample, where its target lies under the
        forward model's prediction for the sample's own action: the standardised residual of every target
        dimension and, with the forward models' point mass at zero, the log-probability of its "is zero" flag
        (both clipped to ``[-10, 10]``). ``T`` stays a function of ``(s^i, a^i, s'^j)`` trained on the
        Donsker-Varadhan bound; the features only give it the coordinates in which the optimum
        ``log p(s' | s, a) / p(s' | s)`` is simple, without which an influence that exists in few states is
        learned far too slowly. ``False``: the plain statistics network of MINE.
    """

    net_arch: Sequence[int] = (64, 64)
    activation_fn: type[nn.Module] = nn.ReLU
    learning_rate: float = 1e-3
    batch_size: int | None = 128
    moving_average_rate: float = 0.01
    residual_features: bool = True

    def __post_init__(self) -> None:
        check_fields(
            self,
            {
                **network_checks(),
                "moving_average_rate": real(low=0.0, high=1.0, low_open=True),
                "residual_features": flag(),
            },
        )
        freeze_net_arch(self)


def donsker_varadhan_bound(t_joint: th.Tensor, t_marginal: th.Tensor, dim: int | tuple[int, ...]) -> th.Tensor:
    """
    Donsker-Varadhan lower bound ``mean(T_joint) - log mean(exp T_marginal)``.

    :param t_joint: Statistics evaluated on samples of the joint distribution.
    :param t_marginal: Statistics evaluated on samples of the product of the marginals.
    :param dim: Dimension(s) over which the expectations are taken.
    :return: The bound, reduced over ``dim``.
    """
    return t_joint.mean(dim=dim) - log_mean_exp(t_marginal, dim)


class PairwiseStatisticsNetwork(nn.Module):
    """
    One MINE statistics network ``T(s^i, a^i, s'^j)`` per ordered pair, evaluated together.

    The first layer is factorised into state, action and target parts. The state part is shared by
    the ``K`` candidates of a state, and the target part is shared by the joint samples
    ``(a_k, s'_k)`` and the marginal samples ``(a_k, s'_{sigma(k)})``: a marginal sample only permutes
    already projected targets, so neither the forward model nor the first layer runs twice.

    :param n_pairs: Number of ordered pairs ``M``.
    :param obs_dim: Size of the source agent's observation.
    :param action_dim: Size of the source agent's action.
    :param target_dim: Size of the target.
    :param net_arch: Hidden layer sizes (at least one).
    :param activation_fn: Activation function.
    :param residual_dim: Size of the residual features (see :meth:`forward`), ``0`` for none. With them the
        first layer also reads, for every sample, the target's standardised residual under the prediction
        for the sample's own action, ``(s'_d - mean_d(s, a)) / std_d(s, a)``.
    """

    def __init__(
        self,
        n_pairs: int,
        obs_dim: int,
        action_dim: int,
        target_dim: int,
        net_arch: Sequence[int] = (64, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
        residual_dim: int = 0,
    ) -> None:
        super().__init__()
        if len(net_arch) < 1:
            raise ValueError(f"net_arch must have at least one hidden layer, got {list(net_arch)}")
        if residual_dim < 0:
            raise ValueError(f"residual_dim must be non-negative, got {residual_dim}")
        width = net_arch[0]
        fan_in = obs_dim + action_dim + target_dim + residual_dim
        self.state_layer = BatchedLinear(n_pairs, obs_dim, width, fan_in=fan_in)
        self.action_layer = BatchedLinear(n_pairs, action_dim, width, bias=False, fan_in=fan_in)
        self.target_layer = BatchedLinear(n_pairs, target_dim, width, bias=False, fan_in=fan_in)
        self.residual_layer = (
            BatchedLinear(n_pairs, residual_dim, width, bias=False, fan_in=fan_in) if residual_dim > 0 else None
        )
        self.activation = make_activation(activation_fn)
        self.trunk = BatchedMLP(n_pairs, width, 1, net_arch[1:], activation_fn)

    def forward(
        self,
        pair_obs: th.Tensor,
        pair_actions: th.Tensor,
        pair_targets: th.Tensor,
        shift: int,
        residuals: tuple[th.Tensor, th.Tensor] | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Statistics of joint and marginal samples.

        :param pair_obs: Normalised source observations ``(M, B, obs_dim)``.
        :param pair_actions: Candidate actions ``(M, B, K, action_dim)``.
        :param pair_targets: Targets generated for those candidates ``(M, B, K, target_dim)``.
        :param shift: Marginal samples pair candidate ``k`` with the target of candidate
            ``(k - shift) mod K``; any ``0 < shift < K`` is a derangement, so the paired target was
            generated from an independent candidate.
        :param residuals: Required with ``residual_dim > 0``: the residual features ``(M, B, K, residual_dim)``
            of the joint samples and of the marginal samples (target ``(k - shift) mod K`` under the
            prediction for candidate ``k``).
        :return: ``T`` of the joint samples and of the marginal samples, each ``(M, B, K)``.
        """
        n_samples = pair_actions.shape[2]
        if not 0 < shift < n_samples:
            raise ValueError(f"shift must be in [1, K - 1] = [1, {n_samples - 1}], got {shift}")
        state_part = self.state_layer(pair_obs).unsqueeze(2)
        action_part = self.action_layer(pair_actions)
        target_part = self.target_layer(pair_targets)
        base = action_part.add_(state_part)
        # Fresh tensors updated in place (the in-place inputs are not needed by autograd): one
        # allocation per hidden tensor, and no concatenation of joint and marginal samples.
        joint_hidden = target_part + base
        marginal_hidden = target_part.roll(shift, dims=2).add_(base)
        if self.residual_layer is not None:
            if residuals is None:
                raise ValueError("residuals are required by a statistics network with residual features")
            joint_hidden.add_(self.residual_layer(residuals[0]))
            marginal_hidden.add_(self.residual_layer(residuals[1]))
        t_joint = self.trunk(self.activation(joint_hidden)).squeeze(-1)
        t_marginal = self.trunk(self.activation(marginal_hidden)).squeeze(-1)
        return t_joint, t_marginal


def corrected_dv_loss(t_joint: th.Tensor, t_marginal: th.Tensor, log_denominator: th.Tensor) -> th.Tensor:
    """
    Loss whose gradient is MINE's bias-corrected gradient of the Donsker-Varadhan bound, per pair.

    The gradient of ``log E[exp T]`` is ``E[exp(T) grad T] / E[exp T]``; estimating the denominator on
    the mini-batch biases it, so MINE divides by a moving average instead. Differentiating
    ``exp(log_mean_exp(T) - c)`` with ``c`` held fixed gives exactly ``mean(exp(T) grad T) / exp(c)``.

    Expectations are pooled over states and candidates: the pooled bound is a valid lower bound of the
    conditional mutual information averaged over states, and its maximiser is the log density ratio up
    to one constant, to which the per-state estimate ``mean T_joint - log mean exp T_marginal`` is
    invariant.

    :param t_joint: Statistics of joint samples ``(M, B, K)``.
    :param t_marginal: Statistics of marginal samples ``(M, B, K)``.
    :param log_denominator: Log of the moving average of ``E_marginal[exp T]`` per pair, ``(M,)``;
        treated as a constant.
    :return: The loss per pair ``(M,)``; minimising it maximises the bound.
    """
    joint_mean = t_joint.mean(dim=(1, 2))
    corrected_denominator = th.exp(log_mean_exp(t_marginal, dim=(1, 2)) - log_denominator.detach())
    return corrected_denominator - joint_mean


def update_log_moving_average(
    log_moving_average: th.Tensor, log_batch_mean: th.Tensor, rate: float, initialized: bool
) -> th.Tensor:
    """
    Exponential moving average ``(1 - rate) * average + rate * batch`` of ``E[exp T]``, in the log domain.

    :param log_moving_average: Current log moving average ``(M,)``.
    :param log_batch_mean: Log of this batch's ``mean(exp T_marginal)`` ``(M,)``.
    :param rate: Weight of the batch.
    :param initialized: Whether ``log_moving_average`` holds a value yet; if not, the batch replaces it.
    :return: The new log moving average ``(M,)``.
    """
    if not initialized:
        return log_batch_mean.detach().clone()
    return th.logaddexp(log_moving_average + math.log1p(-rate), log_batch_mean.detach() + math.log(rate))


def sample_shift(n_samples: int, generator: th.Generator | None, device: th.device) -> int:
    """
    The cyclic shift that pairs each candidate with the target of another for the marginal samples.

    A shift by ``1..K-1`` is a derangement: each candidate meets a target generated from another, independent
    one. Candidates are i.i.d., so one shift can serve a whole call (one device sync).

    :param n_samples: Number of candidates ``K`` per state.
    :param generator: Generator of the draw; the global one if ``None``.
    :param device: Device of the generator.
    :return: The shift, uniform in ``[1, K - 1]``.
    """
    return int(th.randint(1, n_samples, (1,), generator=generator, device=device).item())


def sample_targets(prediction: Prediction, generator: th.Generator | None) -> th.Tensor:
    """
    Targets drawn from the forward models' prediction, as the statistics networks read them.

    :param prediction: Prediction for the candidates, each part ``(M, b, K, D)``.
    :param generator: Generator of the draws; the global one if ``None``.
    :return: ``(M, b, K, D)`` normalised values, or with a point mass at zero ``(M, b, K, 2 D)``: the values
        (zero where the drawn flag is set) followed by the "is zero" flags.
    """
    mean, var, zero_logit = prediction
    noise = th.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    value = noise.mul_(var.sqrt()).add_(mean)
    if zero_logit is None:
        return value
    uniform = th.rand(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    is_zero = (uniform < th.sigmoid(zero_logit)).to(mean.dtype)
    return th.cat([value.mul_(1.0 - is_zero), is_zero], dim=-1)


def residual_features(prediction: Prediction, samples: th.Tensor, shift: int) -> tuple[th.Tensor, th.Tensor]:
    """
    Where each joint and marginal sample's target lies under the prediction for the sample's action.

    :param prediction: Forward-model prediction for the candidates ``(M, b, K, D)``.
    :param samples: Targets drawn from it (:func:`sample_targets`).
    :param shift: The marginal samples' shift (see :meth:`PairwiseStatisticsNetwork.forward`).
    :return: The features of the joint and of the marginal samples, each ``(M, b, K, D)`` (standardised
        residuals) or, with the atom, ``(M, b, K, 2 D)`` (residuals, zero for a zero target, and the
        log-probability of the drawn flag), clipped to ``[-10, 10]``.
    """
    mean, var, zero_logit = prediction
    std = var.sqrt()

    def features(targets: th.Tensor) -> th.Tensor:
        if zero_logit is None:
            return ((targets - mean) / std).clamp_(-_RESIDUAL_CLIP, _RESIDUAL_CLIP)
        value, is_zero = targets.split(mean.shape[-1], dim=-1)
        # A zero target has no Gaussian residual; its flag's log-probability says how likely it was.
        residual = ((value - mean) / std).mul_(1.0 - is_zero).clamp_(-_RESIDUAL_CLIP, _RESIDUAL_CLIP)
        flag_log_prob = th.where(is_zero.bool(), F.logsigmoid(zero_logit), F.logsigmoid(-zero_logit))
        return th.cat([residual, flag_log_prob.clamp_(min=-_RESIDUAL_CLIP)], dim=-1)

    return features(samples), features(samples.roll(shift, dims=2))


class MineTrainer:
    """
    MINE on the forward models' samples: the statistics networks' training step and per-state estimate.

    Joint samples are ``(a_k, s'_k)`` with ``s'_k`` drawn from the forward models for candidate ``a_k``;
    marginal samples pair ``a_k`` with the target of another candidate (a cyclic shift, see
    :func:`sample_shift`), so that both come from one forward pass.

    :param network: The statistics networks (the optimizer is made for its parameters, on their device).
    :param config: Training settings: ``learning_rate``, ``batch_size``, ``moving_average_rate`` and
        ``residual_features`` (which must match whether ``network`` reads residuals).
    """

    def __init__(self, network: PairwiseStatisticsNetwork, config: MineConfig) -> None:
        if config.residual_features != (network.residual_layer is not None):
            raise ValueError(
                f"MineConfig.residual_features is {config.residual_features}, but the statistics network "
                f"{'does not read' if config.residual_features else 'reads'} residual features"
            )
        self.network = network
        self.config = config
        self.optimizer = th.optim.Adam(network.parameters(), lr=config.learning_rate)

    def statistics(
        self, pair_obs: th.Tensor, pair_actions: th.Tensor, prediction: Prediction, shift: int, generator: th.Generator | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        ``T`` of joint and marginal samples drawn from the prediction for the candidates.

        :param pair_obs: Normalised source observations ``(M, b, input_dim)``.
        :param pair_actions: Candidate actions ``(M, b, K, action_dim)``.
        :param prediction: The forward models' prediction for them, each part ``(M, b, K, D)``.
        :param shift: The marginal samples' shift (:func:`sample_shift`).
        :param generator: Generator of the target draws; the global one if ``None``.
        :return: ``T`` of the joint and of the marginal samples, each ``(M, b, K)``.
        """
        with th.no_grad():
            samples = sample_targets(prediction, generator)
            residuals = residual_features(prediction, samples, shift) if self.config.residual_features else None
        return self.network(pair_obs, pair_actions, samples, shift, residuals)

    def subset(self, obs: th.Tensor, generator: th.Generator | None) -> th.Tensor:
        """
        :param obs: A training batch of observations ``(B, N, obs_dim)``.
        :param generator: Generator of the subset; the global one if ``None``.
        :return: ``batch_size`` of its states drawn at random, or all of them if not more.
        """
        batch_size = obs.shape[0]
        if self.config.batch_size is not None and batch_size > self.config.batch_size:
            return obs[random_subset(batch_size, self.config.batch_size, generator, obs.device)]
        return obs

    def step(
        self,
        forward_model: PairwiseGaussianForwardModel,
        pair_obs: th.Tensor,
        pair_actions: th.Tensor,
        shift: int,
        chunk_size: int,
        moving_average: tuple[th.Tensor, th.Tensor],
        generator: th.Generator | None,
    ) -> dict[str, float]:
        """
        One gradient step of the statistics networks on the bias-corrected Donsker-Varadhan bound.

        The loss is a mean over states, so it is accumulated ``chunk_size`` states at a time (the gradient of
        the sum equals that of the whole batch): small temporaries are much faster on CPU than one
        ``(M, B, 2K, width)`` tensor, and memory stays bounded for any batch size.

        :param forward_model: The forward models the targets are drawn from (not trained here).
        :param pair_obs: Normalised source observations ``(M, B, input_dim)``.
        :param pair_actions: Candidate actions ``(M, B, K, action_dim)``.
        :param shift: The marginal samples' shift (:func:`sample_shift`).
        :param chunk_size: Number of states per chunk.
        :param moving_average: The log moving average of ``E[exp T_marginal]`` per pair ``(M,)`` and whether it
            holds a value yet (a bool scalar), both updated in place.
        :param generator: Generator of the target draws; the global one if ``None``.
        :return: ``mine_bound`` (pooled Donsker-Varadhan bound, mean over pairs), ``mine_loss`` and
            ``mine_log_moving_average`` (mean over pairs).
        """
        log_moving_average, moving_average_initialized = moving_average
        n_pairs, batch_size = pair_obs.shape[:2]
        initialized = bool(moving_average_initialized.item())
        log_denominator = log_moving_average.clone()
        self.optimizer.zero_grad(set_to_none=True)
        loss_sum = 0.0
        joint_mean = th.zeros(n_pairs, device=pair_obs.device)
        log_marginal_parts = []
        for start in range(0, batch_size, chunk_size):
            chunk_obs = pair_obs[:, start : start + chunk_size]
            chunk_actions = pair_actions[:, start : start + chunk_size]
            weight = chunk_obs.shape[1] / batch_size
            with th.no_grad():
                prediction = forward_model(chunk_obs, chunk_actions)
            t_joint, t_marginal = self.statistics(chunk_obs, chunk_actions, prediction, shift, generator)
            if not initialized and start == 0:
                # No moving average yet: the first chunk's own denominator stands in for it.
                log_denominator = log_mean_exp(t_marginal.detach(), dim=(1, 2))
            loss = corrected_dv_loss(t_joint, t_marginal, log_denominator).sum() * weight
            loss.backward()
            loss_sum += loss.item()
            joint_mean += t_joint.detach().mean(dim=(1, 2)) * weight
            log_marginal_parts.append(log_mean_exp(t_marginal.detach(), dim=(1, 2)) + math.log(weight))
        self.optimizer.step()

        log_marginal = logsumexp(th.stack(log_marginal_parts), dim=0)
        log_moving_average.copy_(
            update_log_moving_average(log_moving_average, log_marginal, self.config.moving_average_rate, initialized)
        )
        moving_average_initialized.fill_(True)
        return {
            "mine_bound": (joint_mean - log_marginal).mean().item(),
            "mine_loss": loss_sum / n_pairs,
            "mine_log_moving_average": log_moving_average.mean().item(),
        }
