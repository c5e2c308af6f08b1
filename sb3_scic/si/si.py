"""SI-MADDPG: MADDPG whose agents are also rewarded for their social influence on each other."""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3.common.policies import BasePolicy

from sb3_scic.maddpg.hooked import HookedMADDPG
from sb3_scic.maddpg.policies import MlpPolicy
from sb3_scic.si.bonus import SocialInfluenceReward


class SIMADDPG(HookedMADDPG):
    """
    SI-MADDPG
    Social Influence as Intrinsic Motivation for Multi-Agent Deep Reinforcement Learning, Jaques et al.,
    ICML 2019 (https://arxiv.org/abs/1810.08647), model-of-other-agents variant, as the SCIC paper's SI
    baseline: every agent carries the social-influence reward.

    MADDPG in which agent i's reward is ``r^i + alpha * sum_{j != i} KL(p(a^j_{t+1} | s_t, a_t) ||
    E_{a~ ~ pi_i}[p(a^j_{t+1} | s_t, a~, a^{-i}_t)])`` (see :class:`sb3_scic.si.SocialInfluenceReward`).
    The model of other agents and its optimizer are part of the model and are saved in its ``.zip``.

    Every MADDPG argument is accepted (see :class:`sb3_scic.MADDPG`); the SI ones are:

    :param alpha: weight of the intrinsic reward (0.01, SCIC's alpha)
    :param n_samples: counterfactual actions K per agent and state (64, SCIC's K)
    :param moa_net_arch: hidden layers of the model of other agents
    :param moa_learning_rate: its Adam learning rate
    :param moa_updates_per_step: its training steps per gradient step
    :param bonus_warmup_steps: environment steps before the bonus is applied
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    hook_arguments: ClassVar[dict[str, Any]] = {
        "alpha": 0.01,
        "n_samples": 64,
        "moa_net_arch": (64, 64),
        "moa_learning_rate": 1e-3,
        "moa_updates_per_step": 1,
        "bonus_warmup_steps": 0,
    }
    intrinsic_reward: SocialInfluenceReward
    alpha: float
    n_samples: int
    moa_net_arch: tuple[int, ...]
    moa_learning_rate: float
    moa_updates_per_step: int
    bonus_warmup_steps: int

    def _make_hook(self) -> SocialInfluenceReward:
        return SocialInfluenceReward(
            alpha=self.alpha,
            n_samples=self.n_samples,
            net_arch=self.moa_net_arch,
            learning_rate=self.moa_learning_rate,
            model_updates_per_step=self.moa_updates_per_step,
            bonus_warmup_steps=self.bonus_warmup_steps,
            seed=self.seed,
        )

    def _hook_state_dicts(self) -> list[str]:
        return ["intrinsic_reward.next_action_model", "intrinsic_reward.optimizer"]
