"""SCIC-MADDPG: MADDPG with the situation-dependent causal influence bonus (Du et al., AAAI 2024)."""

from sb3_scic.scic.bonus import ESTIMATOR_PRESETS, SCIC_ARGUMENTS, EstimatorPreset, SCICConfig, SCICIntrinsicReward
from sb3_scic.scic.callbacks import SCICRewardCallback
from sb3_scic.scic.scic import SCICMADDPG

__all__ = [
    "ESTIMATOR_PRESETS",
    "SCICMADDPG",
    "SCIC_ARGUMENTS",
    "EstimatorPreset",
    "SCICConfig",
    "SCICIntrinsicReward",
    "SCICRewardCallback",
]
