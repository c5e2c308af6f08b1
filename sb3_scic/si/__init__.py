"""SI-MADDPG: MADDPG with the social-influence bonus of Jaques et al. (ICML 2019), the SCIC paper's SI baseline."""

from sb3_scic.si.bonus import SocialInfluenceReward
from sb3_scic.si.si import SIMADDPG

__all__ = ["SIMADDPG", "SocialInfluenceReward"]
