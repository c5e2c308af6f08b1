"""SCIC's bonus accounting: the bonus next to the extrinsic reward, and the CI inside / outside the view."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_scic  # noqa: F401 (registers the tasks)
from sb3_scic import SCICMADDPG
from sb3_scic.scic.bonus_accounting import BonusAccounting, ViewGeometry, account_batch, inside_view


def observations_at(positions: list[list[tuple[float, float]]], obs_dim: int = 16) -> th.Tensor:
    """Joint observations whose own-position slots (MPE layout ``[vel, pos, ...]``) hold the given positions."""
    obs = th.zeros(len(positions), len(positions[0]), obs_dim)
    obs[:, :, 2:4] = th.tensor(positions)
    return obs


def test_inside_view_is_the_scenarios_rule() -> None:
    # Agent 1 exactly at the radius from agent 0 (seen: <=), agent 2 just beyond it.
    obs = observations_at([[(0.5, 0.0), (0.75, 0.0), (0.5, 0.2500001)]])
    inside = inside_view(obs, ViewGeometry(0.25))[0]
    assert inside[0, 1] and inside[1, 0]
    assert not inside[0, 2] and not inside[2, 0] and not inside[1, 2]


def test_batch_account_equals_a_hand_computation() -> None:
    obs = observations_at([[(0.0, 0.0), (0.1, 0.0), (0.9, 0.0)], [(0.0, 0.0), (0.5, 0.0), (0.0, 0.2)]])
    ci = th.tensor(
        [
            [[0.0, 0.3, 0.1], [0.2, 0.0, 0.05], [0.4, 0.6, 0.0]],
            [[0.0, 0.7, 0.8], [0.9, 0.0, 0.01], [0.02, 0.03, 0.0]],
        ]
    )
    alpha = 0.5
    bonus = alpha * ci.sum(dim=2)
    rewards = th.tensor([[1.0, 1.0, 1.0], [-2.0, 0.0, 4.0]])
    account = account_batch(bonus, rewards, ci, obs, ViewGeometry(0.25))
    # Inside pairs (distance <= 0.25): batch 0: (0,1), (1,0); batch 1: (0,2), (2,0).
    inside = [0.3, 0.2, 0.8, 0.02]
    outside = [0.1, 0.05, 0.4, 0.6, 0.7, 0.9, 0.01, 0.03]
    assert account.bonus_per_step == pytest.approx(alpha * float(ci.sum()) / 6)
    assert account.extrinsic_per_step == pytest.approx(5.0 / 6)
    assert account.bonus_to_extrinsic == pytest.approx(account.bonus_per_step / (5.0 / 6))
    assert account.ci_inside_view == pytest.approx(np.mean(inside))
    assert account.ci_outside_view == pytest.approx(np.mean(outside))
    assert (account.n_inside, account.n_outside) == (4, 8)

    without_view = account_batch(bonus, rewards, ci, obs, None)
    assert math.isnan(without_view.ci_inside_view) and without_view.n_inside == 0
    assert without_view.bonus_per_step == pytest.approx(account.bonus_per_step)


def test_interval_weights_batches_and_pairs() -> None:
    accounting = BonusAccounting()
    assert math.isnan(accounting.pop_interval()["bonus_per_step"])
    obs = observations_at([[(0.0, 0.0), (0.1, 0.0)]])
    ci = th.tensor([[[0.0, 1.0], [3.0, 0.0]]])
    accounting.add(account_batch(th.tensor([[0.1, 0.3]]), th.tensor([[1.0, 1.0]]), ci, obs, ViewGeometry(0.25)))
    far = observations_at([[(0.0, 0.0), (0.9, 0.0)]])
    accounting.add(account_batch(th.tensor([[0.0, 0.0]]), th.tensor([[-3.0, -3.0]]), ci, far, ViewGeometry(0.25)))
    row = accounting.pop_interval()
    assert row["updates"] == 2
    assert row["bonus_per_step"] == pytest.approx(0.1)
    assert row["extrinsic_per_step"] == pytest.approx(-1.0)
    assert row["bonus_to_extrinsic"] == pytest.approx(0.2 / 4.0)  # sum of bonuses over sum of |extrinsic|
    assert row["ci_inside_view"] == pytest.approx(2.0) and row["ci_outside_view"] == pytest.approx(2.0)
    assert accounting.pop_interval()["updates"] == 0  # a new interval


def test_scic_logs_its_bonus_and_the_view_split() -> None:
    env = gym.make("sb3_scic/PredatorPrey3-v0")
    model = SCICMADDPG(
        "MlpPolicy", env, batch_size=64, learning_starts=100, bonus_warmup_updates=2, amortized_lead_updates=1,
        train_freq=25, seed=0, alpha=0.5,
    )  # fmt: skip
    model.learn(300)
    hook = model.intrinsic_reward
    assert hook.view_geometry(model) == ViewGeometry(0.25)
    batch = model.replay_buffer.sample(64)
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None
    logged = model.logger.name_to_value
    assert logged["scic/bonus_per_step"] == pytest.approx(float(bonus.mean()), rel=1e-5)
    assert logged["scic/extrinsic_per_step"] == pytest.approx(float(batch.rewards.mean()), rel=1e-5)
    extrinsic = abs(float(batch.rewards.mean()))
    if extrinsic == 0:  # no capture in the batch
        assert math.isnan(logged["scic/bonus_to_extrinsic"])
    else:
        assert logged["scic/bonus_to_extrinsic"] == pytest.approx(float(bonus.mean()) / extrinsic, rel=1e-5)
    assert {"scic/ci_inside_view", "scic/ci_outside_view"} <= set(logged)
    assert hook.accounting.updates > 0
    line = SCICMADDPG("MlpPolicy", gym.make("sb3_scic/Line3-v0"), learning_starts=10, seed=0)
    assert line.intrinsic_reward.view_geometry(line) is None
