"""The release's env behind our joint interface (``benchmarks.pmic_release_env``), checked without the release."""

from __future__ import annotations

import pickle
import sys
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import benchmarks.pmic_release_env as release_env_module
from benchmarks.pmic_release_env import ReleaseJointEnv
from benchmarks.pmic_release_swap import ReleaseInterfaceEnv


def test_joint_actions_reach_the_release_interface_as_the_release_sends_them(monkeypatch: pytest.MonkeyPatch) -> None:
    # ReleaseInterfaceEnv steps our PredatorPrey3 behind the release env's interface, reducing each row
    # [u0, u1, u2, u3, u4] to the force (u1 - u2, u3 - u4) as the release's env does: a row built in any other
    # layout moves the predators elsewhere than our joint env moves them.
    monkeypatch.setattr(ReleaseInterfaceEnv, "seed", 5)
    monkeypatch.setattr(ReleaseInterfaceEnv, "max_steps", 0)
    env = ReleaseJointEnv("unused", release_env=ReleaseInterfaceEnv())
    reference = gym.make("sb3_scic/PredatorPrey3-v0")
    assert env.observation_space == reference.observation_space
    assert env.action_space == reference.action_space
    obs, _ = env.reset()
    expected, _ = reference.reset(seed=5)
    assert obs.dtype == np.float32 and obs.shape == (3, 16)
    np.testing.assert_array_equal(obs, expected)
    rng = np.random.default_rng(0)
    for step in range(1, 26):
        action = rng.uniform(-1.2, 1.2, (3, 2)).astype(np.float32)  # out-of-range values are clipped by both
        obs, reward, terminated, truncated, info = env.step(action)
        expected, expected_reward, _, expected_truncated, expected_info = reference.step(action)
        np.testing.assert_allclose(obs, expected, atol=1e-6)
        assert reward == pytest.approx(expected_reward)
        np.testing.assert_array_equal(info["agent_rewards"], expected_info["agent_rewards"])
        assert not terminated and truncated == (step == 25) == expected_truncated
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros((3, 5), dtype=np.float32))


class _DrawingEnv:
    """A stand-in for the release's env: its reset draws from NumPy's global generator, as the release's does."""

    n = 3
    observation_space = [SimpleNamespace(shape=(4,))] * 3

    def __init__(self) -> None:
        def entity() -> Any:
            return SimpleNamespace(state=SimpleNamespace(p_pos=np.random.uniform(-1, 1, 2), p_vel=np.zeros(2), c=np.zeros(2)))

        self.world = SimpleNamespace(agents=[entity() for _ in range(4)], landmarks=[entity() for _ in range(2)])
        self.time = 0

    def reset(self) -> list[np.ndarray]:
        return [np.random.uniform(-1, 1, 4) for _ in range(self.n)]


def test_reset_seed_seeds_numpys_global_generator() -> None:
    env = ReleaseJointEnv("unused", release_env=_DrawingEnv())
    first, _ = env.reset(seed=3)
    np.random.uniform(size=10)
    again, _ = env.reset(seed=3)
    np.random.seed(3)
    expected = np.stack([np.random.uniform(-1, 1, 4) for _ in range(3)]).astype(np.float32)
    np.testing.assert_array_equal(first, expected)
    np.testing.assert_array_equal(again, expected)


def test_pickle_keeps_every_entity_state_and_the_step_count(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(release_env_module, "make_release_env", lambda release, random_state: _DrawingEnv())
    env = ReleaseJointEnv("some/release", max_cycles=25)
    for entity in env._entities():
        entity.state.p_vel = np.random.uniform(-1, 1, 2)
        entity.state.c = np.random.uniform(-1, 1, 2)
    env.steps, env.release_env.time = 7, 7
    restored = pickle.loads(pickle.dumps(env))
    assert (restored.release, restored.max_cycles, restored.steps, restored.release_env.time) == ("some/release", 25, 7, 7)
    assert restored.release_env is not env.release_env
    for ours, theirs in zip(env._entities(), restored._entities(), strict=True):
        for name in ("p_pos", "p_vel", "c"):
            np.testing.assert_array_equal(getattr(theirs.state, name), getattr(ours.state, name))


def test_a_folder_without_the_release_is_an_error(tmp_path: Any) -> None:
    with pytest.raises(FileNotFoundError, match=r"simple_tag_coop_partial_obs_3_agents\.py"):
        ReleaseJointEnv(tmp_path)


FAKE_ENVIRONMENT = '''
class MultiAgentEnv:
    def __init__(self, world, reset_callback, reward_callback, observation_callback):
        self.world, self.reset_callback, self.observation_callback = world, reset_callback, observation_callback
        self.n, self.time = 3, 0
        self.observation_space = [type("Space", (), {"shape": (2,)})] * 3

    def reset(self):
        self.reset_callback(self.world)
        return [self.observation_callback(agent, self.world) for agent in self.world.agents[:3]]
'''
FAKE_SCENARIO = '''
import types

import numpy as np


class Scenario:
    def make_world(self):
        def entity():
            return types.SimpleNamespace(state=types.SimpleNamespace(p_pos=None, p_vel=None, c=None))

        world = types.SimpleNamespace(agents=[entity() for _ in range(4)], landmarks=[entity() for _ in range(2)])
        self.reset_world(world)
        return world

    def reset_world(self, world):
        for agent in world.agents:
            agent.state.p_pos = np.random.uniform(-1, 1, 2)

    def reward(self, agent, world):
        return 0.0

    def observation(self, agent, world):
        return agent.state.p_pos
'''


@pytest.fixture
def fake_release(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> Any:
    """A release folder whose scenario draws its resets from ``np.random``, as the release's does."""
    scenarios = tmp_path / "multiagent" / "scenarios"
    scenarios.mkdir(parents=True)
    (tmp_path / "multiagent" / "__init__.py").write_text("")
    (tmp_path / "multiagent" / "environment.py").write_text(FAKE_ENVIRONMENT)
    (scenarios / "simple_tag_coop_partial_obs_3_agents.py").write_text(FAKE_SCENARIO)
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in ("multiagent", "multiagent.environment", release_env_module.SCENARIO_MODULE):
        monkeypatch.delitem(sys.modules, name, raising=False)
    yield tmp_path
    for name in ("multiagent", "multiagent.environment", release_env_module.SCENARIO_MODULE):
        sys.modules.pop(name, None)


def test_own_generator_leaves_numpys_global_one_alone(fake_release: Any) -> None:
    own = ReleaseJointEnv(fake_release, generator="own")
    np.random.seed(11)
    before = np.random.get_state()[1].copy()
    first, _ = own.reset(seed=3)
    second, _ = own.reset()
    again, _ = own.reset(seed=3)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, second)
    shared = ReleaseJointEnv(fake_release)  # the release's: the global generator
    shared_first, _ = shared.reset(seed=3)
    np.testing.assert_array_equal(shared_first, first)  # the same draws from a generator seeded alike
    assert not np.array_equal(np.random.get_state()[1], before)


def test_pickle_keeps_the_own_generator_where_it_was(fake_release: Any) -> None:
    env = ReleaseJointEnv(fake_release, generator="own")
    env.reset(seed=5)
    restored = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(restored.reset()[0], env.reset()[0])


def test_an_unknown_generator_is_an_error() -> None:
    with pytest.raises(ValueError, match="generator must be one of"):
        ReleaseJointEnv("unused", generator="shared", release_env=_DrawingEnv())
