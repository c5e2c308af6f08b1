"""PMIC's scripted prey (the default): its choice rule, its raw force, and how catchable it is."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from mpe_states import place

import sb3_scic  # noqa: F401
from benchmarks.prey_chase import chase
from sb3_scic.wrappers import JointParallelEnv, PMICPreyPolicy, make_predator_prey, make_prey_policy

FAR = {"landmark 0": (0.9, 0.9), "landmark 1": (-0.9, 0.9)}


def _prey(env: JointParallelEnv) -> Any:
    return next(agent for agent in env.world.agents if agent.name == "prey_0")


def _reference_choice(env: JointParallelEnv, offsets: np.ndarray, score: str, n_waypoints: int = 5) -> np.ndarray:
    """PMIC's rule written out candidate by candidate (the policy computes it vectorised)."""
    prey = _prey(env)
    others = [agent for agent in env.world.agents if agent is not prey]
    predators = [agent for agent in others if agent.adversary]
    nearest = min(predators, key=lambda p: np.linalg.norm(p.state.p_pos - prey.state.p_pos))
    best, best_score = np.zeros(2), -np.inf
    for offset in offsets:
        if score == "sum":
            points = [prey.state.p_pos + offset * (k + 1) / n_waypoints for k in range(n_waypoints)]
            blockers = others
        else:
            points = [prey.state.p_pos + offset]
            blockers = predators
        if any(np.linalg.norm(point - other.state.p_pos) < other.size + prey.size for point in points for other in blockers):
            continue
        end = prey.state.p_pos + offset
        if score == "sum":
            value = sum(np.linalg.norm(end - other.state.p_pos) for other in others if other.movable)
        else:
            value = np.linalg.norm(end - nearest.state.p_pos)
        if value > best_score:
            best, best_score = offset, value
    return best


def _env_at(positions: dict[str, tuple[float, float]]) -> JointParallelEnv:
    env = make_predator_prey(3)
    env.reset(seed=0)
    place(env, {**FAR, **positions})
    return env


def test_choice_flees_the_predators_and_skips_a_blocked_path() -> None:
    # Predators to the east; predator_2 sits on the westward path, the one with the largest summed distance.
    env = _env_at({"prey_0": (0.0, 0.0), "predator_0": (0.5, 0.0), "predator_1": (0.4, 0.3), "predator_2": (-0.36, 0.0)})
    offsets = np.array([[-0.9, 0.0], [0.0, -0.9], [0.6, 0.0], [-0.5, -0.5]])
    # Summed distances of the end points: 3.274, 3.264, 1.32, 2.84; (-0.9, 0) is blocked at its 2nd waypoint.
    choice = PMICPreyPolicy().choose(env.world, _prey(env), offsets)
    np.testing.assert_array_equal(choice, [0.0, -0.9])
    np.testing.assert_array_equal(choice, _reference_choice(env, offsets, "sum"))
    # Checking the end point only (0.54 from predator_2), the westward path wins: the check above is owed to
    # the waypoints.
    np.testing.assert_array_equal(PMICPreyPolicy(n_waypoints=1).choose(env.world, _prey(env), offsets), [-0.9, 0.0])
    np.testing.assert_array_equal(_reference_choice(env, offsets, "sum", n_waypoints=1), [-0.9, 0.0])


def test_landmarks_do_not_block_in_the_sum_rule() -> None:
    # PMIC's "sum" branch checks agents only: a landmark on the best path does not stop the prey.
    env = _env_at({"prey_0": (0.0, -0.5), "predator_0": (0.5, -0.5), "predator_1": (0.6, -0.4), "predator_2": (0.6, -0.6)})
    place(env, {"landmark 0": (-0.5, -0.5)})
    offsets = np.array([[-0.9, 0.0], [0.9, 0.0], [0.0, 0.3]])
    np.testing.assert_array_equal(PMICPreyPolicy().choose(env.world, _prey(env), offsets), [-0.9, 0.0])


def test_all_paths_blocked_gives_zero_force() -> None:
    env = _env_at({"prey_0": (0.0, 0.0), "predator_0": (0.1, 0.0), "predator_1": (0.0, 0.1), "predator_2": (-0.07, -0.07)})
    offsets = np.array([[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1]])
    for score in ("sum", "min"):
        np.testing.assert_array_equal(PMICPreyPolicy(score=score).choose(env.world, _prey(env), offsets), [0.0, 0.0])
        np.testing.assert_array_equal(_reference_choice(env, offsets, score), [0.0, 0.0])


def test_min_rule_scores_the_nearest_predator_and_checks_end_points_only() -> None:
    # predator_0 is nearest; the far pair to the south-west would dominate a summed score.
    env = _env_at({"prey_0": (0.0, 0.0), "predator_0": (0.3, 0.0), "predator_1": (-0.8, -0.8), "predator_2": (-0.9, -0.7)})
    offsets = np.array([[-0.8, 0.0], [0.0, 0.8], [-0.5, -0.5]])
    np.testing.assert_array_equal(PMICPreyPolicy(score="min").choose(env.world, _prey(env), offsets), [-0.8, 0.0])
    np.testing.assert_array_equal(PMICPreyPolicy(score="sum").choose(env.world, _prey(env), offsets), [0.0, 0.8])
    # A predator halfway along a path blocks it under "sum" only.
    place(env, {"predator_1": (-0.4, 0.0)})
    np.testing.assert_array_equal(PMICPreyPolicy(score="min").choose(env.world, _prey(env), offsets), [-0.8, 0.0])
    assert not np.array_equal(PMICPreyPolicy(score="sum").choose(env.world, _prey(env), offsets), [-0.8, 0.0])


@pytest.mark.parametrize("score", ["sum", "min"])
def test_choice_equals_the_reference_rule_on_random_states(score: str) -> None:
    rng = np.random.default_rng(7)
    env = make_predator_prey(3)
    policy = PMICPreyPolicy(score=score)
    for seed in range(20):
        env.reset(seed=seed)
        prey = _prey(env)
        # Crowd the predators around the prey so that some paths are blocked.
        for predator in env.world.agents[:3]:
            predator.state.p_pos = prey.state.p_pos + rng.uniform(-0.4, 0.4, 2)
        offsets = policy.sample_offsets()
        assert np.all(np.linalg.norm(offsets, axis=1) <= 1.0)
        np.testing.assert_array_equal(policy.choose(env.world, prey, offsets), _reference_choice(env, offsets, score))


class _FixedOffsets(PMICPreyPolicy):
    def sample_offsets(self) -> np.ndarray:
        return np.array([[-0.6, 0.3]])


@pytest.mark.parametrize("action_mode", ["force2d", "discrete"])
def test_force_is_applied_raw_not_scaled_by_accel(action_mode: str) -> None:
    env = make_predator_prey(3, prey_policy=_FixedOffsets(), action_mode=action_mode)
    env.reset(seed=0)
    place(env, {"prey_0": (0.0, 0.0), "predator_0": (0.6, 0.0), "predator_1": (0.6, 0.5), "predator_2": (0.6, -0.5), **FAR})
    prey = _prey(env)
    assert prey.accel == 4.0
    env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
    np.testing.assert_allclose(prey.action.u, [-0.6, 0.3])
    # From rest, the original MPE order gives v = F / m * dt (mass 1, dt 0.1): not 4 times that.
    np.testing.assert_allclose(prey.state.p_vel, [-0.06, 0.03])


def test_greedy_chasers_catch_the_pmic_prey_often_and_the_escape_prey_rarely() -> None:
    pmic, escape = chase("pmic", episodes=20), chase("escape", episodes=20)
    pmic_rate, pmic_force = pmic["touched_share"], pmic["prey_force_max"]
    escape_rate, escape_force = escape["touched_share"], escape["prey_force_max"]
    assert pmic_rate >= 0.30
    assert escape_rate <= pmic_rate / 4
    assert pmic_force <= 1.0
    assert escape_force == pytest.approx(4.0)  # the escape prey's unit force times accel 4


def test_default_prey_and_factory() -> None:
    env = gym.make("sb3_scic/PredatorPrey3-v0").unwrapped
    policy = env.parallel_env._world_policies[0][1]
    assert isinstance(policy, PMICPreyPolicy) and policy.score == "sum" and policy.n_candidates == 100
    assert make_prey_policy("pmic_min").score == "min"  # type: ignore[attr-defined]
    for kwargs, message in [
        ({"score": "max"}, "score"),
        ({"n_candidates": 0}, "n_candidates"),
        ({"n_waypoints": 0}, "n_waypoints"),
    ]:
        with pytest.raises(ValueError, match=message):
            PMICPreyPolicy(**kwargs)  # type: ignore[arg-type]
