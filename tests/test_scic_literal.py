"""The "literal" estimator preset of SCIC: the paper's method section as written, next to the default "faithful"."""

from __future__ import annotations

import dataclasses
import inspect
import pathlib
from typing import Any

import numpy as np
import pytest
import torch as th

from sb3_scic import SCICMADDPG, SCICRewardCallback
from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.amortized import AmortizedInfluence
from sb3_scic.scic import ESTIMATOR_PRESETS, SCICConfig

ENV = "sb3_scic/PredatorPrey3-v0"
FAST = dict(learning_starts=100, batch_size=32, train_freq=25, seed=5, device="cpu")
SMALL = dict(n_samples=8, estimator_kwargs=dict(forward_model_net_arch=(16,), statistics_net_arch=(16,)))
# Bonus from the 5th estimator update, the amortised network trained from the 3rd.
WARM = dict(bonus_warmup_updates=5, amortized_lead_updates=2)
# What the literal preset changes in the estimator's constructor arguments, and to what.
LITERAL_SWITCHES = {
    "point_mass_at_zero": False,
    "forward_model_weight_decay": 0.0,
    "heldout_fraction": 0.0,
    "statistics_residual_features": False,
    "clip_at_zero": True,
    "context_dim": 0,
}


def make_model(**kwargs: Any) -> SCICMADDPG:
    return SCICMADDPG("MlpPolicy", ENV, **{**FAST, **SMALL, **WARM, **kwargs})


def parameters_of(model: SCICMADDPG) -> dict[str, th.Tensor]:
    """Every network weight and buffer of the model: policy, estimator and amortised network."""
    hook = model.intrinsic_reward
    assert hook.estimator is not None
    state = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    state.update({f"estimator.{k}": v for k, v in hook.estimator.state_dict().items()})
    if hook.amortizer is not None:
        state.update({f"amortizer.{k}": v for k, v in hook.amortizer.state_dict().items()})
    return state


def test_literal_switches_exactly_the_documented_options() -> None:
    faithful, literal = make_model(), make_model(estimator_preset="literal")
    faithful_arguments = faithful.intrinsic_reward.estimator_arguments(faithful)
    literal_arguments = literal.intrinsic_reward.estimator_arguments(literal)
    assert faithful_arguments.keys() == literal_arguments.keys()
    differing = {key for key in faithful_arguments if faithful_arguments[key] != literal_arguments[key]}
    assert differing == set(LITERAL_SWITCHES)
    assert {key: literal_arguments[key] for key in differing} == LITERAL_SWITCHES
    # The faithful values are the estimator's own defaults (and SCIC's behaviour context of 1).
    defaults = inspect.signature(CausalInfluenceEstimator).parameters
    assert {key: faithful_arguments[key] for key in differing} == {
        **{key: defaults[key].default for key in differing if key != "context_dim"},
        "context_dim": 1,
    }
    # The built estimators carry them.
    estimator = literal.intrinsic_reward.estimator
    assert estimator is not None and faithful.intrinsic_reward.estimator is not None
    assert estimator.forward_model.point_mass_at_zero is False
    assert estimator.forward_model_weight_decay == 0.0 and estimator.action_validation is None
    assert estimator.statistics_network is not None and estimator.statistics_network.residual_layer is None
    assert estimator.clip_at_zero is True and estimator.forward_model.context_dim == 0
    assert faithful.intrinsic_reward.estimator.action_validation is not None
    # Nothing else of SCIC's configuration differs (amortised scoring, batch sizes, warm-up, ...).
    assert dataclasses.replace(literal.scic, estimator_preset="faithful") == faithful.scic
    assert literal.scic.scoring == "amortized" and literal.intrinsic_reward.amortizer is not None
    assert (literal.batch_size, literal.learning_starts) == (faithful.batch_size, faithful.learning_starts)


def test_every_preset_sets_the_same_switches() -> None:
    switched = {name: set(preset.estimator_kwargs) for name, preset in ESTIMATOR_PRESETS.items()}
    assert switched == {
        "faithful": set(LITERAL_SWITCHES) - {"context_dim"},
        "literal": set(LITERAL_SWITCHES) - {"context_dim"},
    }
    assert (ESTIMATOR_PRESETS["faithful"].behaviour_context, ESTIMATOR_PRESETS["literal"].behaviour_context) == (True, False)


def test_faithful_builds_the_estimator_scic_builds_without_presets() -> None:
    models = [make_model(), make_model(estimator_preset="faithful")]
    assert models[0].scic.estimator_preset == "faithful"
    arguments = [model.intrinsic_reward.estimator_arguments(model) for model in models]
    assert arguments[0] == arguments[1]
    # SCIC's batch sizes and the age as context, everything else the estimator's defaults.
    estimator = models[0].intrinsic_reward.estimator
    assert estimator is not None
    spec = models[0].spec
    reference = CausalInfluenceEstimator(
        spec.n_agents,
        spec.obs_dim,
        spec.action_dim,
        n_samples=8,
        action_type="box",
        seed=5,
        device="cpu",
        forward_model_batch_size=256,
        mine_batch_size=16,
        context_dim=1,
        **SMALL["estimator_kwargs"],  # type: ignore[arg-type]
    )
    for key, value in reference.state_dict().items():
        assert th.equal(value, estimator.state_dict()[key]), key
    obs = th.randn(6, spec.n_agents, spec.obs_dim, generator=th.Generator().manual_seed(0))
    assert th.equal(reference.influence(obs), estimator.influence(obs))


@pytest.mark.parametrize("scoring", ["exact", "amortized"])
def test_faithful_is_the_default_bit_for_bit(scoring: str) -> None:
    runs = []
    for preset in ({}, {"estimator_preset": "faithful"}):
        # Built and trained one after the other: each model seeds the global generator when it is built.
        model = make_model(scoring=scoring, **preset)
        model.learn(400)
        assert model.intrinsic_reward.bonus_active and model._n_updates == 12
        batch = model.replay_buffer._get_samples(np.arange(64))
        bonus = model.intrinsic_reward.reward_bonus(batch, model)
        assert bonus is not None
        runs.append({**parameters_of(model), "observations": batch.observations, "bonus": bonus})
    assert runs[0].keys() == runs[1].keys()
    for key in runs[0]:
        assert th.equal(runs[0][key], runs[1][key]), key


@pytest.mark.parametrize("scoring", ["exact", "amortized"])
def test_literal_per_state_influence_is_never_negative(scoring: str, monkeypatch: pytest.MonkeyPatch) -> None:
    model = make_model(estimator_preset="literal", scoring=scoring)
    model.learn(400)
    hook = model.intrinsic_reward
    estimator = hook.estimator
    assert estimator is not None and hook.bonus_active
    obs = model.replay_buffer._get_samples(np.arange(200)).observations
    # Unclipped, this estimator's MINE bounds go below 0 in many states: the clip is what keeps them >= 0.
    assert float(estimator.influence(obs, clip_at_zero=False).min()) < 0.0
    ci = estimator.influence(obs)
    assert float(ci.min()) == 0.0 and float(ci.max()) > 0.0
    if scoring == "amortized":
        assert hook.amortizer is not None
        filled = int(hook.amortizer.memory_filled)
        targets = hook.amortizer.memory_scores[:filled]
        assert filled > 0 and float(targets.min()) >= 0.0 and float(targets.max()) > 0.0
        # The network gives the bonus once validated; validated here so that this path is the one scored.
        monkeypatch.setattr(AmortizedInfluence, "validated", property(lambda self: True))
    batch = model.replay_buffer._get_samples(np.arange(64))
    bonus = hook.reward_bonus(batch, model)
    assert hook.last_scoring == scoring
    assert bonus is not None and float(bonus.min()) >= 0.0 and float(bonus.max()) > 0.0


def test_faithful_targets_are_not_clipped() -> None:
    # The control of the test above: the same run with the default preset keeps negative per-state scores.
    model = make_model()
    model.learn(400)
    amortizer = model.intrinsic_reward.amortizer
    assert amortizer is not None
    assert float(amortizer.memory_scores[: int(amortizer.memory_filled)].min()) < 0.0


def test_save_load_round_trip_keeps_the_literal_preset(tmp_path: pathlib.Path) -> None:
    model = make_model(estimator_preset="literal")
    model.learn(300)
    model.save(tmp_path / "literal.zip")
    loaded = SCICMADDPG.load(tmp_path / "literal.zip", device="cpu")
    assert loaded.scic == model.scic and loaded.scic.estimator_preset == "literal"
    hook, loaded_hook = model.intrinsic_reward, loaded.intrinsic_reward
    assert loaded_hook.estimator_arguments(loaded) == hook.estimator_arguments(model)
    saved, restored = parameters_of(model), parameters_of(loaded)
    assert saved.keys() == restored.keys()
    for key in saved:
        assert th.equal(saved[key], restored[key]), key
    assert hook.estimator is not None and loaded_hook.estimator is not None
    # Same weights and the same sampling stream (restarted from the seed on both): the same clipped scores.
    hook.estimator._generator = None
    obs = model.replay_buffer._get_samples(np.arange(50)).observations
    th.testing.assert_close(loaded_hook.estimator.influence(obs), hook.estimator.influence(obs), rtol=0, atol=0)
    loaded.set_env(model.get_env())
    loaded.learn(50, reset_num_timesteps=False)  # and it trains on
    assert loaded_hook.estimator.clip_at_zero is True


def test_explicit_values_win_over_the_preset() -> None:
    put_back = {**SMALL["estimator_kwargs"], "point_mass_at_zero": True, "clip_at_zero": False}  # type: ignore[dict-item]
    model = make_model(estimator_preset="literal", estimator_kwargs=put_back, behaviour_context=True)
    arguments = model.intrinsic_reward.estimator_arguments(model)
    assert (arguments["point_mass_at_zero"], arguments["clip_at_zero"], arguments["context_dim"]) == (True, False, 1)
    # The switches not given stay the preset's.
    assert (arguments["forward_model_weight_decay"], arguments["heldout_fraction"]) == (0.0, 0.0)
    assert arguments["statistics_residual_features"] is False
    # And the other way round: the default preset without the behaviour context.
    assert SCICConfig(behaviour_context=False).resolved_estimator_kwargs()["context_dim"] == 0
    assert SCICConfig(estimator_preset="literal").uses_behaviour_context is False
    assert SCICConfig().uses_behaviour_context is True


def test_the_preset_is_a_keyword_of_the_algorithm() -> None:
    assert inspect.signature(SCICMADDPG).parameters["estimator_preset"].default == "faithful"
    callback = SCICRewardCallback(estimator_preset="literal")
    assert callback.hook.config.estimator_preset == "literal"


@pytest.mark.parametrize("preset", ["paper", "Literal", None, 1])
def test_bad_preset_is_named_with_the_valid_ones(preset: Any) -> None:
    match = r"estimator_preset must be one of \('faithful', 'literal'\), got"
    with pytest.raises(ValueError, match=match):
        SCICConfig(estimator_preset=preset)
    with pytest.raises(ValueError, match=match):
        SCICMADDPG("MlpPolicy", ENV, estimator_preset=preset, _init_setup_model=False)
    with pytest.raises(ValueError, match=match):
        SCICRewardCallback(estimator_preset=preset)


def test_estimator_kwargs_may_not_set_what_scic_sets() -> None:
    with pytest.raises(ValueError, match=r"estimator_kwargs may not set \['n_samples', 'seed'\]"):
        make_model(estimator_kwargs={"seed": 1, "n_samples": 4})


def test_the_estimators_clip_is_the_default_of_influence() -> None:
    def estimator(**kwargs: Any) -> CausalInfluenceEstimator:
        return CausalInfluenceEstimator(3, 4, 2, n_samples=8, seed=0, device="cpu", **kwargs)

    obs = th.randn(40, 3, 4)
    plain = estimator().influence(obs)
    assert float(plain.min()) < 0.0  # untrained MINE: bounds of either sign
    th.testing.assert_close(estimator(clip_at_zero=True).influence(obs), plain.clamp(min=0.0), rtol=0, atol=0)
    th.testing.assert_close(estimator(clip_at_zero=True).influence(obs, clip_at_zero=False), plain, rtol=0, atol=0)
    with pytest.raises(ValueError, match="clip_at_zero must be True or False, got 'false'"):
        estimator(clip_at_zero="false")
