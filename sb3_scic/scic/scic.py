"""SCIC-MADDPG: MADDPG whose agents are also rewarded for their causal influence on each other."""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3.common.policies import BasePolicy

from sb3_scic.maddpg.hooked import HookedMADDPG
from sb3_scic.maddpg.policies import MlpPolicy
from sb3_scic.scic.bonus import SCIC_ARGUMENTS, SCICConfig, SCICIntrinsicReward

_DEFAULTS = SCICConfig()


class SCICMADDPG(HookedMADDPG):
    """
    SCIC-MADDPG
    Situation-Dependent Causal Influence-Based Cooperative Multi-agent Reinforcement Learning,
    Du et al., AAAI 2024 (https://arxiv.org/abs/2312.09539).

    MADDPG in which agent i's reward is ``r_ex^i + alpha * sum_{j != i} CI^{ij}``, where ``CI^{ij}`` is
    the conditional mutual information ``I(S^j_{t+1}; A^i_t | S^i_t)`` between agent i's action and agent
    j's next observation, estimated under a uniform intervention on agent i's action with Gaussian forward
    models and MINE, and reflecting the estimator as it is at every update (by default through an amortised
    network checked against fresh Monte-Carlo scores at every update, see ``SCICConfig.scoring``). The
    estimator and that network (weights, normalisation statistics, optimizers, memory, update count) are
    part of the model and are saved in and restored from its ``.zip``.

    Every MADDPG argument is accepted (see :class:`sb3_scic.MADDPG`), and the SCIC arguments either as
    keywords (``SCICMADDPG("MlpPolicy", env, alpha=0.01, n_samples=64)``) or as one object
    (``scic=SCICConfig(...)``); they are the fields of :class:`sb3_scic.scic.SCICConfig`, documented
    there. ``model.scic`` holds them. ``estimator_preset="literal"`` trains the estimator of the paper's method
    section as written, without this project's six corrections (``sb3_scic.scic.ESTIMATOR_PRESETS``).

    :param policy: the policy model to use (``"MlpPolicy"``)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param scic: the SCIC arguments as a :class:`SCICConfig` (instead of keywords)
    :param kwargs: MADDPG's arguments and the fields of :class:`SCICConfig`
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    # ``scic`` and every SCICConfig field, each with the config's default (``scic=None``: built from the fields).
    hook_arguments: ClassVar[dict[str, Any]] = {
        "scic": None,
        **{name: getattr(_DEFAULTS, name) for name in SCIC_ARGUMENTS},
    }
    intrinsic_reward: SCICIntrinsicReward
    scic: SCICConfig

    def _set_hook_arguments(self, given: dict[str, Any]) -> None:
        # One attribute, the config, rather than one per field: it is what is saved and what the hook reads.
        scic = given.pop("scic", None)
        if scic is not None and given:
            raise ValueError(f"pass the SCIC arguments either as scic=SCICConfig(...) or as keywords, not both: {given}")
        if scic is not None and not isinstance(scic, SCICConfig):
            raise ValueError(f"scic must be a SCICConfig, got {type(scic).__name__}")
        self.scic = scic if scic is not None else SCICConfig(**given)

    def _setup_model(self) -> None:
        # Held-out validation against same-state draws needs every transition's action before its noise.
        if self.scic.uses_behaviour_actions:
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "store_behaviour_actions": True}
        super()._setup_model()

    def _make_hook(self) -> SCICIntrinsicReward:
        return SCICIntrinsicReward(self.scic, seed=self.seed)

    def _hook_state_dicts(self) -> list[str]:
        estimator = "intrinsic_reward.estimator"
        names = [estimator, f"{estimator}.forward_model_optimizer"]
        if self.scic.mi_estimator == "mine":
            names.append(f"{estimator}.statistics_optimizer")
        if self.scic.scoring == "amortized":
            names += ["intrinsic_reward.amortizer", "intrinsic_reward.amortizer.optimizer"]
        return names

    def _hook_variables(self) -> list[str]:
        # The estimator's update count: after a load the warm-up goes on from where it was.
        return ["intrinsic_reward.estimator_updates"]
