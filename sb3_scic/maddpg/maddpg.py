"""MADDPG as a Stable-Baselines3 off-policy algorithm."""

from __future__ import annotations

import io
import pathlib
import pickle
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, polyak_update, update_learning_rate
from torch.nn import functional as F

from sb3_scic.common.atomic_files import atomic_path, check_model_archive, load_pickle, readable_path
from sb3_scic.common.batched_mlp import clip_grad_norm_per_member_
from sb3_scic.common.validation import (
    Check,
    boolean,
    check_arguments,
    choice,
    integer,
    learning_rate,
    optional,
    real,
    train_frequency,
)
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook
from sb3_scic.maddpg.joint_spaces import JointSpec, joint_spec
from sb3_scic.maddpg.policies import MADDPGPolicy, MlpPolicy

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")

OTHERS_ACTIONS = ("buffer", "current")


class MADDPG(OffPolicyAlgorithm):
    """
    Multi-Agent Deep Deterministic Policy Gradient (MADDPG)
    Multi-Agent Actor-Critic for Mixed Cooperative-Competitive Environments, Lowe et al. 2017.

    Paper: https://arxiv.org/abs/1706.02275
    Reference implementation: https://github.com/openai/maddpg

    Every agent i has a decentralised actor mu_i(o_i) and a centralised critic Q_i(o_1..o_N, a_1..a_N),
    both with target networks. Critic i regresses on agent i's own reward
    ``r_i + gamma * (1 - done) * Q'_i(o', mu'(o'))``; actor i follows the gradient of Q_i with the other
    agents' actions taken from the batch. All actors and all critics are evaluated as single batched
    modules, so one backward pass updates every agent.

    The environment must be a joint env: observation ``Box((n_agents, obs_dim))``, action
    ``Box((n_agents, act_dim))`` or ``MultiDiscrete([n] * n_agents)``, per-agent rewards in
    ``info["agent_rewards"]`` (see ``sb3_scic.wrappers``).

    :param policy: The policy model to use (``"MlpPolicy"`` or a :class:`MADDPGPolicy` subclass)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of the actors (and of the critics unless ``critic_learning_rate``
        is given), a float or a schedule of the remaining progress (from 1 to 0)
    :param critic_learning_rate: learning rate of the critics; ``None`` uses ``learning_rate``
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps to collect before learning starts; the default, batch_size * 25,
        is the reference code's warm-up of ``batch_size * max_episode_len``
    :param random_warmup: act uniformly at random until ``learning_starts`` (SB3's warm-up); ``False`` acts
        with the actors and their exploration noise from the first step, as PMIC's release does
        (``run_maxminMADDPG.py`` calls ``policy.select_action`` from step 0)
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps, or pass a frequency and unit like
        ``(5, "step")`` or ``(2, "episode")`` (a list such as ``[1, "episode"]``, as JSON / YAML give it, is
        taken as that tuple). The default ``(1, "episode")`` is the SCIC paper's Algorithm 1: store an
        episode, then update once (with ``gradient_steps=1``); the MADDPG reference code (openai/maddpg,
        ``maddpg/trainer/maddpg.py``, ``update``: ``if not t % 100 == 0``) updates every 100 steps instead
        (``train_freq=100``). With 25-step episodes a step frequency that is a multiple of 25 falls on episode
        ends: ``train_freq=100`` with ``learning_starts=1024`` updates at steps 1100, 1200, ..., PMIC's
        release schedule (``run_maxminMADDPG.py``: at an episode end, ``if total_timesteps >= 1024 and
        total_timesteps % 100 == 0``).
    :param gradient_steps: How many gradient steps to do after each rollout; ``-1`` does as many gradient
        steps as steps done in the environment during the rollout.
    :param action_noise: the action noise for Box actions, of shape ``(n_agents, act_dim)`` so that every
        agent has its own; ``None`` builds Gaussian noise of std ``exploration_std``. PMIC's release explores
        with :class:`~sb3_scic.maddpg.noise.DecayingOrnsteinUhlenbeckNoise`
    :param exploration_std: std of the default Gaussian exploration noise (in the [-1, 1] action scale)
    :param replay_buffer_class: replay buffer class, :class:`MultiAgentReplayBuffer` by default
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation.
    :param max_grad_norm: clip each agent's actor and critic gradient to this norm (``None``: no clipping)
    :param others_actions: the other agents' actions in actor i's update: ``"buffer"`` (the paper, from
        the batch) or ``"current"`` (from the current actors, without gradient; with a team critic this is
        PMIC's release, whose one actor loss ``-Q(s, mu_1(o_1), ..., mu_N(o_N))`` gives actor i the same
        gradient)
    :param actor_regularization: weight of the squared pre-activation penalty of the actors (the reference
        code's 1e-3, which keeps tanh and the Gumbel-softmax out of saturation)
    :param intrinsic_reward: hook adding per-agent bonuses to the sampled rewards (see
        :class:`IntrinsicRewardHook`); ``None`` is plain MADDPG
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation (``net_arch``,
        ``share_actor_parameters``, ``share_critic_parameters``, ``critic`` (``"per_agent"`` or PMIC's
        ``"team"``), ``gumbel_temperature``, ...)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    # One check per argument, run on the constructor's arguments and again in _setup_model (load() sets
    # its **kwargs as attributes without the constructor). A subclass extends the table with its own.
    argument_checks: ClassVar[dict[str, Check]] = {
        "learning_rate": learning_rate(),
        "critic_learning_rate": optional(learning_rate()),
        "buffer_size": integer(minimum=1),
        "learning_starts": optional(integer(minimum=0)),
        "random_warmup": boolean(),
        "batch_size": integer(minimum=1),
        "tau": real(0.0, 1.0, low_open=True),
        "gamma": real(0.0, 1.0),
        "train_freq": train_frequency(),
        "gradient_steps": integer(minimum=-1),
        "exploration_std": real(low=0.0),
        "max_grad_norm": optional(real(low=0.0, low_open=True)),
        "others_actions": choice(OTHERS_ACTIONS),
        "actor_regularization": real(low=0.0),
        "stats_window_size": integer(minimum=1),
    }
    policy: MADDPGPolicy
    replay_buffer: MultiAgentReplayBuffer
    # The float fields of a sampled batch that must be free of NaN and inf.
    _BATCH_FIELDS: ClassVar[tuple[str, ...]] = ("observations", "actions", "next_observations", "rewards")

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        critic_learning_rate: float | Schedule | None = None,
        buffer_size: int = 1_000_000,
        learning_starts: int | None = None,
        random_warmup: bool = True,
        batch_size: int = 1024,
        tau: float = 0.01,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] | list[int | str] = (1, "episode"),
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        exploration_std: float = 0.1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float | None = 0.5,
        others_actions: str = "buffer",
        actor_regularization: float = 1e-3,
        intrinsic_reward: IntrinsicRewardHook | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        # Before anything is built: a bad value fails here with its name, not deep inside the first update.
        check_arguments(self.argument_checks, locals())
        if replay_buffer_class is not None and not issubclass(replay_buffer_class, MultiAgentReplayBuffer):
            raise ValueError(
                f"replay_buffer_class must subclass MultiAgentReplayBuffer (per-agent rewards), got {replay_buffer_class}"
            )
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            batch_size * 25 if learning_starts is None else learning_starts,
            batch_size,
            tau,
            gamma,
            # SB3 takes a (frequency, unit) pair only as a tuple.
            tuple(train_freq) if isinstance(train_freq, list) else train_freq,  # type: ignore[arg-type]
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class or MultiAgentReplayBuffer,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            # The joint layout is checked below with a ValueError that names it, instead of SB3's assert.
            supported_action_spaces=None,
            support_multi_env=True,
        )
        if getattr(self, "observation_space", None) is not None:
            joint_spec(self.observation_space, self.action_space)
        self.critic_learning_rate = critic_learning_rate
        self.random_warmup = random_warmup
        self.exploration_std = exploration_std
        self.max_grad_norm = max_grad_norm
        self.others_actions = others_actions
        self.actor_regularization = actor_regularization
        self.intrinsic_reward: IntrinsicRewardHook | None = intrinsic_reward
        # Saved with the model (a plain string in its JSON), so that load() can name the class that saved it.
        self.algorithm_name = type(self).__name__

        if _init_setup_model:
            self._setup_model()

    # --- setup ---------------------------------------------------------------------------------------

    def _setup_model(self) -> None:
        check_arguments(self.argument_checks, vars(self))
        # Checked here rather than in __init__ because SB3's load() builds the model without an env first.
        self.spec: JointSpec = joint_spec(self.observation_space, self.action_space)
        super()._setup_model()
        self.critic_lr_schedule: Schedule = (
            self.lr_schedule if self.critic_learning_rate is None else FloatSchedule(self.critic_learning_rate)
        )
        update_learning_rate(self.policy.critic.optimizer, self.critic_lr_schedule(1.0))
        self._check_action_noise_shape()
        if self.action_noise is None and not self.spec.discrete and self.exploration_std > 0:
            shape = self.action_space.shape
            assert shape is not None
            self.action_noise = NormalActionNoise(np.zeros(shape), self.exploration_std * np.ones(shape))
        self._match_action_noise_to_n_envs()
        if self.intrinsic_reward is not None:
            self.intrinsic_reward.attach(self)

    def _match_action_noise_to_n_envs(self) -> None:
        """
        Give the exploration noise one process per env of the current env.

        The noise is pickled with the env count it was trained with; SB3 only wraps a single noise for
        several envs, so resuming with fewer (or other) envs would reshape it wrongly. The per-env
        processes are rebuilt from the base noise (their running state, e.g. an Ornstein-Uhlenbeck
        value, restarts, as at the start of an episode).
        """
        noise = self.action_noise
        if noise is None:
            return
        base = noise.base_noise if isinstance(noise, VectorizedActionNoise) else noise
        if self.n_envs == 1:
            self.action_noise = base
        elif not isinstance(noise, VectorizedActionNoise) or noise.n_envs != self.n_envs:
            self.action_noise = VectorizedActionNoise(base, self.n_envs)

    def _check_action_noise_shape(self) -> None:
        """Fail at construction, not at the first noisy step, when the noise does not match the joint action."""
        if self.action_noise is None:
            return
        if self.spec.discrete:
            raise ValueError("action_noise only applies to Box actions; MultiDiscrete actors explore by sampling")
        base = self.action_noise.base_noise if isinstance(self.action_noise, VectorizedActionNoise) else self.action_noise
        mean = getattr(base, "_mu", None)
        if mean is not None and np.shape(mean) != self.action_space.shape:
            raise ValueError(
                f"action_noise has shape {np.shape(mean)}, expected the joint action shape {self.action_space.shape} "
                "(one noise value per agent and action dimension)"
            )

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        # Without the random warm-up the actors (and their noise) act from the first step; learning still
        # waits for learning_starts, which SB3 checks in learn().
        learning_starts = learning_starts if self.random_warmup else 0
        buffer = self.replay_buffer
        if not isinstance(buffer, MultiAgentReplayBuffer) or buffer.behaviour_actions is None:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        # OffPolicyAlgorithm._sample_action for a Box action space, keeping the action before its noise for
        # the buffer (NaN during the uniform warm-up, whose actions do not depend on the state).
        if self.num_timesteps < learning_starts:
            scaled_action = self.policy.scale_action(np.array([self.action_space.sample() for _ in range(n_envs)]))
            behaviour = np.full_like(scaled_action, np.nan)
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            unscaled_action, _ = self.predict(self._last_obs, deterministic=False)
            scaled_action = self.policy.scale_action(unscaled_action)
            behaviour = scaled_action.copy()
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        buffer.stage_behaviour_actions(behaviour)
        return self.policy.unscale_action(scaled_action), scaled_action

    def set_intrinsic_reward(self, hook: IntrinsicRewardHook | None) -> None:
        """
        Attach (or with ``None`` remove) the hook that adds per-agent bonuses to sampled rewards.

        :param hook: the intrinsic-reward hook
        """
        if self.intrinsic_reward is not None and self.intrinsic_reward is not hook:
            self.intrinsic_reward.detach(self)
        self.intrinsic_reward = hook
        if hook is not None:
            hook.attach(self)

    # --- training ------------------------------------------------------------------------------------

    def compute_target_q(self, replay_data: MultiAgentReplayBufferSamples, rewards: th.Tensor) -> th.Tensor:
        """
        Critic targets ``y_i = r_i + gamma * (1 - done) * Q'_i(o', mu'(o'))`` for every critic.

        :param replay_data: the sampled batch
        :param rewards: ``(batch, n_critics)`` rewards of the critics (:meth:`MADDPGPolicy.critic_rewards`)
        :return: ``(batch, n_critics)``: one per agent, or one for a team critic
        """
        with th.no_grad():
            next_actions, _ = self.policy.policy_actions(replay_data.next_observations, target=True)
            next_q = self.policy.critic_target(replay_data.next_observations, next_actions)
            return rewards + (1.0 - replay_data.dones) * self.gamma * next_q

    def _actor_loss(self, replay_data: MultiAgentReplayBufferSamples, batch_actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        obs = replay_data.observations
        n = self.spec.n_agents
        own, pre = self.policy.policy_actions(obs)
        if self.others_actions == "current":
            others = own.detach()
        else:
            others = batch_actions
        # Joint action of critic i: mu_i(o_i) in slot i, the others' actions elsewhere.
        eye = th.eye(n, device=obs.device).view(n, 1, n, 1)
        per_critic = eye * own.unsqueeze(0) + (1.0 - eye) * others.unsqueeze(0)
        q = self.policy.critic.forward_per_critic(obs, per_critic)  # (batch, n_agents)
        per_agent = -q.mean(dim=0) + self.actor_regularization * pre.pow(2).mean(dim=(0, 2))
        return per_agent.sum(), per_agent.detach()

    def _clip(self, module: th.nn.Module, shared: bool) -> None:
        if self.max_grad_norm is None:
            return
        if shared:
            th.nn.utils.clip_grad_norm_(module.parameters(), self.max_grad_norm)
        else:
            clip_grad_norm_per_member_(module.parameters(), self.max_grad_norm, self.spec.n_agents)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        progress = self._current_progress_remaining
        actor_lr, critic_lr = self.lr_schedule(progress), self.critic_lr_schedule(progress)
        update_learning_rate(self.policy.actor.optimizer, actor_lr)
        update_learning_rate(self.policy.critic.optimizer, critic_lr)
        self.logger.record("train/learning_rate", actor_lr)
        self.logger.record("train/critic_learning_rate", critic_lr)

        critic_losses, actor_losses, q_means, bonus_means = [], [], [], []
        batch_finite: list[th.Tensor] = []
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            batch_finite.append(self._finite_flags(replay_data))
            bonus = None if self.intrinsic_reward is None else self.intrinsic_reward.reward_bonus(replay_data, self)
            if bonus is not None:
                if bonus.shape != replay_data.rewards.shape:
                    raise ValueError(
                        f"the intrinsic reward hook returned a bonus of shape {tuple(bonus.shape)}, "
                        f"expected {tuple(replay_data.rewards.shape)}"
                    )
                bonus = bonus.detach()
                bonus_means.append(bonus.mean(dim=0))

            batch_actions = self.policy.critic_actions(replay_data.actions)
            target_q = self.compute_target_q(replay_data, self.policy.critic_rewards(replay_data.rewards, bonus))
            current_q = self.policy.critic(replay_data.observations, batch_actions)
            # Summing the per-agent losses gives every critic exactly its own MSE gradient.
            per_agent_critic_loss = F.mse_loss(current_q, target_q, reduction="none").mean(dim=0)
            self.policy.critic.optimizer.zero_grad()
            per_agent_critic_loss.sum().backward()
            self._clip(self.policy.critic, self.policy.share_critic_parameters or self.policy.critic.team)
            self.policy.critic.optimizer.step()

            actor_loss, per_agent_actor_loss = self._actor_loss(replay_data, batch_actions)
            self.policy.actor.optimizer.zero_grad()
            actor_loss.backward()
            self._clip(self.policy.actor, self.policy.share_actor_parameters)
            self.policy.actor.optimizer.step()

            polyak_update(self.policy.critic.parameters(), self.policy.critic_target.parameters(), self.tau)
            polyak_update(self.policy.actor.parameters(), self.policy.actor_target.parameters(), self.tau)

            critic_losses.append(per_agent_critic_loss.detach())
            actor_losses.append(per_agent_actor_loss)
            q_means.append(current_q.detach().mean(dim=0))

        if batch_finite:
            # Checked once per call, with one host transfer, rather than with a sync per tensor per step.
            finite = th.stack(batch_finite).all(dim=0).tolist()
            bad = [name for name, ok in zip(self._BATCH_FIELDS, finite, strict=True) if not ok]
            if bad:
                raise ValueError(
                    f"the batches sampled in this train() call contain NaN or inf in {bad}; check the "
                    "environment's observations and rewards (the update that used them has been applied)"
                )
        self._record_train_logs(critic_losses, actor_losses, q_means, bonus_means)

    def _record_train_logs(
        self,
        critic_losses: list[th.Tensor],
        actor_losses: list[th.Tensor],
        q_means: list[th.Tensor],
        bonus_means: list[th.Tensor],
    ) -> None:
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if not critic_losses:
            return
        # One host transfer per train() call rather than one per gradient step.
        stats = {
            "critic_loss": th.stack(critic_losses).mean(dim=0).cpu().numpy(),
            "actor_loss": th.stack(actor_losses).mean(dim=0).cpu().numpy(),
            "q_mean": th.stack(q_means).mean(dim=0).cpu().numpy(),
        }
        if bonus_means:
            stats["intrinsic_bonus"] = th.stack(bonus_means).mean(dim=0).cpu().numpy()
        for name in ("critic_loss", "actor_loss"):
            if not np.all(np.isfinite(stats[name])):
                raise ValueError(
                    f"the {name.replace('_', ' ')} is not finite after update {self._n_updates} "
                    f"(per agent: {stats[name].tolist()}); lower the learning rates, set max_grad_norm, or check "
                    "the rewards and observations of the environment"
                )
        for name, per_agent in stats.items():
            self.logger.record(f"train/{name}", float(per_agent.mean()))
            for i, value in enumerate(per_agent):
                self.logger.record(f"train/{name}_agent_{i}", float(value))

    @classmethod
    def _finite_flags(cls, replay_data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """Whether each field of the batch is free of NaN and inf, as a device tensor (no host sync)."""
        flags = [th.isfinite(getattr(replay_data, name)).all() for name in cls._BATCH_FIELDS]
        return th.stack(flags)

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # --- saving and loading --------------------------------------------------------------------------

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "intrinsic_reward", "critic_lr_schedule"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.actor.optimizer", "policy.critic.optimizer"], []

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """
        Save the model to a ``.zip`` file, atomically: the file is written beside ``path`` and renamed over
        it once complete, so an interrupt (Ctrl-C, SIGKILL, a full disk) leaves the previous file intact.
        This holds for every caller, SB3's and rl_zoo3's checkpoint callbacks included.

        :param path: the file (``.zip`` is added when it has no suffix, as SB3 does) or a file-like object
        :param exclude: names of attributes not to save, in addition to the default ones
        :param include: names of attributes to save even if they are excluded by default
        """
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude=exclude, include=include)
            return
        with atomic_path(path, "zip") as partial:
            super().save(partial, exclude=exclude, include=include)

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Save the replay buffer as a pickle file, atomically (see :meth:`save`).

        :param path: the file (``.pkl`` is added when it has no suffix, as SB3 does) or a file-like object
        """
        if isinstance(path, io.BufferedIOBase):
            super().save_replay_buffer(path)
            return
        with atomic_path(path, "pkl") as partial:
            super().save_replay_buffer(partial)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer saved by :meth:`save_replay_buffer`, checking that it fits this model.

        :param path: the pickle file (or a file-like object)
        :param truncate_last_traj: only used by SB3's HER buffer (not a multi-agent buffer); kept for the signature
        :raises ValueError: when the file is damaged, or the buffer was saved with another number of envs or
            another joint layout
        """
        buffer = pickle.load(path) if isinstance(path, io.BufferedIOBase) else load_pickle(path)
        if not isinstance(buffer, MultiAgentReplayBuffer):
            raise ValueError(f"{path} holds a {type(buffer).__name__}, not a MultiAgentReplayBuffer")
        if buffer.n_envs != self.n_envs:
            raise ValueError(
                f"the replay buffer in {path} was saved with n_envs={buffer.n_envs} but this model runs "
                f"{self.n_envs} envs; its transitions are laid out per env, so load it with n_envs={buffer.n_envs}"
            )
        if buffer.observation_space.shape != self.observation_space.shape or buffer.action_space != self.action_space:
            raise ValueError(
                f"the replay buffer in {path} holds observations {buffer.observation_space.shape} and actions "
                f"{buffer.action_space}, this model {self.observation_space.shape} and {self.action_space}"
            )
        # What SB3's load_replay_buffer does after unpickling, for a buffer that is not HER.
        buffer.device = self.device
        self.replay_buffer = buffer

    @classmethod
    def load(
        cls: type[SelfMADDPG],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfMADDPG:
        """
        Load a model saved by :meth:`save` (SB3's ``load``, with clear errors first).

        Before anything is unpickled, the archive is verified (a damaged file is named with what is wrong),
        the class that saved it is compared with ``cls`` and, when ``env`` is given, the agent count and
        action shape with the env's. The saved objects are then unpickled once, by SB3.

        :param path: the ``.zip`` file (or a file-like object, which is not checked ahead)
        :param env: the env to continue training on (``None`` to predict only)
        :param device: the torch device
        :param custom_objects: saved attributes to replace instead of unpickling them
        :param print_system_info: print the saved and the current system info
        :param force_reset: reset the env before training continues
        :param kwargs: attributes to change on the loaded model (checked like constructor arguments)
        """
        if not isinstance(path, io.BufferedIOBase):
            file = readable_path(path, "zip")
            if file.exists():
                cls._check_saved_model(file, check_model_archive(file), env)
        return super().load(
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )

    @classmethod
    def _check_saved_model(cls, path: pathlib.Path, data: dict[str, Any], env: GymEnv | None) -> None:
        """Fail with both classes, or both teams, named; ``data`` is the archive's JSON (nothing unpickled)."""
        saved_class = data.get("algorithm_name")
        if isinstance(saved_class, str) and saved_class != cls.__name__:
            raise ValueError(
                f"{path} was saved by {saved_class}, so {cls.__name__}.load cannot read it (the two save "
                f"different networks); load it with {saved_class}.load"
            )
        if env is None or isinstance(env, str):
            return
        saved_obs, saved_act = (_saved_shape(data.get(key)) for key in ("observation_space", "action_space"))
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        if saved_obs is not None and obs_shape is not None and saved_obs != tuple(obs_shape):
            saved_n = saved_obs[0] if len(saved_obs) == 2 else "?"
            env_n = obs_shape[0] if len(obs_shape) == 2 else "?"
            raise ValueError(
                f"the model in {path} was trained with {saved_n} agents (observation shape {saved_obs}) "
                f"but the env has {env_n} agents (observation shape {tuple(obs_shape)})"
            )
        if saved_act is not None and act_shape is not None and saved_act != tuple(act_shape):
            raise ValueError(
                f"the model in {path} was trained with actions of shape {saved_act}, the env has {tuple(act_shape)}"
            )


def _saved_shape(entry: Any) -> tuple[int, ...] | None:
    """The shape of a space as SB3 describes it beside its pickle in a model's ``data`` (``"_shape": [3, 2]``)."""
    shape = entry.get("_shape") if isinstance(entry, dict) else None
    if not isinstance(shape, list) or not all(isinstance(d, int) for d in shape):
        return None
    return tuple(shape)
