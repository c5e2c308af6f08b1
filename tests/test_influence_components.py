"""The estimator's components on their own (small configs, known shapes and values), and how it composes them."""

from __future__ import annotations

import dataclasses
import inspect
import math

import pytest
import torch as th
from torch import nn

from sb3_scic.influence import (
    FLAT_KEYWORDS,
    ActionValidationConfig,
    CausalInfluenceEstimator,
    ComponentConfigs,
    ForwardModelConfig,
    ForwardModelTrainer,
    HeldoutActionValidation,
    MineConfig,
    MineTrainer,
    MonteCarloConfig,
    MonteCarloInfluence,
    PairwiseGaussianForwardModel,
    PairwiseStatisticsNetwork,
    Prediction,
    log_mean_exp,
)
from sb3_scic.influence.mine import sample_shift, sample_targets

CONFIGS = (ForwardModelConfig, MineConfig, ActionValidationConfig, MonteCarloConfig)
COMPONENTS = (
    PairwiseGaussianForwardModel,
    ForwardModelTrainer,
    PairwiseStatisticsNetwork,
    MineTrainer,
    HeldoutActionValidation,
    MonteCarloInfluence,
)


def small_forward_model(n_agents: int = 2) -> PairwiseGaussianForwardModel:
    with th.random.fork_rng(devices=[]):
        th.manual_seed(0)
        config = ForwardModelConfig(net_arch=(8,), point_mass_at_zero=False)
        return PairwiseGaussianForwardModel.from_config(n_agents, 3, 2, [0, 1, 2], config)


# --- configs -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("config_class", CONFIGS)
def test_configs_are_small_frozen_and_hashable(config_class: type) -> None:
    assert len(dataclasses.fields(config_class)) <= 12
    config = config_class()
    field = dataclasses.fields(config_class)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(config, field, getattr(config, field))
    assert hash(config) == hash(config_class())


@pytest.mark.parametrize("component", COMPONENTS)
def test_components_take_at_most_twelve_arguments(component: type) -> None:
    assert len(inspect.signature(component).parameters) <= 12


def test_bad_config_values_name_the_field() -> None:
    with pytest.raises(ValueError, match=r"ForwardModelConfig\.weight_decay must be a finite number"):
        ForwardModelConfig(weight_decay=float("nan"))
    with pytest.raises(ValueError, match=r"ForwardModelConfig needs min_std < max_std"):
        ForwardModelConfig(min_std=1.0, max_std=0.5)
    with pytest.raises(ValueError, match=r"ForwardModelConfig\.net_arch must be a non-empty sequence"):
        ForwardModelConfig(net_arch=())
    with pytest.raises(ValueError, match=r"MineConfig\.activation_fn must be a torch\.nn\.Module class"):
        MineConfig(activation_fn=nn.ReLU())
    with pytest.raises(ValueError, match=r"MineConfig\.moving_average_rate must be a finite number in \(0\.0, 1\.0\]"):
        MineConfig(moving_average_rate=0.0)
    with pytest.raises(ValueError, match=r"ActionValidationConfig\.heldout_size must be >= 256"):
        ActionValidationConfig(heldout_size=100)
    with pytest.raises(ValueError, match=r"MonteCarloConfig\.chunk_size must be an integer"):
        MonteCarloConfig(chunk_size=4.0)
    with pytest.raises(ValueError, match=r"MonteCarloConfig\.clip_at_zero must be True or False, got 'false'"):
        MonteCarloConfig(clip_at_zero="false")
    # A list from YAML becomes a tuple: the config cannot change through the list.
    layers = [16, 8]
    config = ForwardModelConfig(net_arch=layers)
    layers.append(4)
    assert config.net_arch == (16, 8)
    assert not ActionValidationConfig(heldout_fraction=0.0).enabled and ActionValidationConfig().enabled


# --- flat keywords -------------------------------------------------------------------------------------
# Every flat keyword, a valid value other than its default, and the config fields it must set.
FLAT_CASES: dict[str, tuple[object, tuple[tuple[str, str], ...]]] = {
    "forward_model_net_arch": ((8, 4), (("forward_model", "net_arch"),)),
    "activation_fn": (nn.Tanh, (("forward_model", "activation_fn"), ("mine", "activation_fn"))),
    "forward_model_learning_rate": (2e-3, (("forward_model", "learning_rate"),)),
    "forward_model_weight_decay": (0.5, (("forward_model", "weight_decay"),)),
    "forward_model_batch_size": (32, (("forward_model", "batch_size"),)),
    "min_std": (0.05, (("forward_model", "min_std"),)),
    "max_std": (5.0, (("forward_model", "max_std"),)),
    "clip_obs": (7.0, (("forward_model", "clip_obs"),)),
    "point_mass_at_zero": (False, (("forward_model", "point_mass_at_zero"),)),
    "context_dim": (2, (("forward_model", "context_dim"),)),
    "statistics_net_arch": ((12,), (("mine", "net_arch"),)),
    "statistics_learning_rate": (3e-3, (("mine", "learning_rate"),)),
    "mine_batch_size": (8, (("mine", "batch_size"),)),
    "mine_moving_average_rate": (0.2, (("mine", "moving_average_rate"),)),
    "statistics_residual_features": (False, (("mine", "residual_features"),)),
    "heldout_fraction": (0.2, (("action_validation", "heldout_fraction"),)),
    "heldout_size": (512, (("action_validation", "heldout_size"),)),
    "decay_validation_interval": (7, (("action_validation", "interval"),)),
    "max_forward_model_weight_decay": (50.0, (("action_validation", "max_decay"),)),
    "action_validation_reference": ("same_state", (("action_validation", "reference"),)),
    "decay_validation_significance": (2.0, (("action_validation", "significance"),)),
    "chunk_size": (3, (("monte_carlo", "chunk_size"),)),
    "clip_at_zero": (True, (("monte_carlo", "clip_at_zero"),)),
}


def make(**kwargs: object) -> CausalInfluenceEstimator:
    return CausalInfluenceEstimator(3, 4, 2, n_samples=4, seed=0, device="cpu", **kwargs)


def test_every_flat_keyword_is_covered() -> None:
    assert set(FLAT_CASES) == set(FLAT_KEYWORDS)


@pytest.mark.parametrize("keyword", sorted(FLAT_CASES))
def test_each_flat_keyword_lands_in_its_component(keyword: str) -> None:
    value, targets = FLAT_CASES[keyword]
    configs = make(**{keyword: value}).configs
    expected = ComponentConfigs()
    for component, field in targets:
        expected = dataclasses.replace(
            expected, **{component: dataclasses.replace(getattr(expected, component), **{field: value})}
        )
    assert configs == expected


def test_flat_keywords_reach_the_built_components() -> None:
    estimator = make(
        forward_model_net_arch=(8, 4),
        min_std=0.05,
        context_dim=2,
        statistics_net_arch=(12,),
        statistics_learning_rate=3e-3,
        decay_validation_interval=7,
        chunk_size=3,
        clip_at_zero=True,
    )
    assert estimator.forward_model.state_layer.weight.shape[-1] == 8 and estimator.forward_model.context_dim == 2
    assert math.isclose(estimator.forward_model.min_var, 0.05**2)
    assert estimator.statistics_network is not None and estimator.statistics_network.state_layer.weight.shape[-1] == 12
    assert estimator.statistics_optimizer is not None and estimator.statistics_optimizer.param_groups[0]["lr"] == 3e-3
    assert estimator.action_validation is not None and estimator.action_validation.config.interval == 7
    assert estimator.states_per_chunk == 3 and estimator.clip_at_zero is True


def test_unknown_keyword_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown keyword argument\(s\) \['forward_model_lr'\]") as error:
        make(forward_model_lr=1e-3)
    assert all(keyword in str(error.value) for keyword in FLAT_KEYWORDS)


def test_bad_flat_value_names_the_field_and_the_keyword() -> None:
    with pytest.raises(ValueError, match=r"ForwardModelConfig\.min_std .* \(from the keyword argument\(s\) min_std=-1\.0\)"):
        make(min_std=-1.0)


def test_component_configs_are_accepted_directly_and_give_the_same_estimator() -> None:
    flat = make(min_std=0.05, point_mass_at_zero=False, mine_batch_size=8, heldout_fraction=0.0, chunk_size=2)
    direct = make(
        forward_model=ForwardModelConfig(min_std=0.05, point_mass_at_zero=False),
        mine=MineConfig(batch_size=8),
        action_validation=ActionValidationConfig(heldout_fraction=0.0),
        monte_carlo=MonteCarloConfig(chunk_size=2),
    )
    assert direct.configs == flat.configs
    assert flat.state_dict().keys() == direct.state_dict().keys()
    assert all(th.equal(value, direct.state_dict()[key]) for key, value in flat.state_dict().items())
    obs = th.randn(5, 3, 4)
    assert th.equal(flat.influence(obs), direct.influence(obs))


def test_a_flat_keyword_for_a_given_config_is_refused() -> None:
    with pytest.raises(ValueError, match=r"\['min_std'\] set fields of forward_model, which is given as a ForwardModelConfig"):
        make(forward_model=ForwardModelConfig(), min_std=0.1)
    with pytest.raises(ValueError, match=r"\['activation_fn'\] set fields of mine"):
        make(mine=MineConfig(), activation_fn=nn.Tanh)
    with pytest.raises(ValueError, match="mine must be a MineConfig or None"):
        make(mine=ForwardModelConfig())


def test_state_dict_keys_are_those_of_saved_models() -> None:
    fm = [
        "action_layer.weight",
        "normalization_count",
        "obs_count",
        "obs_mean",
        "obs_var",
        "state_layer.bias",
        "state_layer.weight",
        "target_count",
        "target_mean",
        "target_var",
        "trunk.layers.0.bias",
        "trunk.layers.0.weight",
        "trunk.layers.2.bias",
        "trunk.layers.2.weight",
    ]
    statistics = ["action_layer.weight", "residual_layer.weight", "state_layer.bias", "state_layer.weight"]
    statistics += ["target_layer.weight", "trunk.layers.0.bias", "trunk.layers.0.weight"]
    statistics += ["trunk.layers.2.bias", "trunk.layers.2.weight"]
    moving_average = ["mine_log_moving_average", "mine_moving_average_initialized"]
    full = make(context_dim=1, forward_model_net_arch=(8, 8), statistics_net_arch=(8, 8))
    assert sorted(full.state_dict()) == sorted(
        [*(f"forward_model.{key}" for key in [*fm, "context_layer.weight"]), "action_validation.action_weight_decay"]
        + [f"statistics_network.{key}" for key in statistics]
        + moving_average
    )
    plain = make(estimator="gaussian_kl", heldout_fraction=0.0, forward_model_net_arch=(8, 8))
    assert sorted(plain.state_dict()) == sorted([*(f"forward_model.{key}" for key in fm), *moving_average])


# --- forward models ------------------------------------------------------------------------------------
def test_forward_model_trainer_decays_only_the_action_weights() -> None:
    model = small_forward_model()
    trainer = ForwardModelTrainer(model, ForwardModelConfig(net_arch=(8,), learning_rate=0.1, weight_decay=0.5))
    action, state = model.action_layer.weight.detach().clone(), model.state_layer.weight.detach().clone()
    trainer.decay_action_weights(None)
    th.testing.assert_close(model.action_layer.weight, action * 0.95, rtol=1e-6, atol=0.0)
    assert th.equal(model.state_layer.weight, state)
    trainer.decay_action_weights(th.tensor([0.0, 2.0]))  # one decay per pair: pair 1 shrinks by 1 - 0.1 * 2
    th.testing.assert_close(model.action_layer.weight[0], action[0] * 0.95, rtol=1e-6, atol=0.0)
    th.testing.assert_close(model.action_layer.weight[1], action[1] * 0.95 * 0.8, rtol=1e-6, atol=0.0)


def test_forward_model_trainer_step() -> None:
    model = small_forward_model()
    trainer = ForwardModelTrainer(model, ForwardModelConfig(net_arch=(8,), weight_decay=0.0, batch_size=None))
    generator = th.Generator().manual_seed(0)
    obs, actions = th.randn(10, 2, 3, generator=generator), th.rand(10, 2, 2, generator=generator) * 2 - 1
    next_obs = obs + 0.1
    nll = model.negative_log_likelihood(obs, actions, next_obs)[0].mean().item()
    before = [parameter.detach().clone() for parameter in model.parameters()]
    assert trainer.step(obs[:0], actions[:0], next_obs[:0], None, None, generator) == {}  # empty: no step
    assert all(th.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))
    info = trainer.step(obs, actions, next_obs, None, None, generator)
    assert set(info) == {"forward_model_nll", "forward_model_mse", "forward_model_std"}
    assert info["forward_model_nll"] == nll  # the loss of the parameters before the step
    assert not th.equal(before[0], model.state_layer.weight)
    # With batch_size, the step sees a random subset: the logged loss is that subset's.
    subset_trainer = ForwardModelTrainer(model, ForwardModelConfig(net_arch=(8,), batch_size=3))
    subset = th.randperm(10, generator=th.Generator().manual_seed(1))[:3]
    expected = model.negative_log_likelihood(obs[subset], actions[subset], next_obs[subset])[0].mean().item()
    info = subset_trainer.step(obs, actions, next_obs, None, None, th.Generator().manual_seed(1))
    assert info["forward_model_nll"] == expected


# --- MINE ----------------------------------------------------------------------------------------------
def test_sampled_targets_follow_the_prediction() -> None:
    shape = (2, 3, 4, 5)
    mean = th.randn(shape)
    sharp = sample_targets(Prediction(mean, th.full(shape, 1e-12), None), th.Generator().manual_seed(0))
    th.testing.assert_close(sharp, mean, rtol=0.0, atol=1e-5)
    always_zero = sample_targets(Prediction(mean, th.ones(shape), th.full(shape, 50.0)), th.Generator().manual_seed(0))
    assert always_zero.shape == (2, 3, 4, 10)
    assert th.equal(always_zero, th.cat([th.zeros(shape), th.ones(shape)], dim=-1))
    assert {sample_shift(2, None, th.device("cpu")) for _ in range(5)} == {1}
    assert {sample_shift(4, th.Generator().manual_seed(seed), th.device("cpu")) for seed in range(40)} == {1, 2, 3}


def test_mine_trainer_step_and_moving_average() -> None:
    forward_model = small_forward_model()
    generator = th.Generator().manual_seed(1)
    network = PairwiseStatisticsNetwork(2, forward_model.input_dim, 2, 3, net_arch=(8,), residual_dim=3)
    trainer = MineTrainer(network, MineConfig(net_arch=(8,), batch_size=4))
    pair_obs = forward_model.by_source(forward_model.normalize_obs(th.randn(6, 2, 3, generator=generator)))
    pair_actions = th.rand(2, 6, 5, 2, generator=generator) * 2 - 1
    with th.no_grad():
        t_joint, t_marginal = trainer.statistics(
            pair_obs, pair_actions, forward_model(pair_obs, pair_actions), 2, th.Generator().manual_seed(0)
        )
    assert t_joint.shape == t_marginal.shape == (2, 6, 5)
    average, initialized = th.zeros(2), th.zeros((), dtype=th.bool)
    info = trainer.step(forward_model, pair_obs, pair_actions, 2, 6, (average, initialized), th.Generator().manual_seed(0))
    assert bool(initialized)
    # No average yet: the batch's log mean of exp(T_marginal) replaces it.
    th.testing.assert_close(average, log_mean_exp(t_marginal, dim=(1, 2)))
    assert math.isclose(info["mine_bound"], (t_joint.mean(dim=(1, 2)) - average).mean().item(), rel_tol=1e-5)
    assert info["mine_log_moving_average"] == average.mean().item()
    assert trainer.subset(th.zeros(10, 2, 3), None).shape == (4, 2, 3)
    with pytest.raises(ValueError, match=r"MineConfig\.residual_features is False, but the statistics network reads"):
        MineTrainer(network, MineConfig(residual_features=False))


# --- held-out validation -------------------------------------------------------------------------------
def test_hold_out_keeps_the_hosts_heldout_rows_and_returns_the_others() -> None:
    validation = HeldoutActionValidation(2, 2 * (3 + 2 + 3), ActionValidationConfig(heldout_size=256), base_decay=1.0)
    obs, actions = th.arange(30.0).view(5, 2, 3), th.zeros(5, 2, 2)
    context = th.arange(5.0).view(5, 1)
    heldout = th.tensor([True, False, True, False, False])
    kept = validation.hold_out(obs, actions, obs + 1, context, heldout)
    assert th.equal(kept[0], obs[~heldout]) and th.equal(kept[3], context[~heldout])
    assert validation.heldout is not None
    assert th.equal(validation.heldout[1], obs[heldout]) and th.equal(validation.heldout[4], context[heldout])
    assert validation.heldout_fraction == 0.1 and th.equal(validation.action_weight_decay, th.ones(2))
    with pytest.raises(ValueError, match="heldout_fraction > 0"):
        HeldoutActionValidation(2, 16, ActionValidationConfig(heldout_fraction=0.0), base_decay=1.0)
    with pytest.raises(ValueError, match="max_forward_model_weight_decay"):
        HeldoutActionValidation(2, 16, ActionValidationConfig(max_decay=1.0), base_decay=3.0)


# --- Monte-Carlo scoring -------------------------------------------------------------------------------
def test_chunk_size_from_the_config_or_the_device_budget() -> None:
    automatic = MonteCarloInfluence(3, 2, 4, "uniform", "box", MonteCarloConfig(), hidden_width=8)
    assert automatic.elements_per_state == 3 * 2 * 4 * 8
    assert automatic.states_per_chunk(th.device("cpu")) == (1 << 19) // 192
    assert automatic.states_per_chunk(th.device("meta")) == (1 << 27) // 192
    fixed = MonteCarloInfluence(3, 2, 4, "uniform", "box", MonteCarloConfig(chunk_size=5), hidden_width=8)
    assert fixed.states_per_chunk(th.device("cpu")) == 5


def test_candidates_of_each_intervention() -> None:
    cpu, generator = th.device("cpu"), th.Generator().manual_seed(0)
    box = MonteCarloInfluence(3, 2, 64, "uniform", "box", MonteCarloConfig(), 8).sample_candidate_actions(
        50, None, generator, cpu
    )
    assert box.shape == (50, 3, 64, 2) and box.abs().max() <= 1.0 and box.std() > 0.5
    discrete = MonteCarloInfluence(3, 4, 8, "uniform", "discrete", MonteCarloConfig(), 8)
    one_hot = discrete.sample_candidate_actions(10, None, generator, cpu)
    assert one_hot.shape == (10, 3, 8, 4) and th.equal(one_hot.sum(dim=-1), th.ones(10, 3, 8))
    buffer = MonteCarloInfluence(3, 2, 8, "buffer", "box", MonteCarloConfig(), 8)
    pool = th.arange(3.0).view(1, 3, 1).expand(7, 3, 2)  # agent i's pool column holds i
    candidates = buffer.sample_candidate_actions(5, pool, generator, cpu)
    assert th.equal(candidates, th.arange(3.0).view(1, 3, 1, 1).expand(5, 3, 8, 2))
    with pytest.raises(ValueError, match="action_pool is required"):
        buffer.sample_candidate_actions(5, None, generator, cpu)
    with pytest.raises(ValueError, match="n_samples must be at least 2"):
        MonteCarloInfluence(3, 2, 1, "uniform", "box", MonteCarloConfig(), 8)


def test_only_the_pair_whose_model_reads_the_action_has_influence() -> None:
    forward_model = small_forward_model(n_agents=3)
    with th.no_grad():
        forward_model.action_layer.weight.zero_()
        forward_model.action_layer.weight[2].normal_(std=3.0)  # pair 2 of (0,1), (0,2), (1,0), ...: 1 -> 0
    scoring = MonteCarloInfluence(3, 2, 16, "uniform", "box", MonteCarloConfig(chunk_size=4), 8)
    obs = th.randn(10, 3, 3)
    ci = scoring.influence(forward_model, obs, None, None, th.Generator().manual_seed(0))
    assert ci.shape == (10, 3, 3)
    assert (ci[:, 1, 0] > 0.05).all()
    others = ci.clone()
    others[:, 1, 0] = 0.0
    assert others.abs().max() < 1e-5 and th.equal(ci.diagonal(dim1=1, dim2=2), th.zeros(10, 3))
    clipped = scoring.influence(forward_model, obs, None, None, th.Generator().manual_seed(0), clip_at_zero=True)
    assert th.equal(clipped, ci.clamp(min=0.0))


def test_the_advertised_signature_lists_the_flat_keywords_with_their_defaults() -> None:
    parameters = inspect.signature(CausalInfluenceEstimator).parameters
    assert list(parameters)[:6] == ["n_agents", "obs_dim", "action_dim", "n_samples", "estimator", "intervention"]
    assert (parameters["n_samples"].default, parameters["estimator"].default) == (64, "mine")
    assert set(FLAT_KEYWORDS) <= set(parameters) and "flat_keywords" not in parameters
    assert parameters["point_mass_at_zero"].default is True and parameters["heldout_fraction"].default == 0.1
    assert parameters["mine_batch_size"].default == 128 and parameters["clip_at_zero"].default is False
    # An instance is called like a module, not like the constructor.
    assert "n_agents" not in inspect.signature(make()).parameters
