"""
What every algorithm of ``sb3_scic.algorithms.ALGORITHMS`` must do: run, save and load exactly, update its
target networks by Polyak averaging with weight tau, and, for a method with a bonus, train exactly as MADDPG
when the bonus is off and otherwise not (sb3-contrib's tests/test_save_load.py pattern: a method added to
the table is covered by adding its case to ``CASES``).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from cooperative_games import MatchingGame, SumToTargetGame
from stable_baselines3.common.env_util import make_vec_env

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.maddpg import MADDPG

FAST: dict[str, Any] = {"learning_starts": 16, "batch_size": 8, "train_freq": 8, "buffer_size": 200, "seed": 0}
NAMES = sorted(ALGORITHMS)


@dataclasses.dataclass(frozen=True)
class MethodCase:
    """
    How the tests below run one algorithm.

    :param arguments: its own arguments for a short run that exercises its hook (small models, an early
        bonus), each away from its default so that a load that dropped one would show
    :param bonus_off: the arguments that switch its bonus off
    :param trains_without_bonus: a key its hook logs when its models train with the bonus off (``None``: they
        do not train then)
    """

    arguments: dict[str, Any] = dataclasses.field(default_factory=dict)
    bonus_off: dict[str, Any] = dataclasses.field(default_factory=dict)
    trains_without_bonus: str | None = None


CASES: dict[str, MethodCase] = {
    "maddpg": MethodCase(),
    "scic_maddpg": MethodCase(
        dict(
            alpha=0.05,
            n_samples=8,
            bonus_warmup_updates=3,
            estimator_kwargs=dict(forward_model_net_arch=(16,), statistics_net_arch=(16,)),
        ),
        dict(alpha=0.0),
        "scic/forward_model_nll",
    ),
    "si_maddpg": MethodCase(dict(alpha=0.05, n_samples=8, moa_net_arch=[16]), dict(alpha=0.0), "si/moa_nll"),
    "pmic_maddpg": MethodCase(dict(c_max=0.02, dual_buffer_capacity=50, min_superior=10), dict(c_max=0.0, c_min=0.0)),
}
WITH_BONUS = [name for name in NAMES if CASES[name].bonus_off]
# Episodes of several steps: SI's model of other agents learns from the next action within an episode, PMIC
# sorts whole episodes. FAST's learning_starts is a whole number of them, so that PMIC's first update
# finds the buffer at an episode's start.
HORIZON = 4
ENVS = {"box": lambda: SumToTargetGame(horizon=HORIZON), "discrete": lambda: MatchingGame(horizon=HORIZON)}


def saved_state(model: MADDPG) -> dict[str, Any]:
    """Every state dict and tensor the model saves (policy, optimizers and, for intrinsic methods, their modules)."""
    names, variables = model._get_torch_save_params()
    states = {}
    for name in [*names, *variables]:
        obj: Any = model
        for part in name.split("."):
            obj = getattr(obj, part)
        states[name] = obj if isinstance(obj, th.Tensor) else obj.state_dict()
    return states


def hook_state(model: MADDPG) -> dict[str, Any]:
    """
    Every tensor, module and optimizer the model's hook holds, and every optimizer its modules hold: what a
    round trip must restore, whether or not ``_get_torch_save_params`` lists it.
    """
    hook = model.intrinsic_reward
    held = {f"hook.{name}": value for name, value in vars(hook).items()} if hook is not None else {}
    for name, value in list(held.items()):
        if isinstance(value, th.nn.Module):
            held.update({f"{name}.{k}": v for k, v in vars(value).items() if isinstance(v, th.optim.Optimizer)})
    return {
        name: value if isinstance(value, th.Tensor) else value.state_dict()
        for name, value in held.items()
        if isinstance(value, (th.Tensor, th.nn.Module, th.optim.Optimizer))
    }


def own_arguments(model: MADDPG) -> dict[str, Any]:
    """The values of the method's own arguments that the model keeps (SCIC keeps them in one config, ``scic``)."""
    names = getattr(model, "hook_arguments", {})
    return {name: getattr(model, name) for name in names if hasattr(model, name)}


def assert_same_state(a: Any, b: Any, where: str) -> None:
    if isinstance(a, th.Tensor):
        assert th.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same_state(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_state(x, y, f"{where}[{k}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("name", NAMES)
def test_runs_with_two_envs(name: str) -> None:
    model = ALGORITHMS[name]("MlpPolicy", make_vec_env(SumToTargetGame, n_envs=2, seed=0), **FAST)
    before = [p.detach().clone() for p in model.policy.actor.parameters()]
    model.learn(48)
    assert model.num_timesteps == 48
    # 16 warm-up steps; rollouts of 8 steps on 2 envs (16 transitions) each end with one gradient step.
    assert model._n_updates == 2
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.actor.parameters(), strict=True))
    actions, _ = model.predict(np.zeros((2, 2), dtype=np.float32), deterministic=True)
    assert actions.shape == (2, 1)


def test_every_algorithm_has_a_case() -> None:
    assert sorted(CASES) == NAMES


@pytest.mark.parametrize("kind", sorted(ENVS))
@pytest.mark.parametrize("name", NAMES)
def test_save_load_restores_every_saved_state(name: str, kind: str, tmp_path: pathlib.Path) -> None:
    algo = ALGORITHMS[name]
    model = algo("MlpPolicy", ENVS[kind](), **FAST, **CASES[name].arguments)
    # Past the first 100 insertions, the block SCIC's forward models may hold out whole for validation.
    model.learn(120)
    model.save(tmp_path / "model")  # .zip added as SB3 does
    loaded = algo.load(tmp_path / "model.zip", env=ENVS[kind]())
    assert type(loaded) is algo
    assert own_arguments(loaded) == own_arguments(model)
    assert bool(own_arguments(model)) == (name != "maddpg")
    state, restored = {**saved_state(model), **hook_state(model)}, {**saved_state(loaded), **hook_state(loaded)}
    assert state.keys() == restored.keys()
    for key, value in state.items():
        assert_same_state(value, restored[key], key)
        if "optimizer" in key:
            assert value["state"], f"{key} never stepped: the round trip would compare initial states"
    obs = np.random.default_rng(0).normal(size=(5, *model.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert (loaded.num_timesteps, loaded._n_updates) == (model.num_timesteps, model._n_updates)
    loaded.learn(16, reset_num_timesteps=False)
    assert loaded._n_updates == model._n_updates + 2


def learned(name: str, env: gym.Env, **arguments: Any) -> MADDPG:
    model = ALGORITHMS[name]("MlpPolicy", env, **FAST, **arguments)
    model.learn(200)
    return model


@pytest.mark.parametrize("name", WITH_BONUS)
def test_without_its_bonus_a_method_trains_exactly_as_maddpg(name: str) -> None:
    plain = learned("maddpg", SumToTargetGame(horizon=HORIZON))
    case = CASES[name]
    model = learned(name, SumToTargetGame(horizon=HORIZON), **{**case.arguments, **case.bonus_off})
    assert model._n_updates == plain._n_updates > 0
    for (key, a), b in zip(plain.policy.state_dict().items(), model.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), key
    assert "train/intrinsic_bonus_agent_0" not in model.logger.name_to_value
    if case.trains_without_bonus is not None:  # the hook's own models trained meanwhile
        assert case.trains_without_bonus in model.logger.name_to_value


@pytest.mark.parametrize("name", WITH_BONUS)
def test_the_bonus_changes_training(name: str) -> None:
    plain = learned("maddpg", SumToTargetGame(horizon=HORIZON))
    model = learned(name, SumToTargetGame(horizon=HORIZON), **CASES[name].arguments)
    pairs = zip(plain.policy.critic.parameters(), model.policy.critic.parameters(), strict=True)
    assert not all(th.equal(a, b) for a, b in pairs)
    bonus = model.logger.name_to_value["train/intrinsic_bonus_agent_0"]
    assert np.isfinite(bonus) and bonus != 0


@pytest.mark.parametrize("name", NAMES)
def test_one_update_moves_the_targets_by_exactly_tau(name: str) -> None:
    tau = 0.3  # far from 1 - tau, so swapping the two would show
    model = ALGORITHMS[name]("MlpPolicy", SumToTargetGame(), **{**FAST, "tau": tau})
    model.learn(16)  # fills the buffer, no update yet
    assert model._n_updates == 0
    with th.no_grad():  # targets distinct from the online networks
        for p in [*model.policy.actor_target.parameters(), *model.policy.critic_target.parameters()]:
            p.add_(th.randn_like(p))
    old_targets = {k: v.clone() for k, v in model.policy.state_dict().items() if "_target." in k}
    model.train(gradient_steps=1, batch_size=8)
    state = model.policy.state_dict()
    assert {k.split(".")[0] for k in old_targets} == {"actor_target", "critic_target"}
    for key, old in old_targets.items():
        online = state[key.replace("_target.", ".", 1)]
        expected = (1 - tau) * old + tau * online
        th.testing.assert_close(state[key], expected, rtol=1e-6, atol=1e-6, msg=key)


class DistinctRewardGame(SumToTargetGame):
    """SumToTargetGame whose two agents get different rewards, each a known function of the observation."""

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        target = self._target  # what the observation of this step showed
        obs, _, terminated, truncated, _ = super().step(action)
        rewards = np.array([target, 1.0 - 2.0 * target], dtype=np.float32)
        return obs, float(rewards.mean()), terminated, truncated, {"agent_rewards": rewards}


def test_per_agent_rewards_keep_their_order_through_the_buffer_and_its_file(tmp_path: pathlib.Path) -> None:
    model = MADDPG("MlpPolicy", DistinctRewardGame(), **{**FAST, "learning_starts": 100})
    model.learn(50)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = MADDPG("MlpPolicy", DistinctRewardGame(), **FAST)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    batch = other.replay_buffer.sample(64)
    target = batch.observations[:, 0, 0]
    th.testing.assert_close(batch.rewards[:, 0], target)
    th.testing.assert_close(batch.rewards[:, 1], 1.0 - 2.0 * target)
