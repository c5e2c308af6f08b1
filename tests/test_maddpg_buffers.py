"""The multi-agent replay buffer returns exactly the transitions written, field by field and slot by slot."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from sb3_scic.maddpg import MultiAgentReplayBuffer

N_AGENTS, OBS_DIM, ACT_DIM = 3, 2, 2
OBSERVATION_SPACE = spaces.Box(-np.inf, np.inf, (N_AGENTS, OBS_DIM), np.float32)
ACTION_SPACE = spaces.Box(-1.0, 1.0, (N_AGENTS, ACT_DIM), np.float32)


def _code(step: int, env: int, agent: int, dim: int) -> float:
    # Digits step|env|agent|dim: every entry of every field is distinct and exact in float32.
    return float(1000 * step + 100 * env + 10 * agent + dim)


def transition(step: int, env: int) -> dict[str, np.ndarray | bool]:
    """The transition that env ``env`` writes at add() call ``step``: every field tells both apart."""
    obs = np.array([[_code(step, env, a, d) for d in range(OBS_DIM)] for a in range(N_AGENTS)], np.float32)
    return {
        "obs": obs,
        # Offsets by a half keep next_obs apart from every obs (of this or any other transition).
        "next_obs": obs + 0.5,
        # Actions are scaled into [-1, 1] so they stay within the action space; 1/2**20 keeps them exact.
        "action": -obs / 2.0**20,
        "agent_rewards": np.array([_code(step, env, a, 9) for a in range(N_AGENTS)], np.float32),
        # Steps 1, 4, 7, ... end their episode, and of those env 1's are time-limit truncations.
        "done": step % 3 == 1,
        "truncated": step % 3 == 1 and env == 1,
    }


def fill(buffer: MultiAgentReplayBuffer, steps: range) -> None:
    for step in steps:
        rows = [transition(step, env) for env in range(buffer.n_envs)]
        buffer.add(
            np.stack([row["obs"] for row in rows]),
            np.stack([row["next_obs"] for row in rows]),
            np.stack([row["action"] for row in rows]),
            np.array([float(np.mean(row["agent_rewards"])) for row in rows], np.float32),
            np.array([row["done"] for row in rows]),
            [{"agent_rewards": row["agent_rewards"], "TimeLimit.truncated": row["truncated"]} for row in rows],
        )


def check_round_trip(buffer: MultiAgentReplayBuffer, batch_size: int) -> set[tuple[int, int]]:
    """Sample, decode which (step, env) each row came from, and check every field against it."""
    samples = buffer.sample(batch_size)
    assert samples.observations.shape == (batch_size, N_AGENTS, OBS_DIM)
    assert samples.next_observations.shape == (batch_size, N_AGENTS, OBS_DIM)
    assert samples.actions.shape == (batch_size, N_AGENTS, ACT_DIM)
    assert samples.rewards.shape == (batch_size, N_AGENTS)
    assert samples.dones.shape == (batch_size, 1)
    seen = set()
    for row in range(batch_size):
        obs = samples.observations[row].numpy()
        step, env = int(obs[0, 0]) // 1000, (int(obs[0, 0]) % 1000) // 100
        expected = transition(step, env)
        np.testing.assert_array_equal(obs, expected["obs"])
        np.testing.assert_array_equal(samples.next_observations[row].numpy(), expected["next_obs"])
        np.testing.assert_array_equal(samples.actions[row].numpy(), expected["action"])
        np.testing.assert_array_equal(samples.rewards[row].numpy(), expected["agent_rewards"])
        # A truncation is stored as done but must not stop the bootstrap.
        assert samples.dones[row, 0].item() == float(expected["done"] and not expected["truncated"])
        # The flat index names the slot the row was read from, and that slot was written by add() call ``step``.
        index = int(samples.indices[row])
        assert index % buffer.n_envs == env
        assert index // buffer.n_envs == step % buffer.buffer_size
        assert buffer.insertion_of(np.array([index]))[0] == step
        seen.add((step, env))
    return seen


@pytest.mark.parametrize("n_envs", [1, 3])
def test_transitions_read_back_exactly_before_and_after_the_ring_wraps(n_envs: int) -> None:
    np.random.seed(0)
    buffer = MultiAgentReplayBuffer(5 * n_envs, OBSERVATION_SPACE, ACTION_SPACE, device="cpu", n_envs=n_envs)
    assert buffer.buffer_size == 5
    fill(buffer, range(3))
    # Only the written slots are sampled, and every one of them (all envs) comes back.
    assert check_round_trip(buffer, 300) == {(step, env) for step in range(3) for env in range(n_envs)}
    fill(buffer, range(3, 12))
    # After 12 add() calls into 5 slots, the slots hold calls 7..11, each overwritten in place.
    assert buffer.full and buffer.pos == 12 % 5
    assert check_round_trip(buffer, 500) == {(step, env) for step in range(7, 12) for env in range(n_envs)}


def test_team_reward_is_given_to_every_agent_without_agent_rewards() -> None:
    buffer = MultiAgentReplayBuffer(4, OBSERVATION_SPACE, ACTION_SPACE, device="cpu", n_envs=2)
    row = transition(0, 0)
    obs = np.stack([row["obs"], row["obs"] + 100.0])
    buffer.add(obs, obs + 0.5, np.zeros((2, N_AGENTS, ACT_DIM)), np.array([1.5, -2.5]), np.array([0, 0]), [{}, {}])
    samples = buffer._get_samples(np.array([0, 0, 0, 0, 0, 0, 0, 0]))
    for rewards, first in zip(samples.rewards.numpy(), samples.observations[:, 0, 0].numpy(), strict=True):
        np.testing.assert_array_equal(rewards, np.full(N_AGENTS, 1.5 if first == 0.0 else -2.5))
