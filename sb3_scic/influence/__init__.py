"""Situation-dependent causal influence between agents (SCIC): forward models, MINE and closed-form estimators.

:class:`CausalInfluenceEstimator` composes the forward models, the MINE statistics networks, the held-out
validation of the forward models' action decay and the Monte-Carlo scoring, each set by its own config.
Works on tensors only; it knows neither the algorithm nor the environments.
"""

from __future__ import annotations

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP
from sb3_scic.influence.action_validation import ActionValidationConfig, HeldoutActionValidation
from sb3_scic.influence.estimator import (
    ACTION_TYPES,
    ESTIMATORS,
    FLAT_KEYWORDS,
    INTERVENTIONS,
    CausalInfluenceEstimator,
    ComponentConfigs,
)
from sb3_scic.influence.forward_model import (
    ForwardModelConfig,
    ForwardModelTrainer,
    PairwiseGaussianForwardModel,
    Prediction,
    ordered_pairs,
)
from sb3_scic.influence.gaussian_kl import (
    durrieu_mixture_kl,
    gaussian_log_self_overlap,
    gaussian_mixture_mutual_information,
)
from sb3_scic.influence.mine import (
    MineConfig,
    MineTrainer,
    PairwiseStatisticsNetwork,
    corrected_dv_loss,
    donsker_varadhan_bound,
    update_log_moving_average,
)
from sb3_scic.influence.monte_carlo import MonteCarloConfig, MonteCarloInfluence
from sb3_scic.influence.numerics import log_mean_exp, logsumexp

__all__ = [
    "ACTION_TYPES",
    "ESTIMATORS",
    "FLAT_KEYWORDS",
    "INTERVENTIONS",
    "ActionValidationConfig",
    "BatchedLinear",
    "BatchedMLP",
    "CausalInfluenceEstimator",
    "ComponentConfigs",
    "ForwardModelConfig",
    "ForwardModelTrainer",
    "HeldoutActionValidation",
    "MineConfig",
    "MineTrainer",
    "MonteCarloConfig",
    "MonteCarloInfluence",
    "PairwiseGaussianForwardModel",
    "PairwiseStatisticsNetwork",
    "Prediction",
    "corrected_dv_loss",
    "donsker_varadhan_bound",
    "durrieu_mixture_kl",
    "gaussian_log_self_overlap",
    "gaussian_mixture_mutual_information",
    "log_mean_exp",
    "logsumexp",
    "ordered_pairs",
    "update_log_moving_average",
]
