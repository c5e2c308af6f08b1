"""Observation slots that are exactly zero while an entity is out of view, and the influence a Gaussian invents on them.

A synthetic two-agent version of a partially observed task: each agent observes its own position and
the other's relative position, the latter only within VIEW_RADIUS (zeros otherwise), and moves itself a
little with its action. Agent ``i``'s action therefore reaches agent ``j``'s next observation only
through ``j``'s view of ``i``. Replacing the recorded actions by independent noise makes the true
influence exactly zero.
"""

from __future__ import annotations

import math

import pytest
import torch as th

from sb3_scic.influence import CausalInfluenceEstimator, gaussian_mixture_mutual_information

VIEW_RADIUS, STEP, NOISE = 0.3, 0.1, 0.01
SETTINGS = {
    "forward_model_net_arch": (32, 32),
    "n_samples": 32,
    "forward_model_learning_rate": 3e-3,
    "seed": 0,
    "device": "cpu",
}


def observe(positions: th.Tensor) -> th.Tensor:
    """``(B, 2, 2)`` positions -> ``(B, 2, 4)`` observations ``[own position, visible relative position]``."""
    relative = positions.flip(1) - positions
    visible = (relative.norm(dim=-1, keepdim=True) <= VIEW_RADIUS).float()
    return th.cat([positions, relative * visible], dim=-1)


def make_data(n: int, generator: th.Generator) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    positions = th.rand(n, 2, 2, generator=generator) * 2 - 1
    actions = th.rand(n, 2, 2, generator=generator) * 2 - 1
    next_positions = positions + STEP * actions + NOISE * th.randn(n, 2, 2, generator=generator)
    return observe(positions), actions, observe(next_positions)


def mean_influence(estimator: CausalInfluenceEstimator, actions_are_noise: bool, n_steps: int = 400) -> float:
    generator = th.Generator().manual_seed(0)
    obs, actions, next_obs = make_data(20_000, generator)
    if actions_are_noise:
        actions = th.rand(actions.shape, generator=generator) * 2 - 1
    for _ in range(n_steps):
        index = th.randint(len(obs), (256,), generator=generator)
        estimator.train_step(obs[index], actions[index], next_obs[index])
    test_obs, _, _ = make_data(1000, th.Generator().manual_seed(1))
    off_diagonal = ~th.eye(2, dtype=th.bool)
    return estimator.influence(test_obs)[:, off_diagonal].mean().item()


def test_vanishing_atom_gives_the_gaussian_estimate():
    generator = th.Generator().manual_seed(0)
    mean = th.randn(6, 16, 3, generator=generator)
    var = th.rand(6, 16, 3, generator=generator) + 0.1
    plain = gaussian_mixture_mutual_information(mean, var)
    with_atom = gaussian_mixture_mutual_information(mean, var, th.full_like(mean, -40.0))
    assert th.allclose(plain, with_atom, atol=1e-4)


def test_atoms_alone_carry_the_bernoulli_information():
    # Identical Gaussian parts: only the weight of the atom depends on the action.
    n_components = 64
    sign = th.tensor([1.0, -1.0]).repeat(n_components // 2).view(1, n_components, 1)
    zeros, ones = th.zeros_like(sign), th.ones_like(sign)
    # Separated: each component is either (almost) surely zero or (almost) surely not, half and half: log 2.
    separated = gaussian_mixture_mutual_information(zeros, ones, 20.0 * sign)
    assert separated.item() == pytest.approx(math.log(2.0), abs=1e-3)
    # The same atom everywhere: nothing to learn from the action.
    identical = gaussian_mixture_mutual_information(zeros, ones, th.full_like(sign, 1.5))
    assert identical.item() == pytest.approx(0.0, abs=1e-5)


def test_statistics_of_non_zero_values_normalise():
    estimator = CausalInfluenceEstimator(2, 4, 2, estimator="gaussian_kl", **SETTINGS)
    obs, _, next_obs = make_data(4096, th.Generator().manual_seed(2))
    model = estimator.forward_model
    model.update_normalization(obs, model.select_target(next_obs))
    slot = next_obs[:, 0, 2]
    visible = slot[slot != 0].double()
    assert model.target_count[0, 2].item() == len(visible)
    assert model.target_mean[0, 2].item() == pytest.approx(visible.mean().item(), abs=1e-9)
    assert model.target_var[0, 2].item() == pytest.approx(visible.var(unbiased=False).item(), rel=1e-6)
    normalized = model.normalize_target(model.select_target(next_obs))
    assert (normalized[:, 0, 2][slot == 0] == 0).all()
    # A visible value is scaled by the spread of visible values, not squashed to the clip.
    assert normalized[:, 0, 2].abs().max().item() < 0.5 * model.clip_obs
    # The network also reads whether each observation entry is zero.
    inputs = model.normalize_obs(obs)
    assert inputs.shape == (4096, 2, 8) and th.equal(inputs[..., 4:], (obs == 0).float())


def test_no_influence_invented_on_out_of_view_slots():
    recorded = mean_influence(CausalInfluenceEstimator(2, 4, 2, estimator="gaussian_kl", **SETTINGS), False)
    noise = mean_influence(CausalInfluenceEstimator(2, 4, 2, estimator="gaussian_kl", **SETTINGS), True)
    assert noise <= 0.25 * recorded
    # The cause: a plain Gaussian on the same slots reports influence where the truth is zero. Weight
    # decay of the action input (the default, against the action dependence a finite sample fits)
    # also damps these wiggles, so the comparison is made without it (nor its held-out validation), where
    # the atom alone does the work.
    undecayed = {**SETTINGS, "forward_model_weight_decay": 0.0, "heldout_fraction": 0.0}
    atom_noise = mean_influence(CausalInfluenceEstimator(2, 4, 2, estimator="gaussian_kl", **undecayed), True)
    plain_noise = mean_influence(
        CausalInfluenceEstimator(2, 4, 2, estimator="gaussian_kl", point_mass_at_zero=False, **undecayed), True
    )
    assert plain_noise > 1.5 * atom_noise
