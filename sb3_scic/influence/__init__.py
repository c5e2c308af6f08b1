"""Situation-dependent causal influence between agents (SCIC): forward models, MINE and closed-form estimators.

Works on tensors only; it knows neither the algorithm nor the environments.
"""

from __future__ import annotations

from sb3_scic.common.batched_mlp import BatchedLinear, BatchedMLP
from sb3_scic.influence.estimator import ACTION_TYPES, ESTIMATORS, INTERVENTIONS, CausalInfluenceEstimator
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel, Prediction, ordered_pairs
from sb3_scic.influence.gaussian_kl import (
    durrieu_mixture_kl,
    gaussian_log_self_overlap,
    gaussian_mixture_mutual_information,
)
from sb3_scic.influence.mine import (
    PairwiseStatisticsNetwork,
    corrected_dv_loss,
    donsker_varadhan_bound,
    update_log_moving_average,
)
from sb3_scic.influence.numerics import log_mean_exp, logsumexp

__all__ = [
    "ACTION_TYPES",
    "ESTIMATORS",
    "INTERVENTIONS",
    "BatchedLinear",
    "BatchedMLP",
    "CausalInfluenceEstimator",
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
