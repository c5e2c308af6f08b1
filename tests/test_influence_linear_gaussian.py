"""Both estimators against the exact conditional mutual information of a linear-Gaussian transition.

Agent 0's action drives agent 1's next observation, s'^1 = C s^0 + GAIN a^0 + SIGMA * noise, and the
uniform intervention draws a^0 ~ U[-1, 1]. Given s^0 the shift C s^0 is a constant, so
CI^{01} = I(S'^1; A^0 | S^0 = s) = h(GAIN A + SIGMA Z) - h(SIGMA Z) for every s: the information a uniform
input carries through an additive Gaussian channel. h of the output (a uniform convolved with a
Gaussian) has no closed form and is integrated on a fine grid.

SIGMA is chosen where the closed-form Durrieu et al. approximation is accurate (about +3 % with the exact
Gaussians): in one dimension, for strongly overlapping components, it over-estimates by more than
10 % (see sb3_scic.influence.gaussian_kl), which would be a property of the approximation rather than
of the estimator under test.
"""

import math

import pytest
import torch as th

from sb3_scic.influence import CausalInfluenceEstimator, gaussian_mixture_mutual_information

C, GAIN, SIGMA = 0.5, 1.0, 0.03
GAUSSIAN_KL_TOLERANCE = 0.10
MINE_TOLERANCE = 0.15
FAST = {
    "n_samples": 64,
    "forward_model_net_arch": (32, 32),
    "statistics_net_arch": (32, 32),
    "forward_model_learning_rate": 3e-3,
    "statistics_learning_rate": 3e-3,
    "mine_batch_size": 32,
    "seed": 0,
    "device": "cpu",
}


def exact_mutual_information(gain: float = GAIN, sigma: float = SIGMA, n_points: int = 400_001) -> float:
    """I(GAIN A + SIGMA Z; A) for A ~ U[-1, 1], Z ~ N(0, 1), by trapezoidal integration of h(output)."""
    half_width = gain + 12 * sigma
    y = th.linspace(-half_width, half_width, n_points, dtype=th.float64)
    density = (th.special.ndtr((y + gain) / sigma) - th.special.ndtr((y - gain) / sigma)) / (2 * gain)
    output_entropy = -th.trapezoid(th.special.xlogy(density, density), y).item()
    return output_entropy - 0.5 * math.log(2 * math.pi * math.e * sigma**2)


def make_data(n: int, generator: th.Generator) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    obs = th.rand(n, 2, 1, generator=generator) * 2 - 1
    actions = th.rand(n, 2, 1, generator=generator) * 2 - 1
    next_obs = th.empty(n, 2, 1)
    next_obs[:, 1, 0] = C * obs[:, 0, 0] + GAIN * actions[:, 0, 0] + SIGMA * th.randn(n, generator=generator)
    # Agent 1 has no influence on agent 0.
    next_obs[:, 0, 0] = obs[:, 0, 0] + SIGMA * th.randn(n, generator=generator)
    return obs, actions, next_obs


def train(estimator: CausalInfluenceEstimator, n_steps: int, batch_size: int = 256) -> CausalInfluenceEstimator:
    generator = th.Generator().manual_seed(1)
    obs, actions, next_obs = make_data(20_000, generator)
    for _ in range(n_steps):
        index = th.randint(len(obs), (batch_size,), generator=generator)
        estimator.train_step(obs[index], actions[index], next_obs[index])
    return estimator


def mean_influence(estimator: CausalInfluenceEstimator) -> tuple[float, float]:
    obs, _, _ = make_data(1000, th.Generator().manual_seed(2))
    influence = estimator.influence(obs)
    return influence[:, 0, 1].mean().item(), influence[:, 1, 0].mean().item()


@pytest.fixture(scope="module")
def exact() -> float:
    return exact_mutual_information()


def test_exact_reference_is_converged_and_within_analytic_bounds(exact):
    assert exact == pytest.approx(exact_mutual_information(n_points=100_001), abs=1e-6)
    # Entropy power: h(GAIN A + noise) >= h(GAIN A) = log(2 GAIN). Capacity: Gaussian input maximises I.
    lower = math.log(2 * GAIN) - 0.5 * math.log(2 * math.pi * math.e * SIGMA**2)
    upper = 0.5 * math.log(1 + GAIN**2 / 3 / SIGMA**2)
    assert lower < exact < upper


def test_closed_form_with_the_true_gaussians(exact):
    # No learning: the true predictive Gaussians of K uniform candidates, for 2000 states.
    generator = th.Generator().manual_seed(3)
    candidates = th.rand(2000, 64, 1, generator=generator) * 2 - 1
    estimate = gaussian_mixture_mutual_information(GAIN * candidates, th.full_like(candidates, SIGMA**2))
    assert estimate.mean().item() == pytest.approx(exact, rel=GAUSSIAN_KL_TOLERANCE)


def test_gaussian_kl_matches_exact_cmi(exact):
    estimator = train(CausalInfluenceEstimator(2, 1, 1, estimator="gaussian_kl", **FAST), n_steps=400)
    forward, backward = mean_influence(estimator)
    assert forward == pytest.approx(exact, rel=GAUSSIAN_KL_TOLERANCE)
    assert backward < 0.02 * exact


def test_mine_matches_exact_cmi(exact):
    estimator = train(CausalInfluenceEstimator(2, 1, 1, estimator="mine", **FAST), n_steps=500)
    forward, backward = mean_influence(estimator)
    assert forward == pytest.approx(exact, rel=MINE_TOLERANCE)
    assert backward < 0.05 * exact


@pytest.mark.slow
@pytest.mark.parametrize("estimator_name", ["mine", "gaussian_kl"])
def test_default_configuration_matches_exact_cmi(exact, estimator_name):
    estimator = train(CausalInfluenceEstimator(2, 1, 1, estimator=estimator_name, seed=0, device="cpu"), n_steps=3000)
    forward, backward = mean_influence(estimator)
    assert forward == pytest.approx(exact, rel=0.10)
    assert backward < 0.05 * exact
