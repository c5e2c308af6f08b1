"""Contract of CausalInfluenceEstimator: shapes, input checks, interventions, state and determinism."""

import copy
import math

import pytest
import torch as th

from sb3_scic.influence import (
    BatchedLinear,
    CausalInfluenceEstimator,
    corrected_dv_loss,
    gaussian_mixture_mutual_information,
    log_mean_exp,
    update_log_moving_average,
)
from sb3_scic.influence.gaussian_kl import pairwise_gaussian_kl, pairwise_log_overlap

N_AGENTS, OBS_DIM = 3, 5
SMALL = {"forward_model_net_arch": (16,), "statistics_net_arch": (16,), "n_samples": 8, "device": "cpu"}


def make_estimator(**kwargs) -> CausalInfluenceEstimator:
    config = {"n_agents": N_AGENTS, "obs_dim": OBS_DIM, "action_dim": 2, "seed": 0, **SMALL, **kwargs}
    return CausalInfluenceEstimator(**config)


def make_batch(batch_size: int = 16, action_dim: int = 2, discrete: bool = False, seed: int = 0):
    generator = th.Generator().manual_seed(seed)
    obs = th.randn(batch_size, N_AGENTS, OBS_DIM, generator=generator)
    if discrete:
        categories = th.randint(action_dim, (batch_size, N_AGENTS), generator=generator)
        actions = th.nn.functional.one_hot(categories, action_dim).float()
    else:
        actions = th.rand(batch_size, N_AGENTS, action_dim, generator=generator) * 2 - 1
    next_obs = obs + 0.1 * th.randn(batch_size, N_AGENTS, OBS_DIM, generator=generator)
    return obs, actions, next_obs


@pytest.mark.parametrize("estimator", ["mine", "gaussian_kl"])
@pytest.mark.parametrize("intervention", ["uniform", "buffer"])
@pytest.mark.parametrize("action_type", ["box", "discrete"])
def test_shapes_zero_diagonal_and_logging(estimator, intervention, action_type):
    action_dim = 4 if action_type == "discrete" else 2
    model = make_estimator(estimator=estimator, intervention=intervention, action_type=action_type, action_dim=action_dim)
    obs, actions, next_obs = make_batch(action_dim=action_dim, discrete=action_type == "discrete")
    for _ in range(3):
        info = model.train_step(obs, actions, next_obs)
    # The held-out gain is logged from the first validation on (decay_validation_interval steps).
    expected = {"forward_model_nll", "forward_model_mse", "forward_model_std", "forward_model_action_decay"}
    if estimator == "mine":
        expected |= {"mine_bound", "mine_loss", "mine_log_moving_average"}
    assert set(info) == expected
    assert all(isinstance(value, float) and math.isfinite(value) for value in info.values())

    pool = actions if intervention == "buffer" else None
    influence = model.influence(obs[:7], action_pool=pool)
    assert influence.shape == (7, N_AGENTS, N_AGENTS)
    assert influence.dtype == th.float32
    assert not influence.requires_grad
    assert th.isfinite(influence).all()
    assert (th.diagonal(influence, dim1=1, dim2=2) == 0).all()
    # clip_at_zero clips exactly the per-state estimates, nothing else (same candidates: the stream restarts).
    model._generator = None
    raw = model.influence(obs[:7], action_pool=pool)
    model._generator = None
    clipped = model.influence(obs[:7], action_pool=pool, clip_at_zero=True)
    assert (clipped >= 0).all()
    th.testing.assert_close(clipped, raw.clamp(min=0.0), rtol=0, atol=0)
    # Off-diagonal entries are estimated, not left at zero.
    assert (influence.abs().sum(dim=(1, 2)) > 0).any()


def test_empty_batch():
    assert make_estimator().influence(th.zeros(0, N_AGENTS, OBS_DIM)).shape == (0, N_AGENTS, N_AGENTS)


@pytest.mark.parametrize("estimator", ["mine", "gaussian_kl"])
def test_extreme_inputs_stay_finite(estimator):
    model = make_estimator(estimator=estimator)
    obs, actions, next_obs = make_batch()
    for _ in range(2):
        model.train_step(obs, actions, next_obs)
    huge = th.full((4, N_AGENTS, OBS_DIM), 3e38)
    huge[1] = -3e38
    huge[2, :, ::2] = 1e30
    for batch in (huge, th.zeros(4, N_AGENTS, OBS_DIM), 1e-30 * th.ones(4, N_AGENTS, OBS_DIM)):
        assert th.isfinite(model.influence(batch)).all()
    # Training on huge values must not poison the statistics or the networks either.
    info = model.train_step(huge, actions[:4], -huge)
    assert all(math.isfinite(value) for value in info.values())
    for name, buffer in model.state_dict().items():
        if buffer.is_floating_point():
            assert th.isfinite(buffer).all(), name
    assert th.isfinite(model.influence(obs)).all()
    assert th.isfinite(model.influence(huge)).all()


@pytest.mark.parametrize("pool_shape", ["per_agent", "shared"])
def test_buffer_intervention_draws_only_pool_actions(pool_shape, monkeypatch):
    model = make_estimator(intervention="buffer")
    n_pool = 5
    # Distinct values that uniform sampling would never produce, tagged by agent.
    pool = th.linspace(-0.9, 0.9, n_pool * N_AGENTS * 2).reshape(n_pool, N_AGENTS, 2)
    if pool_shape == "shared":
        pool = pool[:, 0]

    seen = []
    original_forward = model.forward_model.forward

    def recording_forward(pair_obs, pair_actions):
        seen.append(pair_actions.clone())
        return original_forward(pair_obs, pair_actions)

    monkeypatch.setattr(model.forward_model, "forward", recording_forward)
    model.influence(th.randn(9, N_AGENTS, OBS_DIM), action_pool=pool)
    assert seen
    candidates = model.sample_candidate_actions(9, pool)
    assert candidates.shape == (9, N_AGENTS, model.n_samples, 2)
    for agent in range(N_AGENTS):
        allowed = pool[:, agent] if pool.dim() == 3 else pool
        drawn = candidates[:, agent].reshape(-1, 2)
        assert (drawn.unsqueeze(1) == allowed.unsqueeze(0)).all(dim=-1).any(dim=1).all()
    # What the forward model actually scored: pair p's candidates come from its source agent's pool.
    sources = model.forward_model.source_agents
    for pair_actions in seen:
        for pair, agent in enumerate(sources.tolist()):
            allowed = pool[:, agent] if pool.dim() == 3 else pool
            drawn = pair_actions[pair].reshape(-1, 2)
            assert (drawn.unsqueeze(1) == allowed.unsqueeze(0)).all(dim=-1).any(dim=1).all()


def test_uniform_intervention_covers_the_action_space():
    box = make_estimator(n_samples=64).sample_candidate_actions(200)
    assert box.min() >= -1 and box.max() <= 1
    assert abs(box.mean().item()) < 0.02 and abs(box.var().item() - 1 / 3) < 0.02
    discrete = make_estimator(action_type="discrete", action_dim=4, n_samples=64).sample_candidate_actions(200)
    assert ((discrete == 0) | (discrete == 1)).all() and (discrete.sum(dim=-1) == 1).all()
    frequencies = discrete.reshape(-1, 4).mean(dim=0)
    assert th.allclose(frequencies, th.full((4,), 0.25), atol=0.02)


def test_target_slice():
    model = make_estimator(target_slice=slice(1, 3))
    assert model.forward_model.target_dim == 2
    obs, actions, next_obs = make_batch()
    model.train_step(obs, actions, next_obs)
    assert model.influence(obs).shape == (16, N_AGENTS, N_AGENTS)
    assert make_estimator(target_slice=[0, -1]).target_indices == [0, OBS_DIM - 1]
    with pytest.raises(ValueError, match="target_slice"):
        make_estimator(target_slice=slice(7, 9))
    with pytest.raises(ValueError, match="target_slice"):
        make_estimator(target_slice=[OBS_DIM])


def test_bad_inputs_raise_value_error_naming_the_argument():
    model = make_estimator()
    obs, actions, next_obs = make_batch()
    cases = {
        "obs": [(obs[0], actions, next_obs), (obs[:, :2], actions, next_obs), (obs[..., :4], actions, next_obs)],
        "actions": [(obs, actions[:, :, :1], next_obs), (obs, actions[:5], next_obs), (obs, 3 * actions, next_obs)],
        "next_obs": [(obs, actions, next_obs[:5]), (obs, actions, next_obs[..., :1])],
    }
    for name, arguments in cases.items():
        for args in arguments:
            with pytest.raises(ValueError, match=name):
                model.train_step(*args)
    for name, index in (("obs", 0), ("actions", 1), ("next_obs", 2)):
        for bad_value in (float("nan"), float("inf")):
            args = [obs.clone(), actions.clone(), next_obs.clone()]
            args[index][3, 1, 0] = bad_value
            with pytest.raises(ValueError, match=name):
                model.train_step(*args)
    nan_obs = obs.clone()
    nan_obs[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="obs"):
        model.influence(nan_obs)
    with pytest.raises(ValueError, match="obs"):
        model.influence(obs[:, :, :2])
    with pytest.raises(ValueError, match="obs"):
        model.influence("not a tensor")

    with pytest.raises(ValueError, match="estimator"):
        make_estimator(estimator="infonce")
    with pytest.raises(ValueError, match="intervention"):
        make_estimator(intervention="policy")
    with pytest.raises(ValueError, match="action_type"):
        make_estimator(action_type="multi_binary")
    with pytest.raises(ValueError, match="n_samples"):
        make_estimator(n_samples=1)
    with pytest.raises(ValueError, match="n_agents"):
        make_estimator(n_agents=1)

    buffer_model = make_estimator(intervention="buffer")
    with pytest.raises(ValueError, match="action_pool"):
        buffer_model.influence(obs)
    with pytest.raises(ValueError, match="action_pool"):
        buffer_model.influence(obs, action_pool=actions[..., :1])
    nan_pool = actions.clone()
    nan_pool[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="action_pool"):
        buffer_model.influence(obs, action_pool=nan_pool)

    discrete = make_estimator(action_type="discrete", action_dim=3)
    with pytest.raises(ValueError, match="actions"):
        discrete.train_step(obs, th.rand(16, N_AGENTS, 3), next_obs)


def test_state_dict_round_trip_and_seeded_determinism():
    obs, actions, next_obs = make_batch(64)
    first, second = make_estimator(), make_estimator()
    infos = [[model.train_step(obs, actions, next_obs) for _ in range(3)] for model in (first, second)]
    assert infos[0] == infos[1]
    assert th.equal(first.influence(obs), second.influence(obs))

    state = first.state_dict()
    assert {"forward_model.obs_mean", "forward_model.target_var", "mine_log_moving_average"} <= set(state)
    assert any(key.startswith("statistics_network.") for key in state)
    assert state["forward_model.normalization_count"].item() == 3 * 64
    assert bool(state["mine_moving_average_initialized"])

    restored = make_estimator(seed=1)
    restored.load_state_dict(state)
    # Deep copies, as after a round trip through a file (a live optimizer state_dict shares its tensors).
    restored.forward_model_optimizer.load_state_dict(copy.deepcopy(first.forward_model_optimizer.state_dict()))
    assert restored.statistics_optimizer is not None and first.statistics_optimizer is not None
    restored.statistics_optimizer.load_state_dict(copy.deepcopy(first.statistics_optimizer.state_dict()))
    reference = make_estimator(seed=1)
    reference.load_state_dict(state)
    assert th.equal(restored.influence(obs), reference.influence(obs))
    # The forward-model update involves no sampling: with its Adam state restored it matches exactly.
    restored_info, first_info = restored.train_step(obs, actions, next_obs), first.train_step(obs, actions, next_obs)
    assert restored_info["forward_model_nll"] == first_info["forward_model_nll"]
    first_state = first.forward_model.state_dict()
    for name, value in restored.forward_model.state_dict().items():
        assert th.equal(value, first_state[name]), name
    assert make_estimator(estimator="gaussian_kl").statistics_optimizer is None


def test_gaussian_kl_is_deterministic_given_candidates():
    model = make_estimator(estimator="gaussian_kl", n_samples=16)
    obs, actions, next_obs = make_batch()
    model.train_step(obs, actions, next_obs)
    pair_obs = model.forward_model.by_source(model.forward_model.normalize_obs(obs))
    pair_actions = model.forward_model.by_source(model.sample_candidate_actions(16))
    prediction = model.forward_model(pair_obs, pair_actions)
    assert th.equal(gaussian_mixture_mutual_information(*prediction), gaussian_mixture_mutual_information(*prediction))


def test_device_handling():
    model = make_estimator().to("cpu")
    assert model.device == th.device("cpu")
    obs, actions, next_obs = make_batch()
    model.train_step(obs.double(), actions.double(), next_obs.double())
    assert model.influence(obs.double()).device == th.device("cpu")
    if th.cuda.is_available():
        model = model.to("cuda")
        assert model.influence(obs).device.type == "cuda"


def test_batched_linear_matches_independent_layers():
    layer = BatchedLinear(4, 3, 5)
    x = th.randn(4, 2, 7, 3)
    expected = th.stack([x[m] @ layer.weight[m] + layer.bias[m, 0] for m in range(4)])
    assert th.allclose(layer(x), expected, atol=1e-6)


def test_pairwise_gaussian_terms_match_direct_formulas():
    generator = th.Generator().manual_seed(0)
    mean = 3 * th.randn(6, 9, 4, generator=generator) + 5
    var = th.rand(6, 9, 4, generator=generator) + 1e-3
    m_k, m_l, v_k, v_l = mean.unsqueeze(2), mean.unsqueeze(1), var.unsqueeze(2), var.unsqueeze(1)
    kl = 0.5 * (v_l.log() - v_k.log() + (v_k + (m_k - m_l) ** 2) / v_l - 1).sum(-1)
    overlap = -0.5 * ((v_k + v_l).log() + (m_k - m_l) ** 2 / (v_k + v_l) + math.log(2 * math.pi)).sum(-1)
    assert th.allclose(pairwise_gaussian_kl(mean, var), kl, rtol=1e-4, atol=1e-2)
    assert th.allclose(pairwise_log_overlap(mean, var), overlap, rtol=1e-5, atol=1e-3)


def test_mixture_mutual_information_limits():
    # Identical components: no information. Far-apart components: log K.
    mean = th.zeros(3, 8, 2)
    var = th.ones(3, 8, 2)
    assert th.allclose(gaussian_mixture_mutual_information(mean, var), th.zeros(3), atol=1e-5)
    apart = th.arange(8.0).view(1, 8, 1).repeat(3, 1, 2) * 100
    assert th.allclose(gaussian_mixture_mutual_information(apart, var), th.full((3,), math.log(8)), atol=1e-4)
    # Two components at distance d in 1-D, against a fine-grid integral of KL(N_0 || mixture) (equal to
    # KL(N_1 || mixture) by symmetry). Between the limits the approximation over-estimates.
    for d, tolerance in ((4.0, 0.1), (1.5, 0.6)):
        grid = th.linspace(-12, 12 + d, 200001, dtype=th.float64)
        n0 = th.exp(-0.5 * grid**2) / math.sqrt(2 * math.pi)
        n1 = th.exp(-0.5 * (grid - d) ** 2) / math.sqrt(2 * math.pi)
        exact = th.trapezoid(n0 * (n0.log() - (0.5 * (n0 + n1)).log()), grid).item()
        estimate = gaussian_mixture_mutual_information(th.tensor([[[0.0], [d]]]), th.ones(1, 2, 1)).item()
        assert exact <= estimate <= exact * (1 + tolerance)


def test_dimensions_without_influence_contribute_nothing():
    generator = th.Generator().manual_seed(0)
    mean = th.randn(5, 16, 2, generator=generator)
    var = th.rand(5, 16, 2, generator=generator) + 0.05
    base = gaussian_mixture_mutual_information(mean, var)
    # Twenty extra target dimensions on which every candidate predicts the same Gaussian.
    flat_mean = th.cat([mean, th.randn(5, 1, 20, generator=generator).expand(5, 16, 20)], dim=-1)
    flat_var = th.cat([var, (th.rand(5, 1, 20, generator=generator) + 1e-3).expand(5, 16, 20)], dim=-1)
    assert th.allclose(gaussian_mixture_mutual_information(flat_mean, flat_var), base, atol=1e-4)


def test_corrected_dv_gradient_uses_the_moving_average():
    t_joint = th.randn(2, 3, 4, requires_grad=True)
    t_marginal = th.randn(2, 3, 4, requires_grad=True)
    log_average = th.tensor([0.3, -0.2])
    corrected_dv_loss(t_joint, t_marginal, log_average).sum().backward()
    assert th.allclose(t_joint.grad, th.full_like(t_joint, -1 / 12))
    expected = t_marginal.detach().exp() / 12 / log_average.exp().view(2, 1, 1)
    assert th.allclose(t_marginal.grad, expected, atol=1e-6)
    log_batch = log_mean_exp(t_marginal.detach(), dim=(1, 2))
    updated = update_log_moving_average(log_average, log_batch, 0.1, initialized=True)
    assert th.allclose(updated.exp(), 0.9 * log_average.exp() + 0.1 * log_batch.exp(), atol=1e-6)
    assert th.equal(update_log_moving_average(log_average, log_batch, 0.1, initialized=False), log_batch)


def test_chunking_does_not_change_the_estimate():
    # Candidates are drawn chunk by chunk from one stream; the closed form has no other randomness.
    obs = th.randn(10, N_AGENTS, OBS_DIM)
    results = [make_estimator(estimator="gaussian_kl", chunk_size=chunk).influence(obs) for chunk in (1, 3, None)]
    assert make_estimator(chunk_size=4).states_per_chunk == 4 and make_estimator().states_per_chunk >= 1
    for result in results[1:]:
        assert th.allclose(result, results[0], atol=1e-5)
