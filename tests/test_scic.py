"""SCIC-MADDPG: the bonus plumbing, fresh scores, the warm-up, callbacks, saved estimators and argument checks."""

from __future__ import annotations

import dataclasses
import inspect
import math
import pathlib
from typing import Any

import numpy as np
import pytest
import torch as th
from cooperative_games import SumToTargetGame
from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

from benchmarks.scic_freshness import RecordingHook, correlation
from sb3_scic import MADDPG, SCICMADDPG, SCICRewardCallback
from sb3_scic.scic import SCIC_ARGUMENTS, SCICConfig, SCICIntrinsicReward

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


def make_model_with_hook(learn_steps: int = 60, **config: Any) -> tuple[MADDPG, SCICIntrinsicReward, CountingInfluence]:
    # The plumbing tests check exact values against a known CI: the exact scoring path scores every row.
    config = {"scoring": "exact", **config}
    hook = SCICIntrinsicReward(SCICConfig(mi_estimator="gaussian_kl", **SMALL_ESTIMATOR, **config))  # type: ignore[arg-type]
    model = MADDPG("MlpPolicy", SumToTargetGame(), intrinsic_reward=hook, **FAST)
    counter = CountingInfluence()
    assert hook.estimator is not None
    hook.estimator.influence = counter  # type: ignore[method-assign]
    model.learn(learn_steps)  # fills the buffer and runs a few updates
    return model, hook, counter


def test_bonus_is_alpha_times_row_sum_of_ci() -> None:
    model, hook, _ = make_model_with_hook(alpha=0.5, bonus_warmup_updates=0)
    batch = model.replay_buffer.sample(32)
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None
    expected = 0.5 * fake_influence(batch.observations).sum(dim=2)
    th.testing.assert_close(bonus, expected)
    # Two agents: agent 0's row holds only column 1 (weight 2), agent 1's only column 0 (weight 1).
    th.testing.assert_close(bonus[:, 0], 0.5 * 2 * batch.observations[:, 0, 0].abs())
    th.testing.assert_close(bonus[:, 1], 0.5 * 1 * batch.observations[:, 1, 0].abs())


def test_every_update_rescores_every_sampled_transition() -> None:
    model, hook, counter = make_model_with_hook(alpha=1.0, bonus_warmup_updates=0)
    assert counter.rows_scored == model._n_updates * 16  # each update scored its whole batch
    batch = model.replay_buffer.sample(16)
    before = counter.rows_scored
    hook.reward_bonus(batch, model)
    hook.reward_bonus(batch, model)  # the same transitions again: scored again, by the newer estimator
    assert counter.rows_scored - before == 32


def test_no_bonus_and_no_scoring_during_the_warm_up() -> None:
    # 60 env steps, learning_starts 40, train_freq 10: 2 updates, below the warm-up of 4 estimator updates.
    model, hook, counter = make_model_with_hook(alpha=1.0, bonus_warmup_updates=4)
    assert hook.n_estimator_updates == model._n_updates == 2
    assert counter.rows_scored == 0
    assert "train/intrinsic_bonus_agent_0" not in model.logger.name_to_value
    batch = model.replay_buffer.sample(8)
    assert hook.reward_bonus(batch, model) is None  # 3rd estimator update: still warming up
    assert hook.reward_bonus(batch, model) is not None  # 4th: the warm-up is over
    assert counter.rows_scored == 8


def test_warm_up_counts_estimator_updates_not_env_steps() -> None:
    # Two estimator steps per gradient step: the warm-up of 4 ends after the 2nd gradient step.
    model, hook, counter = make_model_with_hook(alpha=1.0, bonus_warmup_updates=4, estimator_updates_per_step=2)
    assert hook.n_estimator_updates == 4 and model._n_updates == 2
    assert counter.rows_scored == 16  # the 2nd update was scored


def test_clip() -> None:
    model, hook, _ = make_model_with_hook(alpha=1.0, bonus_warmup_updates=0, bonus_clip=1e-3)
    bonus = hook.reward_bonus(model.replay_buffer.sample(8), model)
    assert bonus is not None and float(bonus.max()) <= 1e-3 + 1e-9 and float(bonus.min()) >= 0
    assert float(bonus.max()) == pytest.approx(1e-3)  # fake CI is far larger than the clip


def test_scic_arguments_are_defined_once() -> None:
    parameters = inspect.signature(SCICMADDPG).parameters
    assert set(SCIC_ARGUMENTS) <= set(parameters) and "intrinsic_reward" not in parameters
    assert set(inspect.signature(MADDPG).parameters) - {"intrinsic_reward"} <= set(parameters)
    for name in SCIC_ARGUMENTS:
        assert parameters[name].default == getattr(SCICConfig(), name), name
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=0.2, mi_estimator="gaussian_kl", _init_setup_model=False)
    assert model.scic == dataclasses.replace(SCICConfig(), alpha=0.2, mi_estimator="gaussian_kl")
    via_config = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", scic=model.scic, _init_setup_model=False)
    assert via_config.scic is model.scic


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(alph=0.1), r"unknown argument\(s\) \['alph'\]"),
        (dict(n_samples=64.0), "n_samples must be an integer"),
        (dict(alpha=math.nan), "alpha must be a finite number"),
        (dict(alpha=-1.0), r"alpha must be a finite number in \[0.0, inf\), got -1.0"),
        (dict(bonus_clip=0.0), r"bonus_clip must be a finite number in \(0.0, inf\), got 0.0"),
        (dict(mi_estimator="mutual"), "mi_estimator must be one of"),
        (dict(intervention="none"), "intervention must be one of"),
        (dict(bonus_warmup_updates=-1), "bonus_warmup_updates must be >= 0, got -1"),
        (dict(behaviour_context="no"), "behaviour_context must be True or False"),
        (dict(scic=SCICConfig(), alpha=0.1), "either as scic=SCICConfig"),
    ],
)
def test_bad_scic_arguments_are_named(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **kwargs)
    if "scic" not in kwargs:
        with pytest.raises(ValueError, match=match):
            SCICRewardCallback(**kwargs)


def test_a_scic_run_logs_its_estimates() -> None:
    # Whether the bonus changes training, and alpha = 0 does not, is tested for every method in test_algorithms.py.
    scic = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=1.0, bonus_warmup_updates=3, **SMALL_ESTIMATOR, **FAST)
    scic.learn(200)
    values = scic.logger.name_to_value
    for key in ("scic/ci_mean", "scic/significant_share", "scic/forward_model_nll", "scic/mine_bound", "scic/ci_0_1"):
        assert np.isfinite(values[key]), key
    # Unclipped per-state estimates: a batch's mean bonus can be slightly negative, but it is computed.
    assert np.isfinite(values["train/intrinsic_bonus_agent_0"]) and values["train/intrinsic_bonus_agent_0"] != 0
    assert values["scic/bonus_active"] == 1.0


def test_callback_attaches_and_detaches() -> None:
    callback = SCICRewardCallback(alpha=0.1, mi_estimator="gaussian_kl", bonus_warmup_updates=2, **SMALL_ESTIMATOR)
    model = MADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **FAST)
    model.learn(100, callback=callback)
    assert model.intrinsic_reward is None  # plain MADDPG again after learn()
    assert callback.hook.n_estimator_updates == model._n_updates > 0
    assert "train/intrinsic_bonus_agent_2" in model.logger.name_to_value
    with pytest.raises(ValueError, match="already has an intrinsic reward"):
        SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", **SMALL_ESTIMATOR, **FAST).learn(20, callback=SCICRewardCallback())


@pytest.mark.parametrize("mi_estimator", ["mine", "gaussian_kl"])
def test_a_loaded_estimator_scores_as_the_saved_one_and_its_warm_up_goes_on(mi_estimator: str, tmp_path: pathlib.Path) -> None:
    # That every saved state is restored exactly is tested for every method in test_algorithms.py.
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", alpha=0.05, mi_estimator=mi_estimator,
                       bonus_warmup_updates=7, **SMALL_ESTIMATOR, **FAST)
    model.learn(100)
    model.save(tmp_path / "scic.zip")
    loaded = SCICMADDPG.load(tmp_path / "scic.zip", env=model.get_env())
    # The warm-up goes on from where it was (6 updates so far), not from 0.
    assert loaded.intrinsic_reward.n_estimator_updates == model.intrinsic_reward.n_estimator_updates == 6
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
    assert loaded.num_timesteps == 150 and loaded.intrinsic_reward.n_estimator_updates == 11
    assert loaded.logger.name_to_value["scic/bonus_active"] == 1.0


def test_a_saved_estimator_without_a_part_of_the_models_is_refused_with_its_name(tmp_path: pathlib.Path) -> None:
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", bonus_warmup_updates=7, **SMALL_ESTIMATOR, **FAST)
    model.learn(60)
    model.save(tmp_path / "scic.zip")
    data, params, variables = load_from_zip_file(tmp_path / "scic.zip")
    estimator = params["intrinsic_reward.estimator"]
    stripped = [key for key in estimator if key.startswith("statistics_network.residual_layer.")]
    assert stripped  # the default estimator has the statistics networks' residual layer
    for key in stripped:
        del estimator[key]
    save_to_zip_file(tmp_path / "stripped.zip", data=data, params=params, pytorch_variables=variables)
    named = r"intrinsic_reward\.estimator lacks \['statistics_network\.residual_layer\.weight'\]"
    with pytest.raises(ValueError, match=named):
        SCICMADDPG.load(tmp_path / "stripped.zip")
    SCICMADDPG.load(tmp_path / "scic.zip")  # the file as saved loads

# --- the freshness contract ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mi_estimator", "scoring"),
    [
        ("mine", "exact"),
        ("gaussian_kl", "exact"),
        ("mine", "amortized"),
        pytest.param("gaussian_kl", "amortized", marks=pytest.mark.slow),
    ],
)
def test_bonus_is_the_current_estimators_influence_during_training(mi_estimator: str, scoring: str) -> None:
    """
    Contract: at any update the bonus agrees with alpha times the row sums of a full Monte-Carlo
    ``estimator.influence`` on that batch (with the estimator as it was at that update) as closely as
    two independent Monte-Carlo evaluations agree with each other. A score kept from update 5 and used at
    update 40 fails it (gaussian_kl: correlation -0.22 against 0.71 between two evaluations, mean 25 %
    below the current one); for MINE, whose early estimates are mostly unclipped noise around 0, the mean is
    compared within that noise.
    The amortised path is checked while the estimator still moves fast (its CI grows by a third between
    the two checks), where a network lagging behind it would fail first; by the second check it must be
    the network, not the exact fallback, that gives the bonus.
    """
    if scoring == "exact":
        first, last, learning_starts, batch_size = 5, 40, 300, 64
    else:
        first, last, learning_starts, batch_size = 300, 450, 1000, 256
    # gaussian_kl's two evaluations agree almost exactly (0.97), so its network must track the scores closely to
    # be validated; the scores drift at every update, and a memory of 1024 states (about 85 updates) lagged: at
    # update 450 it was just short (exact fallback). The default memory of 512 states is validated.
    config = SCICConfig(alpha=0.5, mi_estimator=mi_estimator, bonus_warmup_updates=first, scoring=scoring)
    hook = RecordingHook(config, {first, last})
    model = MADDPG("MlpPolicy", "sb3_scic/PredatorPrey3-v0", intrinsic_reward=hook, learning_starts=learning_starts,
                   batch_size=batch_size, train_freq=5, seed=0)
    model.learn(learning_starts + 5 * last)
    assert hook.records[last]["scoring"] == scoring
    assert hook.n_estimator_updates == last and set(hook.records) == {first, last}
    state_first, state_last = hook.records[first]["state"], hook.records[last]["state"]
    changed = [k for k in state_first if not th.equal(state_first[k], state_last[k])]
    assert len(changed) > 0.5 * len(state_first)  # the estimator moved in between
    estimator = hook.estimator
    assert estimator is not None
    for update, record in hook.records.items():
        estimator.load_state_dict(record["state"])
        bonus = record["bonus"]
        # Several independent evaluations, so that the agreement between two of them is itself well
        # measured where CI is mostly Monte-Carlo noise (MINE early in training).
        references = [0.5 * estimator.influence(record["observations"]).sum(dim=2) for _ in range(6)]
        assert not th.equal(references[0], references[1])
        between = np.mean([correlation(a, b) for k, a in enumerate(references) for b in references[k + 1 :]])
        with_bonus = np.mean([correlation(bonus, reference) for reference in references])
        assert with_bonus >= between - 0.1, (update, with_bonus, between)
        reference_means = th.stack([reference.mean() for reference in references])
        reference_mean = float(reference_means.mean())
        # Within 20 %; where the estimates are unclipped noise around 0 (MINE early on), within the Monte-Carlo
        # noise of one evaluation's mean (4 standard deviations of the evaluations' means) instead.
        noise = 4 * float(reference_means.std())
        assert abs(float(bonus.mean()) - reference_mean) <= 0.2 * abs(reference_mean) + noise, update
