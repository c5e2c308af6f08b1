"""PMIC-MADDPG: MADDPG whose critics are driven towards the state-action dependence of superior episodes."""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3.common.policies import BasePolicy

from sb3_scic.maddpg.hooked import HookedMADDPG
from sb3_scic.maddpg.policies import MlpPolicy
from sb3_scic.pmic.bonus import PMICIntrinsicReward


class PMICMADDPG(HookedMADDPG):
    """
    PMIC-MADDPG
    PMIC: Improving Multi-Agent Reinforcement Learning with Progressive Mutual Information Collaboration,
    Li et al., ICML 2022 (https://arxiv.org/abs/2203.08553, https://github.com/yeshenpy/PMIC).

    MADDPG in which every critic's target gains ``c_max * I_lower(s, a) - c_min * I_upper(s, a)``: a
    Jensen-Shannon lower bound on the mutual information between the global state and the joint action,
    trained on the transitions of superior episodes, and a CLUB upper bound trained on those of inferior
    ones (see :class:`sb3_scic.pmic.PMICIntrinsicReward`, which also lists where this differs from
    PMIC's release). Both networks, their optimizers and the dual buffer are saved in the ``.zip``.

    Every MADDPG argument is accepted (see :class:`sb3_scic.MADDPG`); the PMIC ones are:

    :param c_max: weight of the MI lower bound (0.01, PMIC's run.sh)
    :param c_min: weight of the CLUB upper bound (0.1, PMIC's run.sh)
    :param dual_buffer_capacity: transitions per store of the dual buffer (1,000)
    :param min_superior: superior transitions before the bonus starts (500)
    :param return_mean_window: episodes in the running mean of returns (1,000)
    :param mi_learning_rate: Adam learning rate of both bounds (1e-4)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    hook_arguments: ClassVar[dict[str, Any]] = {
        "c_max": 0.01,
        "c_min": 0.1,
        "dual_buffer_capacity": 1000,
        "min_superior": 500,
        "return_mean_window": 1000,
        "mi_learning_rate": 1e-4,
    }
    intrinsic_reward: PMICIntrinsicReward
    c_max: float
    c_min: float
    dual_buffer_capacity: int
    min_superior: int
    return_mean_window: int
    mi_learning_rate: float

    def _make_hook(self) -> PMICIntrinsicReward:
        return PMICIntrinsicReward(
            c_max=self.c_max,
            c_min=self.c_min,
            capacity=self.dual_buffer_capacity,
            min_superior=self.min_superior,
            mean_window=self.return_mean_window,
            learning_rate=self.mi_learning_rate,
            seed=self.seed,
        )

    def _hook_state_dicts(self) -> list[str]:
        hook = "intrinsic_reward"
        return [
            f"{hook}.lower_bound",
            f"{hook}.upper_bound",
            f"{hook}.dual_buffer",
            f"{hook}.lower_bound_optimizer",
            f"{hook}.upper_bound_optimizer",
        ]
