"""Intrinsic-reward modules that relabel sampled rewards per agent (SCIC, SI, PMIC)."""

from sb3_scic.intrinsic.callbacks import IntrinsicRewardCallback, SCICRewardCallback
from sb3_scic.intrinsic.pmic import PMICIntrinsicReward
from sb3_scic.intrinsic.scic import ESTIMATOR_PRESETS, SCIC_ARGUMENTS, EstimatorPreset, SCICConfig, SCICIntrinsicReward
from sb3_scic.intrinsic.social_influence import SocialInfluenceReward

__all__ = [
    "ESTIMATOR_PRESETS",
    "SCIC_ARGUMENTS",
    "EstimatorPreset",
    "IntrinsicRewardCallback",
    "PMICIntrinsicReward",
    "SCICConfig",
    "SCICIntrinsicReward",
    "SCICRewardCallback",
    "SocialInfluenceReward",
]
