"""The scripted team and the comparison of ``benchmarks.pmic_release_env_stats``, on inputs with known answers."""

from __future__ import annotations

import math
import pathlib

import gymnasium as gym
import numpy as np
import pytest

from benchmarks.pmic_release_env_stats import SEARCH_POINTS, chaser_actions, compare, episode_stats, greedy_actions


def test_a_predator_chases_the_prey_in_view_and_otherwise_heads_for_its_search_point() -> None:
    obs = np.zeros((3, 16), dtype=np.float32)
    obs[0, 12:14] = [0.0, -0.2]  # predator 0 sees the prey straight below it
    obs[1, 2:4] = SEARCH_POINTS[1] + np.array([0.3, 0.4])  # predator 1 is 0.5 from its point, prey out of view
    obs[2, 2:4] = SEARCH_POINTS[2]  # predator 2 stands on its point
    actions = chaser_actions(obs)
    np.testing.assert_allclose(actions[0], [0.0, -1.0], atol=1e-7)
    np.testing.assert_allclose(actions[1], [-0.6, -0.8], atol=1e-6)
    np.testing.assert_allclose(actions[2], [0.0, 0.0], atol=1e-6)
    assert actions.dtype == np.float32


def test_compare_gives_means_standard_errors_and_welch_z() -> None:
    ours = {"return": np.array([0.0, 2.0, 4.0, 6.0])}
    release = {"return": np.array([1.0, 1.0, 3.0, 3.0])}
    row = compare(ours, release)["return"]
    se_ours, se_release = math.sqrt(20 / 3) / 2, math.sqrt(4 / 3) / 2
    assert row["ours"] == {"mean": 3.0, "se": pytest.approx(se_ours), "episodes": 4}
    assert row["release"]["mean"] == 2.0 and row["release"]["se"] == pytest.approx(se_release)
    assert row["z"] == pytest.approx(1.0 / math.sqrt(se_ours**2 + se_release**2))


class _ActionSumEnv(gym.Env):
    """Three-step episodes whose reward is the sum of the joint action: the return tells which team acted."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3, 16), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (3, 2), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        self.t = 0
        return np.zeros((3, 16), np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return np.zeros((3, 16), np.float32), float(np.sum(action)), False, self.t >= 3, {}


def test_episode_stats_runs_the_team_it_is_given() -> None:
    given = episode_stats(_ActionSumEnv(), episodes=2, seed=0, act=lambda obs: np.full((3, 2), 0.5, np.float32))
    np.testing.assert_allclose(given["return"], [9.0, 9.0])
    np.testing.assert_array_equal(given["rewarded_steps"], [3, 3])
    # the scripted team, with the prey out of view, heads for its search points: another return
    scripted = episode_stats(_ActionSumEnv(), episodes=1, seed=0)
    assert abs(scripted["return"][0] - 9.0) > 1.0


def test_greedy_actions_names_the_algorithms_it_knows() -> None:
    with pytest.raises(ValueError, match="algo must be one of"):
        greedy_actions(pathlib.Path("model.zip"), "dqn")
