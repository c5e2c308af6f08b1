"""SCIC-MADDPG: MADDPG whose agents are also rewarded for their causal influence on each other."""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, ClassVar, TypeVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_scic.maddpg.maddpg import MADDPG
from sb3_scic.maddpg.policies import MADDPGPolicy, MlpPolicy
from sb3_scic.scic.bonus import SCIC_ARGUMENTS, SCICConfig, SCICIntrinsicReward

SelfSCICMADDPG = TypeVar("SelfSCICMADDPG", bound="SCICMADDPG")


def _constructor_signature() -> inspect.Signature:
    """MADDPG's arguments (less the hook, which SCICMADDPG owns), ``scic`` and every SCICConfig field."""
    maddpg = [p for p in inspect.signature(MADDPG).parameters.values() if p.name != "intrinsic_reward"]
    defaults = SCICConfig()
    scic = [inspect.Parameter("scic", inspect.Parameter.KEYWORD_ONLY, default=None, annotation="SCICConfig | None")]
    scic += [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=getattr(defaults, name)) for name in SCIC_ARGUMENTS
    ]
    return inspect.Signature([*maddpg, *scic])


class SCICMADDPG(MADDPG):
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
    intrinsic_reward: SCICIntrinsicReward
    # What inspect.signature reports (the zoo checks YAML keys against it): the keywords really accepted.
    __signature__ = _constructor_signature()

    def __init__(
        self, policy: str | type[MADDPGPolicy], env: GymEnv | str, *, scic: SCICConfig | None = None, **kwargs: Any
    ) -> None:
        unknown = sorted(set(kwargs) - set(self.__signature__.parameters))
        if unknown:
            raise ValueError(
                f"{type(self).__name__} got unknown argument(s) {unknown}; the SCIC arguments are {list(SCIC_ARGUMENTS)}"
            )
        scic_kwargs = {name: kwargs.pop(name) for name in SCIC_ARGUMENTS if name in kwargs}
        if scic is not None and scic_kwargs:
            raise ValueError(f"pass the SCIC arguments either as scic=SCICConfig(...) or as keywords, not both: {scic_kwargs}")
        if scic is not None and not isinstance(scic, SCICConfig):
            raise ValueError(f"scic must be a SCICConfig, got {type(scic).__name__}")
        if "intrinsic_reward" in kwargs:
            raise ValueError("SCICMADDPG owns its SCIC intrinsic reward; use MADDPG with a callback to plug another one")
        self.scic = scic if scic is not None else SCICConfig.from_kwargs(type(self).__name__, scic_kwargs)
        # The hook is built in _setup_model (before any network), from self.scic.
        super().__init__(policy, env, intrinsic_reward=None, **kwargs)

    def _setup_model(self) -> None:
        # The hook is built here rather than in __init__ because SB3's load() restores the attributes and
        # then calls _setup_model(); bad SCIC arguments still fail before any network is created.
        self.intrinsic_reward = SCICIntrinsicReward(self.scic, seed=self.seed)
        super()._setup_model()

    def set_intrinsic_reward(self, hook: Any) -> None:
        raise ValueError("SCICMADDPG owns its SCIC intrinsic reward; use MADDPG with a callback to plug another one")

    def learn(
        self: SelfSCICMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SCICMADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSCICMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: Any = "auto") -> None:
        if isinstance(load_path_or_dict, dict):
            self._match_saved_estimator(load_path_or_dict.get("intrinsic_reward.estimator"))
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)

    def _match_saved_estimator(self, saved: dict[str, Any] | None) -> None:
        """
        Rebuild the estimator without the parts that a saved estimator lacks (files of earlier versions).

        Models saved before the statistics networks' residual features, the forward models' behaviour
        context and the held-out validation of their action decay existed hold none of their weights or
        buffers; they load as they were trained, with the missing part off in ``scic`` too, so that saving
        and loading again keeps it off.
        """
        if saved is None or self.intrinsic_reward.estimator is None:
            return
        missing = set(self.intrinsic_reward.estimator.state_dict()) - set(saved)
        estimator_kwargs = dict(self.scic.estimator_kwargs or {})
        behaviour_context = self.scic.behaviour_context
        if "statistics_network.residual_layer.weight" in missing:
            estimator_kwargs["statistics_residual_features"] = False
        if "action_validation.action_weight_decay" in missing:
            estimator_kwargs["heldout_fraction"] = 0.0
        if "forward_model.context_layer.weight" in missing:
            behaviour_context = False
            estimator_kwargs.pop("context_dim", None)
        if estimator_kwargs == (self.scic.estimator_kwargs or {}) and behaviour_context == self.scic.behaviour_context:
            return  # nothing this method knows is missing: the strict load names what is
        self.scic = dataclasses.replace(self.scic, estimator_kwargs=estimator_kwargs, behaviour_context=behaviour_context)
        self.intrinsic_reward = SCICIntrinsicReward(self.scic, seed=self.seed)
        self.intrinsic_reward.attach(self)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "intrinsic_reward.estimator", "intrinsic_reward.estimator.forward_model_optimizer"]
        if self.scic.mi_estimator == "mine":
            state_dicts.append("intrinsic_reward.estimator.statistics_optimizer")
        if self.scic.scoring == "amortized":
            state_dicts += ["intrinsic_reward.amortizer", "intrinsic_reward.amortizer.optimizer"]
        return state_dicts, [*variables, "intrinsic_reward.estimator_updates"]
