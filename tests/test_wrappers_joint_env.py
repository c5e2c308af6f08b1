"""The generic PettingZoo-parallel -> joint Gymnasium wrapper: spaces, padding, action mapping, errors."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from mpe2 import simple_spread_v3, simple_tag_v3
from mpe_states import place
from pettingzoo.utils.env import ParallelEnv

from sb3_scic.wrappers import JointParallelEnv, WorldPolicy, force_to_native, make_navigation
from sb3_scic.wrappers.actions import make_action_adapter


class TinyParallelEnv(ParallelEnv):
    """Two agents with different observation sizes; records the actions it receives."""

    metadata = {"render_modes": [], "name": "tiny"}

    def __init__(
        self,
        action_space: spaces.Space | dict[str, spaces.Space],
        obs_dims: tuple[int, int] = (3, 2),
        terminate_at: int | None = None,
    ) -> None:
        self.terminate_at = terminate_at
        self.possible_agents = ["a", "b"]
        self.agents = []
        self._obs_spaces = {
            agent: spaces.Box(-np.inf, np.inf, (dim,), np.float32)
            for agent, dim in zip(self.possible_agents, obs_dims, strict=True)
        }
        self._action_space = action_space
        self.received: list[dict[str, Any]] = []
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_space[agent] if isinstance(self._action_space, dict) else self._action_space

    def _observations(self) -> dict[str, np.ndarray]:
        return {
            agent: np.arange(1, space.shape[0] + 1, dtype=np.float32) * (k + 1) + self.t
            for k, (agent, space) in enumerate(self._obs_spaces.items())
        }

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        self.t = 0
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self.received.append(dict(actions))
        self.t += 1
        done = self.t >= 3
        rewards = {"a": 1.0, "b": 3.0}
        success = self.t == self.terminate_at
        truncations = dict.fromkeys(self.agents, done and not success)
        terminations = dict.fromkeys(self.agents, success)
        observations = self._observations()
        if done or success:
            self.agents = []
        return observations, rewards, terminations, truncations, {agent: {"t": self.t} for agent in truncations}


def _world_agents(env: JointParallelEnv) -> dict[str, Any]:
    return {agent.name: agent for agent in env.world.agents}


# --- observations and padding ---------------------------------------------------------------------


def test_padding_is_zero_exactly_beyond_obs_dims_and_rows_match_mpe2() -> None:
    # simple_tag: adversaries observe 16 values, the good agent 14, so its row is padded with two zeros.
    parallel = simple_tag_v3.parallel_env(continuous_actions=True)
    env = JointParallelEnv(parallel)
    assert env.agent_ids == ("adversary_0", "adversary_1", "adversary_2", "agent_0")
    assert env.obs_dims == (16, 16, 16, 14)
    assert env.observation_space.shape == (4, 16) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    raw = parallel.unwrapped
    for _ in range(10):
        for row, (agent, dim) in enumerate(zip(env.agent_ids, env.obs_dims, strict=True)):
            np.testing.assert_array_equal(obs[row, :dim], raw.observe(agent))
            np.testing.assert_array_equal(obs[row, dim:], 0.0)
        assert np.any(obs[3, :14] != 0.0)
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))


def test_observation_is_a_fresh_array_every_call() -> None:
    env = make_navigation(3)
    first, _ = env.reset(seed=0)
    kept = first.copy()
    second, *_ = env.step(np.ones((3, 2), np.float32))
    assert first is not second
    np.testing.assert_array_equal(first, kept)


def test_tiny_env_padding_rewards_and_fixed_agent_observation() -> None:
    parallel = TinyParallelEnv(spaces.Box(-2.0, 2.0, (2,), np.float32))
    seen: list[np.ndarray] = []

    def fixed_b(observation: np.ndarray) -> np.ndarray:
        seen.append(observation.copy())
        return np.zeros(2, np.float32)

    env = JointParallelEnv(parallel, fixed_policies={"b": fixed_b})
    assert env.agent_ids == ("a",) and env.fixed_agent_ids == ("b",)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, [[1.0, 2.0, 3.0]])
    _, reward, terminated, truncated, info = env.step(np.array([[1.0, -0.5]], np.float32))
    # The fixed policy saw b's observation from reset; the planar Box gets the force scaled to its bounds.
    np.testing.assert_array_equal(seen[0], [2.0, 4.0])
    np.testing.assert_allclose(parallel.received[0]["a"], [2.0, -1.0])
    assert reward == pytest.approx(1.0) and not terminated and not truncated
    np.testing.assert_array_equal(info["agent_rewards"], [1.0])


def test_force2d_with_different_action_spaces_per_agent() -> None:
    mpe2_layout, planar = spaces.Box(0.0, 1.0, (7,), np.float32), spaces.Box(-2.0, 2.0, (2,), np.float32)
    parallel = TinyParallelEnv({"a": mpe2_layout, "b": planar})
    env = JointParallelEnv(parallel)
    env.reset()
    env.step(np.array([[-0.5, 1.0], [1.5, -0.25]], np.float32))
    np.testing.assert_allclose(parallel.received[0]["a"], [0.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(parallel.received[0]["b"], [2.0, -0.5])  # 1.5 clipped to 1
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([[0.0, np.nan], [0.0, 0.0]], np.float32))


def test_two_learners_reward_is_mean_and_padding_zero() -> None:
    env = JointParallelEnv(TinyParallelEnv(spaces.Box(-1.0, 1.0, (2,), np.float32)))
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, [[1.0, 2.0, 3.0], [2.0, 4.0, 0.0]])
    obs, reward, _, _, info = env.step(np.zeros((2, 2), np.float32))
    np.testing.assert_array_equal(obs, [[2.0, 3.0, 4.0], [3.0, 5.0, 0.0]])
    assert reward == pytest.approx(2.0)
    assert info["agent_rewards"].dtype == np.float32 and info["agent_rewards"].shape == (2,)
    np.testing.assert_array_equal(info["agent_rewards"], [1.0, 3.0])
    assert info["agent_infos"] == {"a": {"t": 1}, "b": {"t": 1}}


def test_infos_are_copies_not_the_envs_dicts() -> None:
    env = make_navigation(3)
    _, reset_info = env.reset(seed=0)
    _, _, _, _, info_1 = env.step(np.zeros((3, 2), np.float32))
    _, _, _, _, info_2 = env.step(np.zeros((3, 2), np.float32))
    raw_infos = env.parallel_env.unwrapped.infos
    for agent in env.agent_ids:
        assert info_1["agent_infos"][agent] is not info_2["agent_infos"][agent]
        assert info_1["agent_infos"][agent] is not raw_infos[agent]
        assert reset_info["agent_infos"][agent] is not raw_infos[agent]
    assert info_1["agent_rewards"] is not info_2["agent_rewards"]


def test_termination_is_reported_as_terminated_not_truncated() -> None:
    env = JointParallelEnv(TinyParallelEnv(spaces.Box(-1.0, 1.0, (2,)), terminate_at=2))
    env.reset()
    assert env.step(np.zeros((2, 2), np.float32))[2:4] == (False, False)
    assert env.step(np.zeros((2, 2), np.float32))[2:4] == (True, False)
    env.reset()
    env.step(np.zeros((2, 2), np.float32))
    env.step(np.zeros((2, 2), np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 2), np.float32))


class EndsBothWays(TinyParallelEnv):
    """At its third step agent ``a`` terminates while the time limit truncates both agents."""

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        observations, rewards, terminations, truncations, infos = super().step(actions)
        if self.t == 3:
            terminations, truncations = {"a": True, "b": False}, {"a": True, "b": True}
        return observations, rewards, terminations, truncations, infos


def test_a_step_that_terminates_at_the_time_limit_is_terminated_not_truncated() -> None:
    # SB3 bootstraps through truncations: a termination must win, or the terminal value would be bootstrapped.
    env = JointParallelEnv(EndsBothWays(spaces.Box(-1.0, 1.0, (2,))))
    env.reset()
    for _ in range(2):
        assert env.step(np.zeros((2, 2), np.float32))[2:4] == (False, False)
    assert env.step(np.zeros((2, 2), np.float32))[2:4] == (True, False)


def test_episode_truncates_at_max_cycles_and_refuses_steps_after() -> None:
    env = make_navigation(3, max_cycles=25)
    env.reset(seed=1)
    for t in range(1, 26):
        _, _, terminated, truncated, _ = env.step(np.zeros((3, 2), np.float32))
        assert terminated is False
        assert truncated is (t == 25)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((3, 2), np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        make_navigation(3).step(np.zeros((3, 2), np.float32))


# --- the same transitions as mpe2 -----------------------------------------------------------------


@pytest.mark.parametrize("n_agents", [3, 5])
def test_force2d_transitions_equal_mpe2_fed_the_equivalent_actions(n_agents: int) -> None:
    env = make_navigation(n_agents, integration="mpe2", reward="mpe2")  # raw mpe2: position first, local_ratio mix
    reference = simple_spread_v3.parallel_env(N=n_agents, continuous_actions=True)
    rng = np.random.default_rng(7)
    obs, _ = env.reset(seed=11)
    ref_obs, _ = reference.reset(seed=11)
    for t in range(25):
        np.testing.assert_array_equal(obs, np.stack([ref_obs[a] for a in env.agent_ids]))
        force = rng.uniform(-1, 1, (n_agents, 2)).astype(np.float32)
        native = {
            agent: np.array([0.0, max(-fx, 0), max(fx, 0), max(-fy, 0), max(fy, 0)], np.float32)
            for agent, (fx, fy) in zip(env.agent_ids, force, strict=True)
        }
        obs, reward, _, truncated, info = env.step(force)
        ref_obs, ref_rewards, _, ref_trunc, _ = reference.step(native)
        expected = np.array([ref_rewards[a] for a in env.agent_ids], np.float32)
        np.testing.assert_array_equal(info["agent_rewards"], expected)
        assert reward == pytest.approx(float(expected.mean()))
        assert truncated == (t == 24) == all(ref_trunc.values())


@pytest.mark.parametrize(
    ("mode", "plus_x", "plus_y", "minus_x"),
    [
        ("force2d", [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]),
        ("raw", [0, 0, 1, 0, 0], [0, 0, 0, 0, 1], [0, 1, 0, 0, 0]),
        ("discrete", 2, 4, 1),
    ],
)
def test_action_moves_agent_along_the_axis(mode: str, plus_x: Any, plus_y: Any, minus_x: Any) -> None:
    # mpe2's own order makes the force visible in the velocity alone after one step (the original
    # MPE order is covered in test_wrappers_integration.py).
    env = make_navigation(3, action_mode=mode, integration="mpe2")
    env.reset(seed=0)
    start = {"agent_0": (-0.8, -0.8), "agent_1": (0.8, 0.8), "agent_2": (0.8, -0.8)}
    place(env, start)
    action = np.array([plus_x, plus_y, minus_x], dtype=np.int64 if mode == "discrete" else np.float32)
    agents = _world_agents(env)
    env.step(action)
    # mpe2 integrates the position with the old velocity, so the force shows in the velocity first:
    # dv = accel * force / mass * dt = 5 * 1 / 1 * 0.1
    np.testing.assert_allclose(agents["agent_0"].state.p_vel, [0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(agents["agent_1"].state.p_vel, [0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(agents["agent_2"].state.p_vel, [-0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(agents["agent_0"].state.p_pos, start["agent_0"])
    idle = np.zeros((3, 2), np.float32) if mode == "force2d" else np.zeros(env.action_space.shape, env.action_space.dtype)
    env.step(idle)
    moved = {name: agents[name].state.p_pos - np.array(pos) for name, pos in start.items()}
    np.testing.assert_allclose(moved["agent_0"], [0.05, 0.0], atol=1e-6)
    np.testing.assert_allclose(moved["agent_1"], [0.0, 0.05], atol=1e-6)
    np.testing.assert_allclose(moved["agent_2"], [-0.05, 0.0], atol=1e-6)


def test_force2d_clips_out_of_range_forces() -> None:
    env = make_navigation(3)
    env.reset(seed=0)
    place(env, {"agent_0": (-0.8, -0.8), "agent_1": (0.8, 0.8), "agent_2": (0.8, -0.8)})
    env.step(np.array([[3.0, 0.0], [0.0, -7.0], [0.0, 0.0]], np.float32))
    agents = _world_agents(env)
    np.testing.assert_allclose(agents["agent_0"].state.p_vel, [0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(agents["agent_1"].state.p_vel, [0.0, -0.5], atol=1e-6)


def test_action_spaces_per_mode() -> None:
    assert make_navigation(4).action_space == spaces.Box(-1.0, 1.0, (4, 2), np.float32)
    assert make_navigation(4, action_mode="discrete").action_space == spaces.MultiDiscrete([5] * 4)
    raw = make_navigation(4, action_mode="raw").action_space
    assert isinstance(raw, spaces.Box) and raw.shape == (4, 5) and raw.dtype == np.float32
    assert np.all(raw.low == 0.0) and np.all(raw.high == 1.0)


@pytest.mark.parametrize(
    ("force", "space", "expected"),
    [
        ([0.5, -1.0], spaces.Box(0.0, 1.0, (5,), np.float32), [0.0, 0.0, 0.5, 1.0, 0.0]),
        ([-0.25, 0.75], spaces.Box(0.0, 1.0, (7,), np.float32), [0.0, 0.25, 0.0, 0.0, 0.75, 0.0, 0.0]),
        ([0.5, -1.0], spaces.Box(-3.0, 3.0, (2,), np.float32), [1.5, -3.0]),
        ([0.9, -0.2], spaces.Discrete(5), 2),
        ([-0.9, 0.2], spaces.Discrete(5), 1),
        ([0.1, -0.2], spaces.Discrete(5), 3),
        ([0.0, 0.0], spaces.Discrete(5), 0),
    ],
)
def test_force_to_native(force: list[float], space: spaces.Space, expected: Any) -> None:
    native = force_to_native(np.array(force), space)
    np.testing.assert_allclose(native, expected)
    assert space.contains(native if isinstance(space, spaces.Discrete) else native.astype(np.float32))


# --- bad input ------------------------------------------------------------------------------------


def test_unknown_agent_names_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"learning_agents.*'nobody'"):
        JointParallelEnv(simple_spread_v3.parallel_env(continuous_actions=True), learning_agents=["agent_0", "nobody"])
    with pytest.raises(ValueError, match=r"fixed_policies.*'ghost'"):
        JointParallelEnv(simple_spread_v3.parallel_env(continuous_actions=True), fixed_policies={"ghost": lambda o: 0})
    with pytest.raises(ValueError, match="repeat"):
        JointParallelEnv(simple_spread_v3.parallel_env(continuous_actions=True), learning_agents=["agent_0", "agent_0"])


def test_missing_fixed_policy_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"missing a policy.*'agent_2'"):
        JointParallelEnv(simple_spread_v3.parallel_env(continuous_actions=True), learning_agents=["agent_0", "agent_1"])


def test_agent_both_learning_and_fixed_is_rejected() -> None:
    with pytest.raises(ValueError, match="learning_agents and have a fixed policy"):
        JointParallelEnv(
            simple_spread_v3.parallel_env(N=2, continuous_actions=True),
            learning_agents=["agent_0", "agent_1"],
            fixed_policies={"agent_1": lambda o: np.zeros(5, np.float32)},
        )


def test_bad_fixed_policy_objects_are_rejected() -> None:
    with pytest.raises(ValueError, match="callable"):
        JointParallelEnv(TinyParallelEnv(spaces.Box(-1.0, 1.0, (2,))), fixed_policies={"b": 3})  # type: ignore[dict-item]

    class Still(WorldPolicy):
        def __call__(self, world: Any, agent: Any, action_space: spaces.Space) -> Any:
            return np.zeros(2, np.float32)

    with pytest.raises(ValueError, match=r"WorldPolicy.*world"):
        JointParallelEnv(TinyParallelEnv(spaces.Box(-1.0, 1.0, (2,))), fixed_policies={"b": Still()})


@pytest.mark.parametrize(
    ("space", "mode"),
    [
        (spaces.MultiBinary(4), "force2d"),
        (spaces.MultiBinary(4), "raw"),
        (spaces.MultiBinary(4), "discrete"),
        (spaces.Discrete(5), "force2d"),
        (spaces.Box(-1.0, 1.0, (3,)), "force2d"),
        (spaces.Box(0.0, 1.0, (5,)), "discrete"),
        (spaces.Box(0.0, 1.0, (5,)), "teleport"),
    ],
)
def test_unsupported_action_space_or_mode_is_rejected(space: spaces.Space, mode: str) -> None:
    with pytest.raises(ValueError, match="action_mode"):
        JointParallelEnv(TinyParallelEnv(space), action_mode=mode)


def test_not_a_parallel_env_is_rejected() -> None:
    with pytest.raises(TypeError, match="parallel_env"):
        JointParallelEnv(simple_spread_v3.env())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("mode", "action", "message"),
    [
        ("force2d", np.zeros((3,), np.float32), "shape"),
        ("force2d", np.zeros((3, 5), np.float32), "shape"),
        ("force2d", np.array([[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]], np.float32), "NaN"),
        ("raw", np.zeros((3, 2), np.float32), "shape"),
        ("raw", np.full((3, 5), np.nan, np.float32), "NaN"),
        ("discrete", np.array([0, 1]), "shape"),
        ("discrete", np.array([0, 5, 1]), r"\[0, "),
        ("discrete", np.array([0, -1, 1]), r"\[0, "),
        ("discrete", np.array([0.0, np.nan, 1.0]), "integer"),
        ("discrete", np.array([0.5, 1.0, 1.0]), "integer"),
    ],
)
def test_bad_actions_are_rejected(mode: str, action: np.ndarray, message: str) -> None:
    env = make_navigation(3, action_mode=mode)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_infinite_force_is_clipped_like_any_out_of_range_value() -> None:
    """An inf force is out of range, not NaN: it is clipped to 1 (the matmul of the fast path would make it NaN)."""
    mpe2_env = simple_spread_v3.parallel_env(N=3, continuous_actions=True)
    adapter = make_action_adapter("force2d", [mpe2_env.action_space(agent) for agent in mpe2_env.possible_agents])
    native = adapter.to_native(np.array([[np.inf, -np.inf], [0.5, 0.0], [0.0, 0.0]], np.float32))
    expected = adapter.to_native(np.array([[1.0, -1.0], [0.5, 0.0], [0.0, 0.0]], np.float32))
    for got, want in zip(native, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="NaN"):
        adapter.to_native(np.array([[np.nan, np.inf], [0.0, 0.0], [0.0, 0.0]], np.float32))
