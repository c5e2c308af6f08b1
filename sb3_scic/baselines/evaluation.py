"""Greedy evaluation of independent learners, with the same return as the joint methods'."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_scic.baselines.independent_env import EnvSource, independent_parallel_env
from sb3_scic.common.validation import integer


def independent_greedy_returns(
    model: BaseAlgorithm, env_id: EnvSource, n_episodes: int, seed: int, **env_kwargs: Any
) -> np.ndarray:
    """
    Returns of the shared deterministic policy acting for every learning agent: the sum over an episode of
    the team-mean reward per step, the return that ``sb3_scic.common.evaluation.greedy_returns`` gives the joint
    methods on the joint env (whose scalar reward is the mean of the learners' rewards).

    Each step, every agent's observation (padded, with its agent indicator, exactly as in training) goes through
    the one policy in a single batch; episode ``k`` is reset with ``seed + k`` as for the joint methods.

    :param model: the trained shared policy (an :class:`~sb3_scic.baselines.IndependentTD3` or any SB3 model
        trained on :func:`~sb3_scic.baselines.make_independent_vec_env`)
    :param env_id: a task id, or a ``ParallelEnv`` holding only learners
    :param n_episodes: number of episodes
    :param seed: seed of the first episode
    :param env_kwargs: the task's keywords, as in training
    :return: ``(n_episodes,)`` returns
    """
    integer(minimum=1)("n_episodes", n_episodes)
    integer(minimum=0)("seed", seed)
    env = independent_parallel_env(env_id, **env_kwargs)
    agents = list(env.possible_agents)
    expected = env.observation_space(agents[0])
    if model.observation_space.shape != expected.shape:
        raise ValueError(
            f"the model's observation space {model.observation_space} does not match this env's per-agent "
            f"observation {expected}: was it trained on another task or agent count?"
        )
    returns = np.zeros(n_episodes)
    for episode in range(n_episodes):
        observations, _ = env.reset(seed=int(seed) + episode)
        done = False
        while not done:
            actions, _ = model.predict(np.stack([observations[agent] for agent in agents]), deterministic=True)
            observations, rewards, terminations, truncations, _ = env.step(dict(zip(agents, actions, strict=True)))
            returns[episode] += float(np.mean([rewards[agent] for agent in agents]))
            done = any(terminations.values()) or any(truncations.values()) or not env.agents
    return returns


class IndependentEvalCallback(BaseCallback):
    """
    Evaluate the shared greedy policy every ``eval_freq`` joint steps with :func:`independent_greedy_returns`.

    Each evaluation is appended to ``rows`` as ``{"joint_timesteps", "mean_return", "std_return"}`` and logged
    as ``eval/mean_return``.

    :param env_id: the task id (or learner ``ParallelEnv``) that is trained
    :param eval_freq: joint steps between evaluations
    :param n_episodes: episodes per evaluation
    :param seed: seed of the first evaluation episode (the same episodes every time)
    :param env_kwargs: the task's keywords, as in training
    :param verbose: print each evaluation when > 0
    """

    def __init__(
        self,
        env_id: EnvSource,
        eval_freq: int,
        n_episodes: int = 10,
        seed: int = 0,
        env_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        integer(minimum=1)("eval_freq", eval_freq)
        integer(minimum=1)("n_episodes", n_episodes)
        integer(minimum=0)("seed", seed)
        self.env_id = env_id
        self.eval_freq = int(eval_freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.env_kwargs = dict(env_kwargs or {})
        self.rows: list[dict[str, float]] = []
        self._next_eval = self.eval_freq

    def _on_step(self) -> bool:
        joint_timesteps = self.num_timesteps // int(getattr(self.model, "n_agents", 1))
        if joint_timesteps >= self._next_eval:
            while self._next_eval <= joint_timesteps:
                self._next_eval += self.eval_freq
            returns = independent_greedy_returns(self.model, self.env_id, self.n_episodes, self.seed, **self.env_kwargs)
            row = {
                "joint_timesteps": joint_timesteps,
                "mean_return": float(returns.mean()),
                "std_return": float(returns.std()),
            }
            self.rows.append(row)
            self.logger.record("eval/mean_return", row["mean_return"])
            if self.verbose > 0:
                print(f"joint step {joint_timesteps}: greedy return {row['mean_return']:.2f} +/- {row['std_return']:.2f}")
        return True
