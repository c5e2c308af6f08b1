"""Partially observed predator-prey: the view radius, the scripted prey and the shared capture reward."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from mpe_states import place

from sb3_scic.wrappers import EscapePreyPolicy, JointParallelEnv, RandomPreyPolicy, make_predator_prey, make_prey_policy

FAR = {"landmark 0": (0.9, 0.9), "landmark 1": (-0.9, 0.9)}


def _still_step(env: JointParallelEnv) -> tuple[np.ndarray, float, dict[str, Any]]:
    """One step with idle predators; mpe2's order moves positions by the old (zero) velocity, so they stay put."""
    obs, reward, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    return obs, float(reward), info


def _slot(obs_row: np.ndarray, k: int) -> np.ndarray:
    """The k-th relative-position slot after [self_vel, self_pos]: landmarks first, then other agents."""
    return obs_row[4 + 2 * k : 6 + 2 * k]


def test_entities_beyond_view_radius_are_zeros() -> None:
    env = make_predator_prey(3, prey_policy="random", integration="mpe2")
    env.reset(seed=0)
    place(
        env,
        {
            "predator_0": (0.0, 0.0),
            "predator_1": (0.2, 0.0),  # 0.2 away from predator_0: visible
            "predator_2": (0.0, -0.3),  # 0.3 away: hidden
            "prey_0": (-0.3, 0.0),  # 0.3 away: hidden, and so is its velocity
            "landmark 0": (0.0, 0.2),  # 0.2 away: visible
            "landmark 1": (-0.6, 0.6),
        },
    )
    obs, _, _ = _still_step(env)
    row = obs[0]
    assert row.shape == (16,)
    np.testing.assert_allclose(_slot(row, 0), [0.0, 0.2], atol=1e-6)  # landmark 0
    np.testing.assert_array_equal(_slot(row, 1), [0.0, 0.0])  # landmark 1
    np.testing.assert_allclose(_slot(row, 2), [0.2, 0.0], atol=1e-6)  # predator_1
    np.testing.assert_array_equal(_slot(row, 3), [0.0, 0.0])  # predator_2
    np.testing.assert_array_equal(_slot(row, 4), [0.0, 0.0])  # prey
    np.testing.assert_array_equal(row[14:16], [0.0, 0.0])  # prey velocity
    # predator_2 sees nobody but itself: only its own position is non-zero
    np.testing.assert_allclose(obs[2][2:4], [0.0, -0.3], atol=1e-6)
    np.testing.assert_array_equal(obs[2][4:], 0.0)


def test_entity_exactly_at_the_view_radius_is_seen_and_one_ulp_beyond_is_not() -> None:
    """PMIC's scenario sees an entity at distance ``<= view_radius``; the boundary itself belongs to the view."""
    env = make_predator_prey(3, prey_policy="random", integration="mpe2")
    env.reset(seed=0)
    beyond = float(np.nextafter(0.25, 1.0))  # the next float64 after the radius
    # Offsets of exactly 0.25 (and one ulp more) along one axis, from coordinates where the differences and
    # their squares are exact: the squared distance is 0.0625 = view_radius**2 itself, or just above it.
    place(
        env,
        {
            "predator_0": (0.5, 0.0),
            "landmark 0": (0.5, -0.25),  # at the radius: seen
            "landmark 1": (0.5, beyond),  # beyond: hidden
            "predator_1": (0.75, 0.0),  # at the radius: seen
            "predator_2": (0.5, -beyond),  # beyond: hidden
            "prey_0": (0.25, 0.0),  # at the radius: seen, with its velocity
        },
    )
    prey = env.world.agents[3]
    prey.state.p_vel = np.array([0.5, -0.125])
    scenario = env.parallel_env.unwrapped.scenario
    assert scenario.view_radius == 0.25
    # The scenario's observation of the placed world itself: no physics step between placing and observing.
    row = scenario.observation(env.world.agents[0], env.world)
    assert row.shape == (16,)
    np.testing.assert_array_equal(_slot(row, 0), [0.0, -0.25])  # landmark 0
    np.testing.assert_array_equal(_slot(row, 1), [0.0, 0.0])  # landmark 1
    np.testing.assert_array_equal(_slot(row, 2), [0.25, 0.0])  # predator_1
    np.testing.assert_array_equal(_slot(row, 3), [0.0, 0.0])  # predator_2
    np.testing.assert_array_equal(_slot(row, 4), [-0.25, 0.0])  # prey
    np.testing.assert_array_equal(row[14:16], [0.5, -0.125])  # prey velocity

    # The prey one ulp beyond: its position and its velocity are hidden.
    place(env, {"prey_0": (0.5, beyond)})
    prey.state.p_vel = np.array([0.5, -0.125])
    row = scenario.observation(env.world.agents[0], env.world)
    np.testing.assert_array_equal(_slot(row, 4), [0.0, 0.0])
    np.testing.assert_array_equal(row[14:16], [0.0, 0.0])


def test_visible_prey_shows_position_and_velocity_and_full_view_shows_all() -> None:
    env = make_predator_prey(3, prey_policy="random", integration="mpe2")
    env.reset(seed=0)
    place(env, {"predator_0": (0.0, 0.0), "predator_1": (0.6, 0.0), "predator_2": (0.0, -0.6), "prey_0": (-0.2, 0.0), **FAR})
    env.world.agents[3].state.p_vel = np.array([0.3, -0.1])
    obs, _, _ = _still_step(env)
    prey = env.world.agents[3]
    # The prey moved by its old velocity during the step; the predator sees where it is now.
    np.testing.assert_allclose(_slot(obs[0], 4), prey.state.p_pos, atol=1e-6)
    np.testing.assert_allclose(obs[0][14:16], prey.state.p_vel, atol=1e-6)
    assert np.any(obs[0][14:16] != 0.0)

    full = make_predator_prey(3, view_radius=None, prey_policy="random", integration="mpe2")
    full.reset(seed=0)
    place(full, {"predator_0": (0.0, 0.0), "predator_1": (0.6, 0.0), "predator_2": (0.0, -0.6), "prey_0": (-0.5, 0.0), **FAR})
    obs, _, _ = _still_step(full)
    np.testing.assert_allclose(_slot(obs[0], 3), [0.0, -0.6], atol=1e-6)
    np.testing.assert_allclose(_slot(obs[0], 4), [-0.5, 0.0], atol=1e-6)


def test_every_predator_gets_ten_per_collision() -> None:
    env = make_predator_prey(3, prey_policy="random", integration="mpe2")
    env.reset(seed=0)
    place(env, {"predator_0": (0.0, 0.0), "predator_1": (0.6, 0.0), "predator_2": (0.0, -0.6), "prey_0": (0.1, 0.0), **FAR})
    _, reward, info = _still_step(env)
    np.testing.assert_array_equal(info["agent_rewards"], [10.0, 10.0, 10.0])
    assert reward == pytest.approx(10.0)

    env.reset(seed=0)
    place(env, {"predator_0": (0.0, 0.0), "predator_1": (0.2, 0.0), "predator_2": (0.0, -0.6), "prey_0": (0.1, 0.0), **FAR})
    _, reward, info = _still_step(env)
    np.testing.assert_array_equal(info["agent_rewards"], [20.0, 20.0, 20.0])

    env.reset(seed=0)
    place(env, {"predator_0": (0.0, 0.0), "predator_1": (0.6, 0.0), "predator_2": (0.0, -0.6), "prey_0": (0.13, 0.0), **FAR})
    _, reward, info = _still_step(env)  # 0.13 > 0.075 + 0.05: no contact
    np.testing.assert_array_equal(info["agent_rewards"], [0.0, 0.0, 0.0])


def test_escape_moves_away_from_an_adjacent_predator() -> None:
    env = make_predator_prey(3, prey_policy="escape")
    env.reset(seed=2)
    start = np.array([0.0, 0.0])
    place(env, {"prey_0": (0.0, 0.0), "predator_0": (0.2, 0.0), "predator_1": (0.7, 0.7), "predator_2": (0.7, -0.7), **FAR})
    prey = env.world.agents[3]
    nearest = np.array([0.2, 0.0])
    for _ in range(3):
        _still_step(env)
    assert prey.state.p_pos[0] < start[0] - 0.05
    assert np.linalg.norm(prey.state.p_pos - nearest) > np.linalg.norm(start - nearest) + 0.05


@pytest.mark.parametrize("score", ["min", "sum"])
def test_escape_force_points_away_from_the_predators(score: str) -> None:
    env = make_predator_prey(3, prey_policy="random")
    env.reset(seed=0)
    place(env, {"prey_0": (0.0, 0.0), "predator_0": (0.3, 0.05), "predator_1": (0.3, -0.05), "predator_2": (0.35, 0.0), **FAR})
    policy = EscapePreyPolicy(score=score)
    policy.reset(np.random.default_rng(0))
    prey = env.world.agents[3]
    force = policy.escape_force(env.world, prey)
    assert np.linalg.norm(force) == pytest.approx(1.0)
    assert force[0] < -0.7
    native = policy(env.world, prey, spaces.Box(0.0, 1.0, (5,), np.float32))
    assert native[1] > 0.7 and native[2] == 0.0  # pushes toward -x in mpe2's layout
    assert policy(env.world, prey, spaces.Discrete(5)) == 1  # "move left"


def test_escape_avoids_obstacles_and_the_arena_edge() -> None:
    env = make_predator_prey(3, prey_policy="random")
    env.reset(seed=0)
    # Predator to the east, landmark to the west, arena edge to the south: only northward paths stay clear.
    place(
        env,
        {
            "prey_0": (0.0, -0.9),
            "predator_0": (0.25, -0.9),
            "predator_1": (0.9, 0.9),
            "predator_2": (0.9, 0.6),
            "landmark 0": (-0.3, -0.9),
            "landmark 1": (-0.9, 0.9),
        },
    )
    policy = EscapePreyPolicy()
    policy.reset(np.random.default_rng(1))
    prey = env.world.agents[3]
    for _ in range(5):
        force = policy.escape_force(env.world, prey)
        assert force[1] > 0.0


def test_escape_stays_still_when_boxed_in() -> None:
    env = make_predator_prey(3, prey_policy="random")
    env.reset(seed=0)
    place(env, {"prey_0": (0.0, 0.0), "predator_0": (0.5, 0.0), "predator_1": (0.9, 0.9), "predator_2": (0.9, -0.9), **FAR})
    policy = EscapePreyPolicy(arena_bound=0.01)  # every target lies outside this tiny arena
    policy.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(policy.escape_force(env.world, env.world.agents[3]), [0.0, 0.0])


def test_escape_and_random_prey_in_discrete_mode() -> None:
    for prey_policy in ("escape", "random"):
        env = make_predator_prey(3, prey_policy=prey_policy, action_mode="discrete")
        env.reset(seed=0)
        for _ in range(25):
            env.step(env.action_space.sample())


def test_prey_policy_factory() -> None:
    assert isinstance(make_prey_policy("escape"), EscapePreyPolicy)
    assert isinstance(make_prey_policy("random"), RandomPreyPolicy)
    mine = EscapePreyPolicy(score="sum")
    assert make_prey_policy(mine) is mine
    with pytest.raises(ValueError, match="prey_policy"):
        make_prey_policy("chase")
    with pytest.raises(ValueError, match="score"):
        EscapePreyPolicy(score="max")
