"""PMIC-MADDPG: MADDPG with the mutual-information critic bonus of Li et al. (ICML 2022), the paper's PMIC baseline."""

from sb3_scic.pmic.bonus import PMICIntrinsicReward
from sb3_scic.pmic.pmic import PMICMADDPG

__all__ = ["PMICMADDPG", "PMICIntrinsicReward"]
