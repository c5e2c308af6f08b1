"""PMIC-MADDPG: the dual buffer, the two MI bounds, the critic-target bonus, argument checks.

c = 0, nonzero weights and the ``.zip`` round trip are tested for every method in test_algorithms.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
from cooperative_games import SumToTargetGame

from sb3_scic import PMICMADDPG
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer
from sb3_scic.pmic.bonus import CLUBUpperBound, DualEpisodeBuffer, EpisodeReader, JSDMutualInformationBound

FAST = dict(learning_starts=40, batch_size=16, train_freq=10, seed=3)
# Small stores so that the bonus starts within a short run of 5-step episodes.
EARLY = dict(dual_buffer_capacity=50, min_superior=10)


def episode(tag: float, steps: int = 2) -> tuple[th.Tensor, th.Tensor]:
    """States and actions that carry the episode's tag, to tell where its transitions went."""
    return th.full((steps, 3), tag), th.full((steps, 2), -tag)


def test_dual_buffer_sorts_episodes_by_return() -> None:
    buffer = DualEpisodeBuffer(3, 2, capacity=4, mean_window=3, min_episodes_for_mean=2)
    # (return, superior?, why): the threshold is max(worst stored superior return, mean of the previous
    # episodes once there are 2 of them, over the last 3).
    script = [
        (5.0, True),  # nothing to compare with yet
        (3.0, False),  # below the worst superior (5)
        (6.0, True),  # above 5 and the mean 4
        (5.5, True),  # above 5 and the mean 4.67; the store is full, the two 5s go
        (5.6, True),  # above 5.5 and the mean 4.83 (3, 6, 5.5); the two 5.5s go
        (5.55, False),  # below the worst superior 5.6 and the mean 5.7 (6, 5.5, 5.6)
        (5.59, False),  # above the mean 5.55 (5.5, 5.6, 5.55) but below the worst superior 5.6
        (5.58, False),  # below the worst superior 5.6 (the mean is 5.58)
    ]
    for tag, (ret, superior) in enumerate(script):
        assert buffer.add_episode(*episode(float(tag)), ret) is superior, (tag, ret)
    n_sup, n_inf = buffer.size("superior"), buffer.size("inferior")
    assert (n_sup, n_inf) == (4, 4)
    assert sorted(buffer.superior_returns[:n_sup].tolist()) == [5.6, 5.6, 6.0, 6.0]
    assert sorted(buffer.superior_states[:n_sup, 0].tolist()) == [2.0, 2.0, 4.0, 4.0]
    th.testing.assert_close(buffer.superior_actions[:n_sup, 0], -buffer.superior_states[:n_sup, 0])
    # The inferior store is first-in first-out: episode 1 (return 3) and episode 5 were pushed out.
    assert sorted(buffer.inferior_states[:n_inf, 0].tolist()) == [6.0, 6.0, 7.0, 7.0]
    assert buffer.threshold() == pytest.approx(max(5.6, np.mean([5.55, 5.59, 5.58])))


def test_episode_reader_follows_each_env_across_calls() -> None:
    space = SumToTargetGame()
    buffer = MultiAgentReplayBuffer(20, space.observation_space, space.action_space, n_envs=2)
    reader = EpisodeReader()
    assert reader.finished_episodes(buffer) == []

    def add(step: int, done: tuple[bool, bool]) -> None:
        obs = np.full((2, 2, 2), step, np.float32)
        rewards = [
            {"agent_rewards": np.array([step, step + 2.0], np.float32)},
            {"agent_rewards": np.full(2, 10.0, np.float32)},
        ]
        buffer.add(obs, obs, np.zeros((2, 2, 1), np.float32), np.zeros(2), np.array(done), rewards)

    add(0, (False, False))
    add(1, (True, False))
    first = reader.finished_episodes(buffer)
    # Env 0's episode (steps 0, 1): team-mean rewards 1 and 2.
    assert len(first) == 1 and first[0][2] == pytest.approx(3.0)
    np.testing.assert_array_equal(first[0][0][:, 0, 0], [0.0, 1.0])
    add(2, (True, True))
    second = reader.finished_episodes(buffer)
    # Env 0: the one-step episode of step 2; env 1: steps 0-2, read over two calls.
    assert [len(obs) for obs, _, _ in second] == [1, 3]
    assert [ret for _, _, ret in second] == pytest.approx([3.0, 30.0])


def dependent_data(n: int, noise: float, seed: int) -> tuple[th.Tensor, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    states = th.randn(n, 4, generator=gen)
    actions = th.tanh(states[:, :2] @ th.tensor([[1.5, -1.0], [0.5, 2.0]])) + noise * th.randn(n, 2, generator=gen)
    return states, actions


def trained_bounds(noise: float) -> tuple[JSDMutualInformationBound, CLUBUpperBound]:
    th.manual_seed(0)
    lower, upper = JSDMutualInformationBound(4, 2), CLUBUpperBound(4, 2)
    opt_lower, opt_upper = th.optim.Adam(lower.parameters(), lr=3e-3), th.optim.Adam(upper.parameters(), lr=3e-3)
    for step in range(300):
        states, actions = dependent_data(256, noise, seed=step)
        opt_lower.zero_grad()
        (-lower(states, actions).mean()).backward()
        opt_lower.step()
        opt_upper.zero_grad()
        (-upper.log_likelihood(states, actions)).backward()
        opt_upper.step()
    return lower, upper


@pytest.mark.parametrize("noise", [0.1, 0.5])
def test_lower_bound_separates_dependent_from_shuffled_pairs_and_club_is_above_it(noise: float) -> None:
    lower, upper = trained_bounds(noise)
    states, actions = dependent_data(1024, noise, seed=10_000)
    shuffled = actions[th.randperm(1024, generator=th.Generator().manual_seed(1))]
    with th.no_grad():
        dependent_bound, shuffled_bound = float(lower(states, actions).mean()), float(lower(states, shuffled).mean())
        club, club_shuffled = float(upper(states, actions).mean()), float(upper(states, shuffled).mean())
    # The release's small bilinear critic gives a loose bound, but a clearly separating one.
    assert dependent_bound > 0.1
    assert dependent_bound > shuffled_bound + 0.15
    assert shuffled_bound < 0.05
    assert club >= dependent_bound
    assert club_shuffled < 0.1 * club
    assert dependent_bound <= 2 * np.log(2)  # the Jensen-Shannon estimate cannot exceed 2 log 2


def test_club_matches_its_definition() -> None:
    th.manual_seed(0)
    club = CLUBUpperBound(4, 2)
    states, actions = dependent_data(8, 0.3, seed=0)
    with th.no_grad():
        mean, var = club.mean(states), club.log_var(states).exp()
        log_q = -0.5 * ((actions.unsqueeze(0) - mean.unsqueeze(1)).square() / var.unsqueeze(1)).sum(-1)  # [i, j]
        expected = log_q.diagonal() - log_q.mean(dim=1)
        th.testing.assert_close(club(states, actions), expected, rtol=1e-5, atol=1e-5)


def test_bonus_is_c_max_lower_minus_c_min_upper_for_every_agent() -> None:
    waiting = PMICMADDPG("MlpPolicy", SumToTargetGame(horizon=5), dual_buffer_capacity=50, min_superior=50, **FAST)
    waiting.learn(45)  # at most 45 superior transitions so far: no bonus yet
    assert waiting.intrinsic_reward.reward_bonus(waiting.replay_buffer.sample(16), waiting) is None
    assert not waiting.intrinsic_reward.active

    model = PMICMADDPG("MlpPolicy", SumToTargetGame(horizon=5), c_max=0.3, c_min=0.7, **EARLY, **FAST)
    hook = model.intrinsic_reward
    model.learn(200)
    assert hook.active
    batch = model.replay_buffer.sample(16)
    bonus = hook.reward_bonus(batch, model)  # trains both bounds once, then scores with the new networks
    assert bonus is not None and hook.lower_bound is not None and hook.upper_bound is not None
    states, actions = batch.observations.flatten(1), batch.actions.flatten(1)
    with th.no_grad():
        expected = 0.3 * hook.lower_bound(states, actions) - 0.7 * hook.upper_bound(states, actions)
    th.testing.assert_close(bonus, expected.unsqueeze(1).expand(16, 2))
    assert "pmic/lower_bound_superior" in model.logger.name_to_value
    assert "pmic/club_log_likelihood" in model.logger.name_to_value


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(c_max=-0.1), "c_max"),
        (dict(c_max=math.nan), "c_max must be a finite number"),
        (dict(dual_buffer_capacity=True), "capacity must be an integer"),
        (dict(c_min=-1.0), "c_min"),
        (dict(dual_buffer_capacity=0), "capacity"),
        (dict(min_superior=0), "min_superior"),
        (dict(min_superior=2000), "min_superior"),
        (dict(return_mean_window=0), "mean_window"),
        (dict(mi_learning_rate=-1e-4), "learning_rate"),
        (dict(cmax=0.1), "cmax"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PMICMADDPG("MlpPolicy", SumToTargetGame(), **kwargs)
