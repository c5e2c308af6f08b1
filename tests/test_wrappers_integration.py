"""The integration order decides whether an agent's action reaches the others' next observation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_scic  # noqa: F401


def _next_obs_after_first_action(env_id: str, first_action: np.ndarray, integration: str) -> np.ndarray:
    env = gym.make(env_id, integration=integration)
    env.reset(seed=3)
    action = np.zeros(env.action_space.shape, np.float32)
    action[0] = first_action
    obs, *_ = env.step(action)
    return obs


@pytest.mark.parametrize("env_id", ["sb3_scic/Navigation3-v0", "sb3_scic/PredatorPrey3-v0"])
def test_original_mpe_order_shows_an_action_to_the_others_one_step_later(env_id: str) -> None:
    left = _next_obs_after_first_action(env_id, np.array([-1.0, 0.0]), "mpe")
    right = _next_obs_after_first_action(env_id, np.array([1.0, 0.0]), "mpe")
    # Agent 0's own row differs, and so does what agent 1 sees of agent 0 (at least in Navigation,
    # where everyone is observed; in Predator-Prey only within the view radius).
    assert not np.array_equal(left[0], right[0])
    if env_id.startswith("sb3_scic/Navigation"):
        assert not np.array_equal(left[1], right[1])


def test_mpe2_order_hides_an_action_from_the_others_for_one_step() -> None:
    left = _next_obs_after_first_action("sb3_scic/Navigation3-v0", np.array([-1.0, 0.0]), "mpe2")
    right = _next_obs_after_first_action("sb3_scic/Navigation3-v0", np.array([1.0, 0.0]), "mpe2")
    assert not np.array_equal(left[0], right[0])  # own velocity changed
    np.testing.assert_array_equal(left[1:], right[1:])  # nobody else sees anything yet


def test_velocity_first_step_moves_by_force_times_dt_squared() -> None:
    env = gym.make("sb3_scic/Navigation3-v0", integration="mpe")
    env.reset(seed=0)
    world = env.unwrapped.world
    for k, agent in enumerate(world.agents):  # far apart: no contact forces
        agent.state.p_pos = np.array([-0.8 + 0.8 * k, 0.5])
        agent.state.p_vel = np.zeros(2)
    action = np.zeros((3, 2), np.float32)
    action[0] = [1.0, 0.0]
    env.step(action)
    # Navigation agents have no accel set, so mpe2 scales the force by 5: v = 5 * dt, x += v * dt.
    np.testing.assert_allclose(world.agents[0].state.p_pos, [-0.8 + 5 * 0.1 * 0.1, 0.5], atol=1e-12)
    np.testing.assert_allclose(world.agents[1].state.p_pos, [0.0, 0.5], atol=1e-12)


def test_unknown_integration_is_rejected() -> None:
    with pytest.raises(ValueError, match="integration must be one of"):
        gym.make("sb3_scic/Line3-v0", integration="rk4")
