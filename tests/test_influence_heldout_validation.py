"""Held-out validation of the forward models' action pathway: membership, no training on held-out data, decay."""

from __future__ import annotations

import pytest
import torch as th

from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.action_validation import ActionValidationConfig, HeldoutActionValidation, heldout_groups

SMALL = dict(forward_model_net_arch=(32, 32), n_samples=16, device="cpu")


def transitions(n: int, seed: int, effect: float = 0.0) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    Two agents on a plane. Agent 1's next position moves with agent 0's action (scaled by ``effect``); agent
    0's moves only with its own: the pair (0 -> 1) has CI > 0 when ``effect`` > 0, the pair (1 -> 0) has 0.
    """
    generator = th.Generator().manual_seed(seed)
    obs = th.rand(n, 2, 2, generator=generator) * 2 - 1
    actions = th.rand(n, 2, 2, generator=generator) * 2 - 1
    next_obs = obs + 0.1 * actions + 0.05 * th.randn(n, 2, 2, generator=generator)
    next_obs[:, 1] += effect * actions[:, 0]
    return obs, actions, next_obs


def train(estimator: CausalInfluenceEstimator, data, n_steps: int, batch_size: int = 256, seed: int = 0) -> None:
    obs, actions, next_obs = data
    generator = th.Generator().manual_seed(seed)
    for _ in range(n_steps):
        index = th.randint(len(obs), (batch_size,), generator=generator)
        estimator.train_step(obs[index], actions[index], next_obs[index])


def test_membership_is_a_fixed_function_of_the_transition():
    obs, actions, next_obs = transitions(20_000, 0)
    first = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL).action_validation
    second = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=1, **SMALL).action_validation
    assert first is not None and second is not None
    heldout = first.is_heldout(obs, actions, next_obs)
    assert abs(heldout.float().mean().item() - 0.1) < 0.01
    # Another estimator, and the same transitions in another order and batch, give the same answer.
    th.testing.assert_close(second.is_heldout(obs, actions, next_obs), heldout)
    permutation = th.randperm(len(obs), generator=th.Generator().manual_seed(2))[:777]
    th.testing.assert_close(
        first.is_heldout(obs[permutation], actions[permutation], next_obs[permutation]), heldout[permutation]
    )


def test_heldout_transitions_are_never_fitted():
    data = transitions(512, 0, effect=0.5)
    validated = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL)
    plain = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, heldout_fraction=0.0, **SMALL)
    assert validated.action_validation is not None
    heldout = validated.action_validation.is_heldout(*data)
    assert 0 < heldout.sum() < len(heldout)
    # A batch of held-out transitions only: kept for validation, no gradient step.
    before = {name: value.clone() for name, value in validated.forward_model.named_parameters()}
    validated.train_step(*(x[heldout] for x in data))
    for name, value in validated.forward_model.named_parameters():
        th.testing.assert_close(value, before[name])
    assert validated.action_validation.heldout is not None
    th.testing.assert_close(validated.action_validation.heldout[1], data[0][heldout])
    # A mixed batch: the step is the one a plain estimator takes on its other transitions, with the same
    # normalisation statistics (which, taking no target into account, see the whole batch).
    validated.train_step(*data)
    obs, actions, next_obs = data
    model = plain.forward_model
    model.update_normalization(obs[heldout], model.select_target(next_obs[heldout]))
    model.update_normalization(obs, model.select_target(next_obs))
    plain._train_forward_model(obs[~heldout], actions[~heldout], next_obs[~heldout], None)
    reference = dict(model.named_parameters())
    for name, value in validated.forward_model.named_parameters():
        th.testing.assert_close(value, reference[name])


def test_decay_rises_where_the_action_does_not_generalize_and_stays_where_it_does():
    estimator = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL)
    train(estimator, transitions(4000, 0, effect=0.5), 800)
    validation = estimator.action_validation
    assert validation is not None and validation.n_steps == 800
    # Pairs are ordered (0 -> 1), (1 -> 0).
    decay_real, decay_none = validation.action_weight_decay.tolist()
    assert decay_real <= 3.0 * 1.25  # the base decay, or one step above it
    assert decay_none >= 3.0 * 1.25**8  # raised at most of the 16 validations
    assert validation.last_gain is not None and validation.last_gain[0] > 0.05
    # What the decay is for: the pair without influence reports nearly none, the other keeps its CI
    # (measured: 1.5e-6 against 0.25 nats; one fixed decay leaves 3e-4, the next test).
    ci = estimator.influence(transitions(500, 1)[0])
    assert ci[:, 0, 1].mean() > 0.2
    assert ci[:, 1, 0].mean() < 1e-4 * ci[:, 0, 1].mean()


def test_fixed_decay_keeps_the_accidental_action_dependence():
    # Same data and steps with one fixed decay for both pairs: the pair without influence keeps more.
    data, states = transitions(4000, 0, effect=0.5), transitions(500, 1)[0]
    ratios = []
    for heldout_fraction in (0.1, 0.0):
        estimator = CausalInfluenceEstimator(
            2, 2, 2, estimator="gaussian_kl", seed=0, heldout_fraction=heldout_fraction, **SMALL
        )
        train(estimator, data, 800)
        ci = estimator.influence(states)
        ratios.append((ci[:, 1, 0].mean() / ci[:, 0, 1].mean()).item())
    assert ratios[1] > 30 * ratios[0]  # measured: 1.2e-3 against 6e-6


def test_only_the_newest_distinct_heldout_transitions_are_kept():
    validation = HeldoutActionValidation(2, 12, ActionValidationConfig(heldout_size=256), base_decay=3.0)
    values = th.arange(1000, dtype=th.float32).view(-1, 1)
    keys = values.view(-1).double() / 1000
    for start in range(0, 1000, 100):
        # Each batch also repeats a transition of its own and two already kept (a replay buffer's batches do).
        index = th.cat([th.arange(start, start + 100), th.tensor([start, max(start - 1, 0), max(start - 2, 0)])])
        validation.add(keys[index], values[index])
    assert validation.heldout is not None
    th.testing.assert_close(validation.heldout[1].view(-1), th.arange(744, 1000, dtype=th.float32))
    th.testing.assert_close(validation.heldout[0], keys[744:])


def test_the_decays_travel_with_the_state_dict():
    estimator = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL)
    train(estimator, transitions(2000, 0, effect=0.5), 300)
    state = estimator.state_dict()
    assert "action_validation.action_weight_decay" in state
    assert not any("membership" in key for key in state)  # fixed by construction, not saved
    restored = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL)
    restored.load_state_dict(state)
    assert restored.action_validation is not None and estimator.action_validation is not None
    th.testing.assert_close(restored.action_validation.action_weight_decay, estimator.action_validation.action_weight_decay)
    plain = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", heldout_fraction=0.0, **SMALL)
    assert plain.action_validation is None and "action_validation.action_weight_decay" not in plain.state_dict()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"heldout_fraction": 1.0}, "heldout_fraction"),
        ({"heldout_fraction": -0.1}, "heldout_fraction"),
        ({"heldout_size": 10}, "heldout_size"),
        ({"decay_validation_interval": 0}, "decay_validation_interval"),
        ({"max_forward_model_weight_decay": 1.0}, "max_forward_model_weight_decay"),
        ({"forward_model_weight_decay": 0.0}, "forward_model_weight_decay"),
        ({"max_forward_model_weight_decay": 2000.0}, "forward_model_learning_rate"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CausalInfluenceEstimator(2, 2, 2, **{**SMALL, **kwargs})


def test_whole_groups_are_held_out():
    group = th.arange(100_000) // 25  # 4000 episodes of 25 transitions
    heldout = heldout_groups(group, 0.1)
    per_group = heldout.view(-1, 25)
    assert (per_group == per_group[:, :1]).all()  # a group is held out whole or not at all
    assert abs(per_group[:, 0].float().mean().item() - 0.1) < 0.015
    th.testing.assert_close(heldout_groups(group.flip(0), 0.1), heldout.flip(0))


def test_the_hosts_heldout_mask_decides():
    obs, actions, next_obs = transitions(64, 0, effect=0.5)
    estimator = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, **SMALL)
    before = {name: value.clone() for name, value in estimator.forward_model.named_parameters()}
    estimator.train_step(obs, actions, next_obs, heldout=th.ones(64, dtype=th.bool))
    for name, value in estimator.forward_model.named_parameters():
        th.testing.assert_close(value, before[name])  # all held out: no step
    assert estimator.action_validation is not None and estimator.action_validation.heldout is not None
    assert estimator.action_validation.heldout[1].shape[0] == 64
    with pytest.raises(ValueError, match="heldout must be a bool tensor of shape"):
        estimator.train_step(obs, actions, next_obs, heldout=th.ones(63, dtype=th.bool))
    with pytest.raises(ValueError, match="heldout must be a bool tensor of shape"):
        estimator.train_step(obs, actions, next_obs, heldout=th.ones(64))


def test_scic_holds_out_whole_blocks_of_its_buffer():
    from sb3_scic import SCICMADDPG
    from sb3_scic.scic.bonus import HELDOUT_BLOCK

    model = SCICMADDPG(
        "MlpPolicy",
        "sb3_scic/Navigation3-v0",
        n_samples=8,
        bonus_warmup_updates=2,
        learning_starts=40,
        batch_size=16,
        train_freq=10,
        seed=3,
        estimator_kwargs={"forward_model_net_arch": (16,), "statistics_net_arch": (16,)},
    )
    model.learn(120)
    batch = model.replay_buffer.sample(120)
    heldout = model.intrinsic_reward._heldout(model.intrinsic_reward._insertion_of(batch, model))
    block = model.replay_buffer.insertion_of(batch.indices.cpu().numpy()) // HELDOUT_BLOCK
    th.testing.assert_close(heldout.cpu(), heldout_groups(th.as_tensor(block), 0.1))
