"""MINE statistics networks ``T_psi(s^i, a^i, s'^j)`` for every ordered agent pair, and the Donsker-Varadhan bound.

Belghazi et al. (2018), "Mutual Information Neural Estimation": for any function ``T``,

    I(S'; A | S) >= E_joint[T] - log E_marginal[exp T],

with equality at ``T = log p(s' | s, a) / p(s' | s) + const``. The gradient of the log-denominator,
``E[exp(T) grad T] / E[exp T]``, is biased when the denominator is estimated on a mini-batch; MINE
replaces the denominator by an exponential moving average over batches. We keep that average in the
log domain so that large statistics never overflow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch as th
from torch import nn

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP, make_activation
from sb3_scic.influence.numerics import log_mean_exp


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
