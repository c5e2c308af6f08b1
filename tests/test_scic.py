"""SCIC-MADDPG: the bonus plumbing, the score cache, alpha = 0, callbacks and saved estimators."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import torch as th
from cooperative_games import SumToTargetGame

from sb3_scic import MADDPG, SCICMADDPG, SCICRewardCallback
from sb3_scic.intrinsic import SCICIntrinsicReward

FAST = dict(learning_starts=40, batch_size=16, train_freq=10, seed=3)
SMALL_ESTIMATOR = dict(n_samples=8, estimator_kwargs=dict(forward_model_net_arch=(16,), statistics_net_arch=(16,)))


def fake_influence(obs: th.Tensor, action_pool: th.Tensor | None = None) -> th.Tensor:
    """A known CI matrix: ci[b, i, j] = (j + 1) * |obs[b, i, 0]|, zero diagonal."""
    n = obs.shape[1]
    ci = obs[:, :, :1].abs() * th.arange(1, n + 1, dtype=th.float32).view(1, 1, n)
    return ci * (1 - th.eye(n))


class CountingInfluence:
    def __init__(self) -> None:
        self.rows_scored = 0

    def __call__(self, obs: th.Tensor, action_pool: th.Tensor | None = None) -> th.Tensor:
        self.rows_scored += obs.shape[0]
        return fake_influence(obs, action_pool)


def make_model_with_hook(**hook_kwargs: object) -> tuple[MADDPG, SCICIntrinsicReward, CountingInfluence]:
    hook = SCICIntrinsicReward(estimator="gaussian_kl", **SMALL_ESTIMATOR, **hook_kwargs)  # type: ignore[arg-type]
    model = MADDPG("MlpPolicy", SumToTargetGame(), intrinsic_reward=hook, **FAST)
    counter = CountingInfluence()
    assert hook.estimator is not None
    hook.estimator.influence = counter  # type: ignore[method-assign]
    model.learn(60)  # fills the buffer and runs a few updates
    return model, hook, counter


def test_bonus_is_alpha_times_row_sum_of_ci() -> None:
    model, hook, _ = make_model_with_hook(alpha=0.5, max_staleness=0)
    batch = model.replay_buffer.sample(32)
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None
    expected = 0.5 * fake_influence(batch.observations).sum(dim=2)
    th.testing.assert_close(bonus, expected)
    # Two agents: agent 0's row holds only column 1 (weight 2), agent 1's only column 0 (weight 1).
    th.testing.assert_close(bonus[:, 0], 0.5 * 2 * batch.observations[:, 0, 0].abs())
    th.testing.assert_close(bonus[:, 1], 0.5 * 1 * batch.observations[:, 1, 0].abs())


def test_cache_reuses_fresh_scores_and_rescores_stale_ones() -> None:
    model, hook, counter = make_model_with_hook(alpha=1.0, max_staleness=5)
    batch = model.replay_buffer.sample(16)
    hook.reward_bonus(batch, model)
    scored = counter.rows_scored
    hook.reward_bonus(batch, model)  # same slots, one update later: all fresh
    assert counter.rows_scored == scored
    for _ in range(5):
        hook.reward_bonus(batch, model)
    # Now older than max_staleness: the stale part is rescored (each unique slot at most once per call).
    assert counter.rows_scored > scored
    # A slot overwritten by the ring buffer is rescored even if its score is fresh.
    assert hook.cache is not None
    slots = batch.indices.numpy()
    model.replay_buffer.insertion_index[slots[0] // model.replay_buffer.n_envs] += 1_000
    before = counter.rows_scored
    hook.reward_bonus(batch, model)
    assert counter.rows_scored - before >= 1


def test_staleness_zero_rescores_every_transition() -> None:
    model, hook, counter = make_model_with_hook(alpha=1.0, max_staleness=0)
    batch = model.replay_buffer.sample(16)
    before = counter.rows_scored
    hook.reward_bonus(batch, model)
    hook.reward_bonus(batch, model)
    assert counter.rows_scored - before == 32


def test_warmup_and_clip() -> None:
    model, hook, _ = make_model_with_hook(alpha=1.0, max_staleness=0, bonus_warmup_steps=10_000)
    batch = model.replay_buffer.sample(8)
    assert hook.reward_bonus(batch, model) is None  # still warming up
    hook.bonus_warmup_steps, hook.bonus_clip = 0, 1e-3
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None and float(bonus.max()) <= 1e-3 + 1e-9 and float(bonus.min()) >= 0


def test_alpha_zero_is_exactly_maddpg() -> None:
    plain = MADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **FAST)
    plain.learn(200)
    scic = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=0.0, **SMALL_ESTIMATOR, **FAST)
    scic.learn(200)
    assert scic._n_updates == plain._n_updates > 0
    for a, b in zip(plain.policy.parameters(), scic.policy.parameters(), strict=True):
        assert th.equal(a, b)
    # The estimator did train meanwhile.
    assert "scic/forward_model_nll" in scic.logger.name_to_value


def test_nonzero_alpha_changes_training() -> None:
    plain = MADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **FAST)
    plain.learn(200)
    scic = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=1.0, **SMALL_ESTIMATOR, **FAST)
    scic.learn(200)
    pairs = zip(plain.policy.critic.parameters(), scic.policy.critic.parameters(), strict=True)
    assert not all(th.equal(a, b) for a, b in pairs)
    values = scic.logger.name_to_value
    for key in ("scic/ci_mean", "scic/significant_share", "scic/forward_model_nll", "scic/mine_bound", "scic/ci_0_1"):
        assert np.isfinite(values[key]), key
    assert values["train/intrinsic_bonus_agent_0"] >= 0


def test_callback_attaches_and_detaches() -> None:
    callback = SCICRewardCallback(alpha=0.1, estimator="gaussian_kl", **SMALL_ESTIMATOR)
    model = MADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **FAST)
    model.learn(100, callback=callback)
    assert model.intrinsic_reward is None  # plain MADDPG again after learn()
    assert callback.hook.n_estimator_updates == model._n_updates > 0
    assert "train/intrinsic_bonus_agent_2" in model.logger.name_to_value
    with pytest.raises(ValueError, match="already has an intrinsic reward"):
        SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **SMALL_ESTIMATOR, **FAST).learn(20, callback=SCICRewardCallback())


@pytest.mark.parametrize("estimator", ["mine", "gaussian_kl"])
def test_zip_round_trip_restores_the_estimator(estimator: str, tmp_path: pathlib.Path) -> None:
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=0.05, estimator=estimator, max_staleness=7,
                       **SMALL_ESTIMATOR, **FAST)
    model.learn(100)
    model.save(tmp_path / "scic.zip")
    loaded = SCICMADDPG.load(tmp_path / "scic.zip", env=model.get_env())
    assert (loaded.alpha, loaded.estimator, loaded.max_staleness, loaded.n_samples) == (0.05, estimator, 7, 8)
    saved_state = model.intrinsic_reward.estimator.state_dict()  # type: ignore[union-attr]
    restored_state = loaded.intrinsic_reward.estimator.state_dict()  # type: ignore[union-attr]
    assert saved_state.keys() == restored_state.keys()
    for key, value in saved_state.items():
        assert th.equal(value, restored_state[key]), key
    opt_a = model.intrinsic_reward.estimator.forward_model_optimizer.state_dict()  # type: ignore[union-attr]
    opt_b = loaded.intrinsic_reward.estimator.forward_model_optimizer.state_dict()  # type: ignore[union-attr]
    for k, state in opt_a["state"].items():
        assert th.equal(state["exp_avg_sq"], opt_b["state"][k]["exp_avg_sq"])
    # Same CI on the same batch once both sample the same candidate actions.
    obs = model.replay_buffer.sample(16).observations
    cis = []
    for m in (model, loaded):
        est = m.intrinsic_reward.estimator
        assert est is not None
        est._generator = None  # restart the candidate-sampling stream from the seed
        cis.append(est.influence(obs))
    th.testing.assert_close(cis[0], cis[1], rtol=0, atol=0)
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 150 and loaded.intrinsic_reward.n_estimator_updates > 0
