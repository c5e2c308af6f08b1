"""The residual features of MINE's statistics networks: exact values, the marginal's pairing, and the switch."""

from __future__ import annotations

import pytest
import torch as th
from torch.nn import functional as F

from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.forward_model import Prediction
from sb3_scic.influence.mine import PairwiseStatisticsNetwork, residual_features


def make_estimator(**kwargs) -> CausalInfluenceEstimator:
    return CausalInfluenceEstimator(2, 3, 2, n_samples=4, estimator="mine", seed=0, device="cpu", **kwargs)


def test_residual_features_exact_values_and_marginal_pairing():
    generator = th.Generator().manual_seed(0)
    shape = (2, 1, 4, 3)  # (pairs, states, candidates, target dims)
    mean, var = th.randn(shape, generator=generator), th.rand(shape, generator=generator) + 0.5
    zero_logit = th.randn(shape, generator=generator)
    value = th.randn(shape, generator=generator)
    is_zero = (th.rand(shape, generator=generator) < 0.3).float()
    value = value * (1 - is_zero)
    samples = th.cat([value, is_zero], dim=-1)
    value[0, 0, 2, 0] = mean[0, 0, 2, 0] + 100.0 * var[0, 0, 2, 0].sqrt()  # far out: clipped at 10
    is_zero[0, 0, 2, 0] = 0.0
    samples = th.cat([value, is_zero], dim=-1)

    joint, marginal = residual_features(Prediction(mean, var, zero_logit), samples, shift=1)

    def expected(k_target: int, k_prediction: int) -> th.Tensor:
        v, z = value[:, :, k_target], is_zero[:, :, k_target]
        m, s, logit = mean[:, :, k_prediction], var[:, :, k_prediction].sqrt(), zero_logit[:, :, k_prediction]
        residual = ((v - m) / s * (1 - z)).clamp(-10, 10)
        flag = th.where(z.bool(), F.logsigmoid(logit), F.logsigmoid(-logit)).clamp(min=-10)
        return th.cat([residual, flag], dim=-1)

    for k in range(4):
        th.testing.assert_close(joint[:, :, k], expected(k, k))
        # Marginal sample k pairs candidate k's prediction with the target drawn for candidate k - shift.
        th.testing.assert_close(marginal[:, :, k], expected((k - 1) % 4, k))
    assert joint[0, 0, 2, 0].item() == 10.0


def test_plain_statistics_network_without_residual_features():
    plain, with_features = make_estimator(statistics_residual_features=False), make_estimator()
    assert plain.mine_trainer is not None and plain.mine_trainer.config.residual_features is False
    assert plain.statistics_network is not None and plain.statistics_network.residual_layer is None
    assert with_features.statistics_network is not None and with_features.statistics_network.residual_layer is not None
    # Value and flag per target dimension, as the targets themselves.
    assert with_features.statistics_network.residual_layer.weight.shape[1] == 2 * 3
    extra = set(with_features.state_dict()) - set(plain.state_dict())
    assert extra == {"statistics_network.residual_layer.weight"}


def test_statistics_network_requires_its_residuals():
    network = PairwiseStatisticsNetwork(2, 3, 2, 4, residual_dim=4)
    args = (th.zeros(2, 1, 3), th.zeros(2, 1, 4, 2), th.zeros(2, 1, 4, 4), 1)
    with pytest.raises(ValueError, match="residuals are required"):
        network(*args)
    t_joint, t_marginal = network(*args, residuals=(th.zeros(2, 1, 4, 4), th.ones(2, 1, 4, 4)))
    assert t_joint.shape == t_marginal.shape == (2, 1, 4)
    assert not th.allclose(t_joint, t_marginal)  # the residuals reach the statistics
    with pytest.raises(ValueError, match="residual_dim"):
        PairwiseStatisticsNetwork(2, 3, 2, 4, residual_dim=-1)
