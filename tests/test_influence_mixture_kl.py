"""The Durrieu et al. mixture-KL core shared by the closed-form estimator and the social-influence bonus."""

import math

import torch as th

from sb3_scic.influence import durrieu_mixture_kl, gaussian_log_self_overlap, gaussian_mixture_mutual_information
from sb3_scic.influence.gaussian_kl import pairwise_gaussian_kl, pairwise_log_overlap


def test_self_overlap_of_unit_gaussians() -> None:
    # N(mu; mu, 2 I) in D dimensions is (4 pi)^(-D / 2).
    assert math.isclose(gaussian_log_self_overlap(th.ones(3)).item(), -1.5 * math.log(4.0 * math.pi), rel_tol=1e-6)
    th.testing.assert_close(gaussian_log_self_overlap(th.full((2, 1), 0.25)), th.full((2,), -0.5 * math.log(math.pi)))


def test_two_unit_gaussians_by_hand() -> None:
    # f = g_1 = N(0, 1), g_2 = N(d, 1): KL(f || g) = [0, d^2 / 2], log t_fl = log z_ff + [0, -d^2 / 4].
    d = 1.5
    log_self = -0.5 * math.log(4.0 * math.pi)
    pair_kl = th.tensor([0.0, d * d / 2.0])
    log_overlap = th.tensor([log_self, log_self - d * d / 4.0])
    expected = -0.5 * (math.log((1.0 + math.exp(-d * d / 2.0)) / 2.0) + math.log((1.0 + math.exp(-d * d / 4.0)) / 2.0))
    estimate = durrieu_mixture_kl(th.tensor(log_self), pair_kl, log_overlap)
    assert estimate.shape == ()
    assert math.isclose(estimate.item(), expected, rel_tol=1e-6)


def test_limits_identical_and_far_apart() -> None:
    # One component against K copies of itself: 0; against itself and K - 1 far-away ones: log K.
    k = 4
    log_self = th.zeros(2)
    identical = durrieu_mixture_kl(log_self, th.zeros(2, k), th.zeros(2, k))
    th.testing.assert_close(identical, th.zeros(2), atol=1e-6, rtol=0.0)
    far_kl = th.tensor([[0.0] + [1e4] * (k - 1)] * 2)
    far_overlap = th.tensor([[0.0] + [-1e4] * (k - 1)] * 2)
    th.testing.assert_close(durrieu_mixture_kl(log_self, far_kl, far_overlap), th.full((2,), math.log(k)))


def test_closed_form_estimator_is_the_mean_of_the_core_over_components() -> None:
    generator = th.Generator().manual_seed(0)
    mean = th.randn(3, 6, 2, generator=generator)
    var = 0.1 + th.rand(3, 6, 2, generator=generator)
    core = durrieu_mixture_kl(gaussian_log_self_overlap(var), pairwise_gaussian_kl(mean, var), pairwise_log_overlap(mean, var))
    assert th.equal(core.mean(dim=-1), gaussian_mixture_mutual_information(mean, var, clip_at_zero=False))
