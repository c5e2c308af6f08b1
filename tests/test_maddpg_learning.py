"""MADDPG solves small cooperative games whose optimum needs both agents."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from cooperative_games import MatchingGame, SumToTargetGame

from sb3_scic.maddpg import MADDPG


def greedy_return(model: MADDPG, env: gym.Env, episodes: int = 200) -> float:
    returns = []
    for seed in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed)
        action, _ = model.predict(obs, deterministic=True)
        returns.append(env.step(action)[1])
    return float(np.mean(returns))


def test_learns_continuous_coordination() -> None:
    # Optimum 0 at a0 = a1 = t / 2; acting at random scores about -0.5 and any lone agent's best
    # response to a fixed partner stays far from 0 when the partner is off.
    model = MADDPG("MlpPolicy", SumToTargetGame(), learning_rate=3e-3, learning_starts=256, batch_size=128,
                   train_freq=1, seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    model.learn(3000)
    assert greedy_return(model, SumToTargetGame()) > -0.01


def test_learns_discrete_coordination() -> None:
    # Reward 1 only when both agents play their part; random play scores 1/25.
    model = MADDPG("MlpPolicy", MatchingGame(), learning_rate=1e-2, learning_starts=256, batch_size=128,
                   train_freq=1, seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    model.learn(3000)
    assert greedy_return(model, MatchingGame()) > 0.95
