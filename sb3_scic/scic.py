"""SCIC-MADDPG: MADDPG whose agents are also rewarded for their causal influence on each other."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_scic.intrinsic.scic import SCICIntrinsicReward
from sb3_scic.maddpg.maddpg import MADDPG
from sb3_scic.maddpg.policies import MADDPGPolicy, MlpPolicy

SelfSCICMADDPG = TypeVar("SelfSCICMADDPG", bound="SCICMADDPG")


class SCICMADDPG(MADDPG):
    """
    SCIC-MADDPG
    Situation-Dependent Causal Influence-Based Cooperative Multi-agent Reinforcement Learning,
    Du et al., AAAI 2024 (https://arxiv.org/abs/2312.09539).

    MADDPG in which agent i's reward is ``r_ex^i + alpha * sum_{j != i} CI^{ij}``, where ``CI^{ij}`` is
    the conditional mutual information ``I(S^j_{t+1}; A^i_t | S^i_t)`` between agent i's action and agent
    j's next observation, estimated under a uniform intervention on agent i's action with Gaussian forward
    models and MINE. The estimator (networks, normalisation statistics, optimizers) is part of the model
    and is saved in and restored from its ``.zip``.

    Every MADDPG argument is accepted (see :class:`sb3_scic.MADDPG`); the SCIC ones are:

    :param alpha: weight of the intrinsic reward (0.01 in the paper)
    :param n_samples: candidate actions K per state for the intervention (64 in the paper)
    :param estimator: ``"mine"`` (the paper) or ``"gaussian_kl"``
    :param intervention: ``"uniform"`` (the paper) or ``"buffer"`` (the "SCIC w/o intervention" ablation)
    :param estimator_kwargs: further arguments of :class:`sb3_scic.influence.CausalInfluenceEstimator`
    :param estimator_updates_per_step: estimator training steps per gradient step
    :param bonus_warmup_steps: environment steps before the bonus is applied
    :param bonus_clip: clip each agent's bonus to ``[0, bonus_clip]``; ``None``: no clipping
    :param max_staleness: largest age, in estimator updates, of a reused cached score (0: always rescore)
    :param significance_threshold: CI above which a state is logged as significant
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    intrinsic_reward: SCICIntrinsicReward

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        critic_learning_rate: float | Schedule | None = None,
        buffer_size: int = 1_000_000,
        learning_starts: int | None = None,
        batch_size: int = 1024,
        tau: float = 0.01,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 100,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        exploration_std: float = 0.1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float | None = 0.5,
        others_actions: str = "buffer",
        actor_regularization: float = 1e-3,
        alpha: float = 0.01,
        n_samples: int = 64,
        estimator: str = "mine",
        intervention: str = "uniform",
        estimator_kwargs: dict[str, Any] | None = None,
        estimator_updates_per_step: int = 1,
        bonus_warmup_steps: int = 0,
        bonus_clip: float | None = None,
        max_staleness: int = 10_000,
        significance_threshold: float = 0.1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        self.alpha = alpha
        self.n_samples = n_samples
        self.estimator = estimator
        self.intervention = intervention
        self.estimator_kwargs = estimator_kwargs
        self.estimator_updates_per_step = estimator_updates_per_step
        self.bonus_warmup_steps = bonus_warmup_steps
        self.bonus_clip = bonus_clip
        self.max_staleness = max_staleness
        self.significance_threshold = significance_threshold
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            critic_learning_rate=critic_learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            exploration_std=exploration_std,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            max_grad_norm=max_grad_norm,
            others_actions=others_actions,
            actor_regularization=actor_regularization,
            # Built in _setup_model (before any network), from the attributes set above.
            intrinsic_reward=None,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _make_hook(self, seed: int | None) -> SCICIntrinsicReward:
        return SCICIntrinsicReward(
            alpha=self.alpha,
            n_samples=self.n_samples,
            estimator=self.estimator,
            intervention=self.intervention,
            estimator_kwargs=self.estimator_kwargs,
            estimator_updates_per_step=self.estimator_updates_per_step,
            bonus_warmup_steps=self.bonus_warmup_steps,
            bonus_clip=self.bonus_clip,
            max_staleness=self.max_staleness,
            significance_threshold=self.significance_threshold,
            seed=seed,
        )

    def _setup_model(self) -> None:
        # The hook is built here rather than in __init__ because SB3's load() restores the attributes and
        # then calls _setup_model(); bad SCIC arguments still fail before any network is created.
        self.intrinsic_reward = self._make_hook(self.seed)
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

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "intrinsic_reward.estimator", "intrinsic_reward.estimator.forward_model_optimizer"]
        if self.estimator == "mine":
            state_dicts.append("intrinsic_reward.estimator.statistics_optimizer")
        return state_dicts, variables
