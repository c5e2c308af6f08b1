"""Intrinsic-reward modules that relabel sampled rewards per agent (SCIC; SI and PMIC to follow)."""

from sb3_scic.intrinsic.callbacks import IntrinsicRewardCallback, SCICRewardCallback
from sb3_scic.intrinsic.scic import SCICIntrinsicReward
from sb3_scic.intrinsic.score_cache import TransitionScoreCache

__all__ = ["IntrinsicRewardCallback", "SCICIntrinsicReward", "SCICRewardCallback", "TransitionScoreCache"]
