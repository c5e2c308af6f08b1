"""sb3-scic: SCIC (situation-dependent causal influence) on top of MADDPG for Stable-Baselines3.

Importing the package registers the paper's tasks as Gymnasium ids (``sb3_scic/Navigation3-v0``, ...).
"""

from sb3_scic.maddpg import MADDPG, IntrinsicRewardCallback, IntrinsicRewardHook
from sb3_scic.pmic import PMICMADDPG, PMICIntrinsicReward
from sb3_scic.scic import SCICMADDPG, SCICIntrinsicReward, SCICRewardCallback
from sb3_scic.si import SIMADDPG, SocialInfluenceReward
from sb3_scic.version import __version__
from sb3_scic.wrappers.registration import ENV_IDS, register_envs

register_envs()

__all__ = [
    "ENV_IDS",
    "MADDPG",
    "PMICMADDPG",
    "SCICMADDPG",
    "SIMADDPG",
    "IntrinsicRewardCallback",
    "IntrinsicRewardHook",
    "PMICIntrinsicReward",
    "SCICIntrinsicReward",
    "SCICRewardCallback",
    "SocialInfluenceReward",
    "__version__",
    "register_envs",
]
