"""Both estimators recover a known, situation-dependent influence structure.

Two agents on a plane. Each observes its own position and the other's relative position, and moves
itself a little. Agent 0's action also pushes agent 1, but only while the two are within RADIUS of
each other; agent 1 never affects agent 0. The target is the own-position part of the next
observation (the relative part of agent 1's observation would reveal agent 0's own move everywhere).
So CI^{01} must be large inside the radius and near zero outside it, and CI^{10} near zero everywhere.
"""

import math

import pytest
import torch as th

from sb3_scic.influence import CausalInfluenceEstimator

RADIUS = 0.5
SELF_STEP, PUSH, NOISE = 0.1, 0.5, 0.05
DISCRETE_MOVES = th.tensor([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
MIN_RATIO = 5.0
CONFIGS = {
    # n_steps, batch size, estimator settings
    "box": (800, 128, {"action_dim": 2, "forward_model_net_arch": (32, 32), "statistics_net_arch": (32, 32)}),
    "discrete": (600, 512, {"action_dim": 5, "forward_model_net_arch": (64, 64), "statistics_net_arch": (32, 32)}),
}
COMMON = {
    "n_samples": 32,
    "target_slice": slice(0, 2),
    "forward_model_learning_rate": 3e-3,
    "statistics_learning_rate": 3e-3,
    "mine_batch_size": 64,
    "seed": 0,
    "device": "cpu",
}


def make_data(n: int, action_type: str, generator: th.Generator):
    p0 = th.rand(n, 2, generator=generator) * 2 - 1
    # Distances uniform on [0, 2 RADIUS]: half of the pairs interact.
    distance = th.rand(n, generator=generator) * 2 * RADIUS
    angle = th.rand(n, generator=generator) * 2 * math.pi
    p1 = p0 + distance[:, None] * th.stack([angle.cos(), angle.sin()], dim=-1)
    if action_type == "box":
        actions = th.rand(n, 2, 2, generator=generator) * 2 - 1
        moves = actions
    else:
        categories = th.randint(len(DISCRETE_MOVES), (n, 2), generator=generator)
        actions = th.nn.functional.one_hot(categories, len(DISCRETE_MOVES)).float()
        moves = DISCRETE_MOVES[categories]
    inside = (distance < RADIUS).float()[:, None]
    q0 = p0 + SELF_STEP * moves[:, 0] + NOISE * th.randn(n, 2, generator=generator)
    q1 = p1 + SELF_STEP * moves[:, 1] + PUSH * inside * moves[:, 0] + NOISE * th.randn(n, 2, generator=generator)
    obs = th.stack([th.cat([p0, p1 - p0], dim=-1), th.cat([p1, p0 - p1], dim=-1)], dim=1)
    next_obs = th.stack([th.cat([q0, q1 - q0], dim=-1), th.cat([q1, q0 - q1], dim=-1)], dim=1)
    return obs, actions, next_obs, distance


@pytest.fixture(scope="module", params=["box", "discrete"])
def trained(request):
    """A MINE estimator trained on the data set, and a closed-form one sharing its forward model."""
    action_type = request.param
    n_steps, batch_size, config = CONFIGS[action_type]
    generator = th.Generator().manual_seed(0)
    obs, actions, next_obs, _ = make_data(20_000, action_type, generator)
    mine = CausalInfluenceEstimator(2, 4, estimator="mine", action_type=action_type, **config, **COMMON)
    for _ in range(n_steps):
        index = th.randint(len(obs), (batch_size,), generator=generator)
        mine.train_step(obs[index], actions[index], next_obs[index])
    closed_form = CausalInfluenceEstimator(2, 4, estimator="gaussian_kl", action_type=action_type, **config, **COMMON)
    closed_form.forward_model.load_state_dict(mine.forward_model.state_dict())
    test_obs, _, _, distance = make_data(2000, action_type, th.Generator().manual_seed(1))
    return {"mine": mine, "gaussian_kl": closed_form}, test_obs, distance


@pytest.mark.parametrize("estimator_name", ["mine", "gaussian_kl"])
def test_influence_only_within_radius_and_only_from_agent_0(trained, estimator_name):
    estimators, obs, distance = trained
    influence = estimators[estimator_name].influence(obs)
    inside = influence[distance < 0.7 * RADIUS, 0, 1].mean().item()
    outside = influence[distance > 1.3 * RADIUS, 0, 1].mean().item()
    reverse = influence[:, 1, 0].mean().item()
    # Pushing by PUSH * U[-1, 1]^2 (or 4 of 5 discrete moves) through small noise: clearly informative.
    assert inside > 0.5
    assert inside > MIN_RATIO * outside
    assert inside > MIN_RATIO * reverse
    # The situation decides, state by state, not only on average.
    per_state = influence[:, 0, 1]
    assert (per_state[distance < 0.7 * RADIUS] > per_state[distance > 1.3 * RADIUS].max()).float().mean() > 0.5
