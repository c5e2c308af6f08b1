"""Tiny joint-layout games with known optima, used to check that MADDPG learns what it must."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class SumToTargetGame(gym.Env):
    """
    Two agents see a target t in [-0.5, 0.5] and each picks a scalar action.

    Reward (shared): ``-(a0 + a1 - t)^2 - 0.5 * (a0 - a1)^2``, so the unique optimum is
    ``a0 = a1 = t / 2``: neither agent can reach it alone. One step per episode.
    """

    def __init__(self, horizon: int = 1) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (2, 2), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2, 1), np.float32)
        self.horizon = horizon
        self.n_agents = 2
        self._target = 0.0
        self._t = 0

    def _obs(self) -> np.ndarray:
        return np.array([[self._target, 1.0], [self._target, -1.0]], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._target = float(self.np_random.uniform(-0.5, 0.5))
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a0, a1 = float(action[0, 0]), float(action[1, 0])
        reward = -((a0 + a1 - self._target) ** 2) - 0.5 * (a0 - a1) ** 2
        self._t += 1
        info = {"agent_rewards": np.array([reward, reward], dtype=np.float32)}
        self._target = float(self.np_random.uniform(-0.5, 0.5))
        return self._obs(), reward, self._t >= self.horizon, False, info


class MatchingGame(gym.Env):
    """
    Two agents with 5 discrete actions see a context c in {0..4} (one-hot).

    Reward (shared) is 1 only when agent 0 plays c and agent 1 plays (c + 1) % 5, else 0: the team is
    rewarded only if both act correctly. ``horizon`` steps per episode, a new context at every step.
    """

    n_choices = 5

    def __init__(self, horizon: int = 1) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (2, self.n_choices), np.float32)
        self.action_space = spaces.MultiDiscrete([self.n_choices, self.n_choices])
        self.horizon = horizon
        self.n_agents = 2
        self._context = 0
        self._t = 0

    def _obs(self) -> np.ndarray:
        obs = np.zeros((2, self.n_choices), dtype=np.float32)
        obs[:, self._context] = 1.0
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._context = int(self.np_random.integers(self.n_choices))
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        success = int(action[0]) == self._context and int(action[1]) == (self._context + 1) % self.n_choices
        reward = float(success)
        info = {"agent_rewards": np.array([reward, reward], dtype=np.float32)}
        self._context = int(self.np_random.integers(self.n_choices))
        self._t += 1
        return self._obs(), reward, self._t >= self.horizon, False, info
