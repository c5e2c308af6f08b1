"""The SuperSuit vector env of independent learners is the task the joint env runs, one sub-env per learner."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.baselines import (
    IndependentTD3,
    independent_greedy_returns,
    independent_parallel_env,
    make_independent_vec_env,
)
from sb3_scic.common.evaluation import greedy_returns
from sb3_scic.wrappers import learner_parallel_env


def _chase(world: Any, n_predators: int) -> np.ndarray:
    """Each predator pushes straight at the prey, so that contacts (+10 rewards) happen."""
    prey = next(entity for entity in world.agents if entity.name == "prey_0")
    predators = [entity for entity in world.agents if entity.name.startswith("predator")][:n_predators]
    forces = np.stack([prey.state.p_pos - predator.state.p_pos for predator in predators])
    return (forces / np.maximum(np.linalg.norm(forces, axis=1, keepdims=True), 1e-8)).astype(np.float32)


def test_predator_prey3_has_one_sub_env_per_predator_and_no_prey() -> None:
    venv = make_independent_vec_env("sb3_scic/PredatorPrey3-v0", n_envs=2, seed=0)
    assert venv.num_envs == 6 and venv.n_agents == 3 and venv.n_copies == 2
    learners = independent_parallel_env("sb3_scic/PredatorPrey3-v0").possible_agents
    assert learners == ["predator_0", "predator_1", "predator_2"]
    joint = gym.make("sb3_scic/PredatorPrey3-v0").unwrapped
    # Each learner's padded observation, then its one-hot indicator over the three predators only.
    assert venv.observation_space.shape == (joint.obs_dim + 3,)
    assert venv.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    observations = venv.reset()
    np.testing.assert_array_equal(observations[:, -3:], np.tile(np.eye(3, dtype=np.float32), (2, 1)))


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("sb3_scic/PredatorPrey3-v0", {}),
        ("sb3_scic/Navigation3-v0", {}),
        ("sb3_scic/Navigation3-v0", {"reward": "mpe2", "local_ratio": 0.2}),
        ("sb3_scic/Line3-v0", {}),
    ],
    ids=["PredatorPrey3", "Navigation3", "Navigation3-mpe2-reward", "Line3"],
)
def test_rewards_and_observations_equal_the_joint_envs_on_the_same_seed_and_actions(env_id: str, kwargs: dict) -> None:
    # Two copies, compared with two joint envs seeded seed and seed + 1, across an automatic reset.
    seed, n_copies, n_episodes = 5, 2, 2
    venv = make_independent_vec_env(env_id, n_envs=n_copies, seed=seed, **kwargs)
    joints = [gym.make(env_id, **kwargs) for _ in range(n_copies)]
    n = joints[0].unwrapped.n_agents
    observations = venv.reset().reshape(n_copies, n, -1)
    joint_obs = [joint.reset(seed=seed + copy)[0] for copy, joint in enumerate(joints)]
    rng = np.random.default_rng(0)
    rewarded = 0
    for episode in range(n_episodes):
        for t in range(25):
            actions = []
            for copy, joint in enumerate(joints):
                np.testing.assert_array_equal(observations[copy, :, :-n], joint_obs[copy])
                if "PredatorPrey" in env_id:
                    actions.append(_chase(joint.unwrapped.world, n) + rng.normal(0, 0.3, (n, 2)).astype(np.float32))
                else:
                    actions.append(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
            flat_obs, rewards, dones, infos = venv.step(np.concatenate(actions))
            observations = flat_obs.reshape(n_copies, n, -1)
            for copy, joint in enumerate(joints):
                joint_obs[copy], _, terminated, truncated, info = joint.step(actions[copy])
                rows = slice(copy * n, (copy + 1) * n)
                np.testing.assert_array_equal(rewards[rows], info["agent_rewards"])
                rewarded += int(np.any(rewards[rows] != 0))
                assert dones[rows].all() == (terminated or truncated) == (t == 24), (episode, t)
                if t == 24:
                    # The vector env resets itself; the episode's last observation and the time limit are kept.
                    terminal = np.stack([inf["terminal_observation"] for inf in infos[rows]])
                    np.testing.assert_array_equal(terminal[:, :-n], joint_obs[copy])
                    assert all(inf["TimeLimit.truncated"] for inf in infos[rows]) == truncated
                    joint_obs[copy], _ = joint.reset()
    assert rewarded > 0


class _JointView:
    """The shared policy acting on joint observations, as a joint model that ``greedy_returns`` can run."""

    def __init__(self, model: IndependentTD3) -> None:
        self.model = model

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        indicator = np.eye(len(obs), dtype=np.float32)
        return self.model.predict(np.concatenate([obs, indicator], axis=1), deterministic=deterministic)[0], None


def test_greedy_returns_equal_those_of_the_joint_evaluation() -> None:
    env_id = "sb3_scic/Navigation3-v0"  # dense rewards, so an untrained policy's returns differ by episode
    model = IndependentTD3("MlpPolicy", make_independent_vec_env(env_id), seed=3, buffer_size=100)
    ours = independent_greedy_returns(model, env_id, n_episodes=3, seed=20)
    joint = greedy_returns(_JointView(model), gym.make(env_id), n_episodes=3, seed=20)  # type: ignore[arg-type]
    np.testing.assert_allclose(ours, joint, rtol=1e-6)
    assert len(set(ours.tolist())) > 1  # episodes differ: seed + k is used


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="env_id"):
        make_independent_vec_env("sb3_scic/NoSuchTask-v0")
    with pytest.raises(ValueError, match="env_id"):
        make_independent_vec_env(42)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_envs"):
        make_independent_vec_env("sb3_scic/Navigation3-v0", n_envs=0)
    with pytest.raises(ValueError, match="seed"):
        make_independent_vec_env("sb3_scic/Navigation3-v0", seed=-1)
    with pytest.raises(ValueError, match="env_kwargs"):
        make_independent_vec_env(learner_parallel_env("sb3_scic/Navigation3-v0"), reward="mpe2")
    venv = make_independent_vec_env("sb3_scic/Navigation3-v0")
    for kwargs, name in (
        ({"batch_size": 0}, "batch_size"),
        ({"exploration_std": -0.1}, "exploration_std"),
        ({"buffer_size": 0}, "buffer_size"),
        ({"learning_starts": -1}, "learning_starts"),
        ({"gradient_steps": 1.5}, "gradient_steps"),
        ({"n_agents": 0}, "n_agents"),
    ):
        with pytest.raises(ValueError, match=name):
            IndependentTD3("MlpPolicy", venv, **kwargs)
    model = IndependentTD3("MlpPolicy", venv, buffer_size=100)
    with pytest.raises(ValueError, match="total_joint_timesteps"):
        model.learn_joint(-5)
    with pytest.raises(ValueError, match="n_episodes"):
        independent_greedy_returns(model, "sb3_scic/Navigation3-v0", n_episodes=0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        independent_greedy_returns(model, "sb3_scic/Navigation3-v0", n_episodes=1, seed=-3)
    with pytest.raises(ValueError, match="observation space"):
        independent_greedy_returns(model, "sb3_scic/Navigation5-v0", n_episodes=1, seed=0)
