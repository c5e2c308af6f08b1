"""Where training time goes: the environment's share and ``train()``'s, for the throughput benchmarks."""

from __future__ import annotations

import cProfile
import time
from typing import Any

import numpy as np
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


class TimedVecEnv(VecEnvWrapper):
    """Accumulates the wall time spent in the wrapped VecEnv's step."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.step_time = 0.0

    def reset(self) -> Any:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._t0 = time.perf_counter()
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        out = self.venv.step_wait()
        self.step_time += time.perf_counter() - self._t0
        return out


def timed_learn(
    model: OffPolicyAlgorithm, env: TimedVecEnv, steps: int, profile: cProfile.Profile | None = None
) -> tuple[float, float, int]:
    """
    Continue training ``model`` for ``steps`` (SB3) timesteps, timing the whole and its ``train()`` calls.

    :param model: the model, already past its warm-up
    :param env: its env, whose ``step_time`` is reset here and accumulates the env's share
    :param steps: SB3 timesteps to train for
    :param profile: a profiler enabled around the timed training only
    :return: wall seconds, seconds inside ``train()``, gradient steps done
    """
    train_time = 0.0
    original_train = model.train

    def timed_train(gradient_steps: int, batch_size: int = 100) -> None:
        nonlocal train_time
        t0 = time.perf_counter()
        original_train(gradient_steps, batch_size)
        train_time += time.perf_counter() - t0

    model.train = timed_train  # type: ignore[method-assign]
    env.step_time = 0.0
    updates_before = model._n_updates
    t0 = time.perf_counter()
    if profile is not None:
        profile.enable()
    model.learn(steps, reset_num_timesteps=False)
    if profile is not None:
        profile.disable()
    return time.perf_counter() - t0, train_time, model._n_updates - updates_before
