"""The behaviour context: confounding by the behaviour policy removed, ages from the buffer, argument checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_scic import SCICMADDPG
from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel

FAST = dict(learning_starts=40, batch_size=16, train_freq=10, seed=3)
SMALL_ESTIMATOR = dict(forward_model_net_arch=(16,), statistics_net_arch=(16,))


def two_policies(n: int, generator: th.Generator) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """
    Two agents that each move only themselves, under two behaviour policies: true CI exactly 0.

    Half the transitions come from a policy that pushes both agents the same way (plus noise), the other half
    from uniform actions. Which policy acted shows in a^0 and predicts a^1, hence agent 1's next position.
    The context is the age: 0 for the pushing policy (the newest), 1 for the uniform one.
    """
    position = th.rand(n, 2, 2, generator=generator) * 2 - 1
    newest = th.rand(n, generator=generator) < 0.5
    uniform = th.rand(n, 2, 2, generator=generator) * 2 - 1
    pushing = (0.7 + 0.1 * th.randn(n, 2, 2, generator=generator)).clamp(-1, 1)
    actions = th.where(newest[:, None, None], pushing, uniform)
    next_position = position + 0.3 * actions + 0.02 * th.randn(n, 2, 2, generator=generator)
    return position, actions, next_position, (~newest).float().unsqueeze(1)


@pytest.mark.parametrize("estimator_name", ["gaussian_kl", "mine"])
def test_context_removes_the_behaviour_policys_influence(estimator_name: str) -> None:
    obs, actions, next_obs, age = two_policies(10_000, th.Generator().manual_seed(0))
    test_obs = two_policies(1000, th.Generator().manual_seed(1))[0]
    influence = {}
    for with_age in (False, True):
        estimator = CausalInfluenceEstimator(
            2, 2, 2, estimator=estimator_name, context_dim=int(with_age), mine_batch_size=16, seed=0, device="cpu"
        )
        generator = th.Generator().manual_seed(0)
        for _ in range(600):
            index = th.randint(len(obs), (256,), generator=generator)
            estimator.train_step(obs[index], actions[index], next_obs[index], context=age[index] if with_age else None)
        ci = estimator.influence(test_obs)
        influence[with_age] = (ci[:, 0, 1].mean().item() + ci[:, 1, 0].mean().item()) / 2
    # Measured: 0.017 without the age and 0.0018 with it (gaussian_kl), 0.011 and 0.0012 (MINE).
    assert influence[False] > 0.008
    assert influence[True] < influence[False] / 4


def test_context_arguments_are_checked() -> None:
    plain = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", seed=0, device="cpu")
    with_context = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", context_dim=1, seed=0, device="cpu")
    obs, actions = th.zeros(4, 2, 2), th.zeros(4, 2, 2)
    with pytest.raises(ValueError, match="context_dim=0"):
        plain.train_step(obs, actions, obs, context=th.zeros(4, 1))
    with pytest.raises(ValueError, match=r"context must have shape \(4, 1\)"):
        with_context.train_step(obs, actions, obs, context=th.zeros(4, 2))
    with pytest.raises(ValueError, match="context contains NaN"):
        with_context.train_step(obs, actions, obs, context=th.full((4, 1), float("nan")))
    with pytest.raises(ValueError, match="context_dim"):
        PairwiseGaussianForwardModel(2, 2, 2, [0, 1], context_dim=-1)


def test_a_missing_context_is_context_zero() -> None:
    model = PairwiseGaussianForwardModel(2, 2, 2, [0, 1], context_dim=1)
    pair_obs, pair_actions = th.randn(2, 5, 4), th.randn(2, 5, 3, 2)
    for part, zero_part in zip(model(pair_obs, pair_actions), model(pair_obs, pair_actions, th.zeros(5, 1)), strict=True):
        th.testing.assert_close(part, zero_part)
    assert not th.allclose(model(pair_obs, pair_actions).mean, model(pair_obs, pair_actions, th.ones(5, 1)).mean)


def test_scic_gives_each_transition_its_age_in_the_buffer() -> None:
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", n_samples=8, estimator_kwargs=SMALL_ESTIMATOR, **FAST)
    model.learn(200)
    buffer = model.replay_buffer
    assert buffer.n_added == 200
    batch = buffer._get_samples(np.array([0, 99, 199]))
    age = model.intrinsic_reward._behaviour_context(model.intrinsic_reward._insertion_of(batch, model), model)
    assert age is not None
    # Ages in env steps (199, 100 and 0 steps ago) over the oldest one held.
    th.testing.assert_close(age.squeeze(1), th.tensor([1.0, 100 / 199, 0.0]))
    off = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", behaviour_context=False, n_samples=8, **FAST)
    assert off.intrinsic_reward.estimator.forward_model.context_dim == 0
    assert off.intrinsic_reward._behaviour_context(off.intrinsic_reward._insertion_of(batch, off), off) is None

