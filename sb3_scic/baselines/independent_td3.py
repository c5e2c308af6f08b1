"""Independent learners: one TD3 policy shared by every agent, no centralized critic."""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, VectorizedActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.td3.policies import TD3Policy

from sb3_scic.baselines.independent_env import EnvSource, make_independent_vec_env
from sb3_scic.common.validation import integer, optional, real

SelfIndependentTD3 = TypeVar("SelfIndependentTD3", bound="IndependentTD3")

# Episode length of every task (their max_cycles), the unit of MADDPG's schedule.
EPISODE_LENGTH = 25


class IndependentTD3(TD3):
    """
    Independent learners on the SuperSuit vector env (:func:`~sb3_scic.baselines.make_independent_vec_env`):
    every learning agent is one sub-env and one TD3 actor-critic, shared by all agents and told apart by the
    one-hot agent indicator in the observation, learns from each agent's own observation, action and reward.
    There is no centralized critic, so each agent's critic sees the others only through the environment.

    TD3: Addressing Function Approximation Error in Actor-Critic Methods, Fujimoto et al. 2018
    (https://arxiv.org/abs/1802.09477); this class is SB3's ``TD3`` with defaults translated from this
    project's MADDPG so that both run on the same schedule. SB3 counts a step per sub-env, so one joint step of
    the game is ``n_agents`` steps here; the defaults convert:

    - gamma 0.95, learning rate 1e-3, batch 1024, tau 0.01, two hidden layers of 64 units, Gaussian exploration
      noise of std 0.1 in the [-1, 1] action scale: MADDPG's settings (``zoo_configs/maddpg.yml``).
    - ``buffer_size``: 1e6 joint steps, i.e. ``1e6 * n_agents`` agent transitions (each agent keeps as many of
      its transitions as under MADDPG); ``learning_starts``: ``batch_size * 25`` joint steps, MADDPG's warm-up.
    - ``train_freq=25`` vector-env steps = one 25-step episode of every copy, and ``gradient_steps=n_agents``:
      one gradient step per agent per episode, so the shared network is trained on as many sampled agent
      transitions per env step as MADDPG's per-agent networks together (the paper's Algorithm 1 schedule).

    TD3's own choices stay (twin critics, target policy smoothing, actor updates every second step); pass
    ``policy_delay=1, target_policy_noise=0.0, n_critics=1`` for independent DDPG. MADDPG's gradient-norm
    clipping and actor pre-activation penalty have no counterpart in SB3's TD3 and are not applied.

    :param policy: the policy model (``"MlpPolicy"`` or a ``TD3Policy`` subclass)
    :param env: a vector env from :func:`make_independent_vec_env` (or an env id, which is built with
        ``n_envs=1`` and this model's seed); ``None`` only when loading
    :param learning_rate: learning rate of actor and critic (float or schedule)
    :param buffer_size: replay buffer size in agent transitions; ``None``: ``1_000_000 * n_agents``
    :param learning_starts: agent transitions to collect before learning; ``None``: ``batch_size * 25 * n_agents``
    :param batch_size: minibatch size of each gradient step (agent transitions)
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1)
    :param gamma: the discount factor
    :param train_freq: update the model every ``train_freq`` vector-env steps (each is one joint step of every
        copy of the game)
    :param gradient_steps: gradient steps after each rollout; ``None``: ``n_agents`` (one per agent)
    :param action_noise: exploration noise; ``None`` builds Gaussian noise of std ``exploration_std``
    :param exploration_std: std of the default Gaussian exploration noise (in the [-1, 1] action scale)
    :param n_agents: number of learning agents per game; ``None`` reads the env's ``n_agents``
    :param policy_kwargs: keyword arguments of the policy; default ``dict(net_arch=[64, 64])``
    :param kwargs: every other keyword argument of SB3's ``TD3`` (``policy_delay``, ``seed``, ``verbose``, ...)
    """

    def __init__(
        self,
        policy: str | type[TD3Policy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int | None = None,
        learning_starts: int | None = None,
        batch_size: int = 1024,
        tau: float = 0.01,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = EPISODE_LENGTH,
        gradient_steps: int | None = None,
        action_noise: ActionNoise | None = None,
        exploration_std: float = 0.1,
        n_agents: int | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if isinstance(env, str):
            env = make_independent_vec_env(env, n_envs=1, seed=kwargs.get("seed"))
        real(low=0.0)("exploration_std", exploration_std)
        integer(minimum=1)("batch_size", batch_size)
        if n_agents is None and env is not None:
            n_agents = getattr(env, "n_agents", None)
            if n_agents is None:
                raise ValueError("n_agents must be given for an env that has no n_agents attribute")
        optional(integer(minimum=1))("n_agents", n_agents)
        optional(integer(minimum=1))("buffer_size", buffer_size)
        optional(integer(minimum=0))("learning_starts", learning_starts)
        optional(integer(minimum=-1))("gradient_steps", gradient_steps)
        n = int(n_agents or 1)
        self.n_agents = n
        self.exploration_std = exploration_std
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]  # None only while loading, as SB3's load does
            learning_rate=learning_rate,
            buffer_size=1_000_000 * n if buffer_size is None else int(buffer_size),
            learning_starts=batch_size * EPISODE_LENGTH * n if learning_starts is None else int(learning_starts),
            batch_size=int(batch_size),
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=n if gradient_steps is None else int(gradient_steps),
            action_noise=action_noise,
            policy_kwargs={"net_arch": [64, 64]} if policy_kwargs is None else policy_kwargs,
            _init_setup_model=False,
            **kwargs,
        )
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.action_noise is None and self.exploration_std > 0:
            shape = self.action_space.shape
            assert shape is not None
            noise = NormalActionNoise(np.zeros(shape), self.exploration_std * np.ones(shape))
            # With several sub-envs SB3 resets the noise of those that end by index, which needs the vectorized form.
            self.action_noise = VectorizedActionNoise(noise, self.n_envs) if self.n_envs > 1 else noise

    @property
    def joint_timesteps(self) -> int:
        """Joint steps of the game taken so far, summed over copies: ``num_timesteps / n_agents``."""
        return self.num_timesteps // self.n_agents

    def learn_joint(
        self: SelfIndependentTD3,
        total_joint_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "IndependentTD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfIndependentTD3:
        """
        ``learn`` with the budget counted as MADDPG counts it, in joint steps of the game.

        :param total_joint_timesteps: joint steps to train for (``n_agents`` SB3 timesteps each)
        :param callback: callback(s) called at every step, as for ``learn``
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: name of the TensorBoard run
        :param reset_num_timesteps: whether to reset the step counter
        :param progress_bar: show a progress bar
        :return: the trained model
        """
        integer(minimum=0)("total_joint_timesteps", total_joint_timesteps)
        return self.learn(
            int(total_joint_timesteps) * self.n_agents,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def train_independent(
    env_id: EnvSource,
    total_joint_timesteps: int,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    callback: MaybeCallback = None,
    **hyperparams: Any,
) -> IndependentTD3:
    """
    Train independent learners on a task on MADDPG's schedule and return the model.

    :param env_id: a task id such as ``"sb3_scic/Navigation3-v0"``, or a ``ParallelEnv`` holding only learners
    :param total_joint_timesteps: training budget in joint steps of the game, as for MADDPG
    :param n_envs: copies of the game stepped together
    :param seed: seed of the model and of the env's first reset
    :param env_kwargs: the task's keywords (``reward=``, ``integration=``, ...)
    :param callback: SB3 callback(s) for ``learn``
    :param hyperparams: keyword arguments of :class:`IndependentTD3`
    :return: the trained model; ``model.save(path)`` and ``IndependentTD3.load(path)`` round-trip it
    """
    env: VecEnv = make_independent_vec_env(env_id, n_envs=n_envs, seed=seed, **(env_kwargs or {}))
    model = IndependentTD3("MlpPolicy", env, seed=seed, **hyperparams)
    return model.learn_joint(total_joint_timesteps, callback=callback)
