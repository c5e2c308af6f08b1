"""Closed-form mutual information of a Gaussian forward model under a Monte-Carlo action mixture.

With candidate actions ``a_1..a_K`` drawn from the intervention distribution and Gaussian predictions
``N_k = p(s' | s, a_k)``, the marginal is the mixture ``g = (1/K) sum_k N_k`` and

    I(S'; A | S = s) ~= (1/K) sum_k KL(N_k || g).

The KL from a Gaussian to a Gaussian mixture has no closed form; we use the approximation of
Durrieu, Thiran and Kelly (2012), "Lower and upper bounds for approximation of the Kullback-Leibler
divergence between Gaussian mixture models": the mean of their variational upper bound and their
product-of-Gaussians lower bound. With ``f = N_k`` (a single component) they read

    upper:  U_k = log z_kk + H(N_k) - log (1/K) sum_l exp(-KL(N_k || N_l))
    lower:  L_k =          - H(N_k) - log (1/K) sum_l t_kl

where ``t_kl = N(mu_k; mu_l, Sigma_k + Sigma_l)`` is the overlap integral of ``N_k`` and ``N_l`` and
``z_kk = t_kk``. Both bound the self term ``E_f[log f]`` as well as the cross term, and in the mean
those bounds are what make the approximation exact in both limits (identical components: 0; far
apart: ``log K``). In particular a target dimension on which all components agree contributes
exactly nothing, whatever its size. (Using the exact self term ``-H(N_k)`` instead would shift the
lower bound by ``0.5 log(2 / e)`` per such dimension and bias the estimate far below zero for
high-dimensional targets.)

The mean of the bounds is an approximation, not a bound: between the limits, for strongly
overlapping components in one dimension, it over-estimates by up to a few tens of percent.
Both bounds use only pairwise Gaussian quantities, so the estimate is deterministic given the
forward model's predictions.

Components may also carry an atom at zero in every dimension (``p0 * delta_0 + (1 - p0) * N``, see
``sb3_scic.influence.forward_model``). Densities are then taken with respect to Lebesgue measure plus
a unit atom at zero, and since components still factorise over dimensions, the pairwise KL and the
overlap stay sums over dimensions of closed forms:

    KL_d(k || l) = p_k log(p_k / p_l) + q_k log(q_k / q_l) + q_k KL(N_k || N_l)     (q = 1 - p)
    t_d(k, l)    = p_k p_l + q_k q_l N(mu_k; mu_l, v_k + v_l)

and both limits above still hold.
"""

from __future__ import annotations

import math

import torch as th
from torch.nn import functional as F

from sb3_scic.common.chunking import chunk_elements
from sb3_scic.influence.numerics import logsumexp


def pairwise_gaussian_kl(mean: th.Tensor, var: th.Tensor) -> th.Tensor:
    """
    ``KL(N_k || N_l)`` between all components of diagonal Gaussians, with two batched matmuls.

    :param mean: Means ``(G, K, D)``.
    :param var: Variances ``(G, K, D)``.
    :return: ``(G, K, K)`` with ``[g, k, l] = KL(N(mean[g, k], var[g, k]) || N(mean[g, l], var[g, l]))``.
    """
    # Expanding (mu_k - mu_l)^2 / v_l turns the K x K x D tensor into matmuls; centring the means
    # (KL is translation invariant) keeps the cancellation in the expansion small.
    mean = mean - mean.mean(dim=-2, keepdim=True)
    inv_var = var.reciprocal()
    log_det = var.log().sum(dim=-1)
    cross = th.bmm(var + mean.square(), inv_var.transpose(1, 2)) - 2.0 * th.bmm(mean, (mean * inv_var).transpose(1, 2))
    quadratic_l = (mean.square() * inv_var).sum(dim=-1)
    pair_kl = 0.5 * (log_det.unsqueeze(1) - log_det.unsqueeze(2) + cross + quadratic_l.unsqueeze(1) - mean.shape[-1])
    pair_kl.diagonal(dim1=-2, dim2=-1).zero_()
    return pair_kl.clamp(min=0.0)


def pairwise_log_overlap(mean: th.Tensor, var: th.Tensor) -> th.Tensor:
    """
    ``log N(mu_k; mu_l, Sigma_k + Sigma_l)``, the log of the overlap integral of every pair of components.

    :param mean: Means ``(G, K, D)``.
    :param var: Variances ``(G, K, D)``.
    :return: ``(G, K, K)`` log overlaps.
    """
    # Sigma_k + Sigma_l does not factorise, so this one needs the (G, K, K, D) tensor; in-place ops
    # keep it to two allocations.
    var_sum = var.unsqueeze(2) + var.unsqueeze(1)
    terms = (mean.unsqueeze(2) - mean.unsqueeze(1)).square_().div_(var_sum)
    terms.add_(var_sum.log_())
    return -0.5 * (terms.sum(dim=-1) + mean.shape[-1] * math.log(2.0 * math.pi))


def pairwise_atom_gaussian_kl(mean: th.Tensor, var: th.Tensor, zero_logit: th.Tensor) -> th.Tensor:
    """
    ``KL(p_k || p_l)`` between all components ``p = p0 delta_0 + (1 - p0) N(mean, var)`` (per dimension).

    :param mean: Means ``(G, K, D)``.
    :param var: Variances ``(G, K, D)``.
    :param zero_logit: Logits of the atom's weight ``p0`` ``(G, K, D)``.
    :return: ``(G, K, K)`` pairwise KLs, summed over dimensions.
    """
    # Every term is a product of a k-only and an l-only factor, so the sum over dimensions is one
    # batched matmul of stacked features; centring the means keeps the expansion's cancellation small.
    mean = mean - mean.mean(dim=-2, keepdim=True)
    log_p, log_q = F.logsigmoid(zero_logit), F.logsigmoid(-zero_logit)
    p, q = log_p.exp(), log_q.exp()
    inv_var = var.reciprocal()
    k_features = th.cat([p, q, q, q * (var + mean.square()), q * mean, q], dim=-1)
    l_features = th.cat(
        [-log_p, -log_q, 0.5 * var.log(), 0.5 * inv_var, -mean * inv_var, 0.5 * mean.square() * inv_var], dim=-1
    )
    self_terms = (p * log_p + q * log_q - 0.5 * q * (var.log() + 1.0)).sum(dim=-1)
    pair_kl = th.bmm(k_features, l_features.transpose(1, 2)) + self_terms.unsqueeze(2)
    pair_kl.diagonal(dim1=-2, dim2=-1).zero_()
    return pair_kl.clamp(min=0.0)


def pairwise_atom_log_overlap(mean: th.Tensor, var: th.Tensor, zero_logit: th.Tensor) -> th.Tensor:
    """
    Log overlap ``log sum_d [p_k p_l + q_k q_l N(mu_k; mu_l, v_k + v_l)]`` of components with an atom at zero.

    :param mean: Means ``(G, K, D)``.
    :param var: Variances ``(G, K, D)``.
    :param zero_logit: Logits of the atom's weight ``p0`` ``(G, K, D)``.
    :return: ``(G, K, K)`` log overlaps.
    """
    log_p, log_q = F.logsigmoid(zero_logit), F.logsigmoid(-zero_logit)
    var_sum = var.unsqueeze(2) + var.unsqueeze(1)
    gaussian = (mean.unsqueeze(2) - mean.unsqueeze(1)).square_().div_(var_sum)
    gaussian.add_(var_sum.log_()).add_(math.log(2.0 * math.pi)).mul_(-0.5)
    gaussian.add_(log_q.unsqueeze(2)).add_(log_q.unsqueeze(1))
    atom = log_p.unsqueeze(2) + log_p.unsqueeze(1)
    return th.logaddexp(atom, gaussian).sum(dim=-1)


def gaussian_log_self_overlap(var: th.Tensor) -> th.Tensor:
    """
    ``log z_ff = log N(mu_f; mu_f, 2 Sigma_f)``, the log self-overlap of diagonal Gaussians.

    :param var: Variances ``(..., D)`` (positive).
    :return: ``(...)``.
    """
    return -0.5 * (th.log(4.0 * math.pi * var)).sum(dim=-1)


def durrieu_mixture_kl(log_self_overlap: th.Tensor, pair_kl: th.Tensor, log_overlap: th.Tensor) -> th.Tensor:
    """
    ``KL(f || (1/K) sum_l g_l)`` from pairwise quantities: the Durrieu et al. (2012) approximation.

    The mean of the variational upper bound and the product-of-Gaussians lower bound (see the module
    docstring); with ``f`` a single component the entropy terms of the two bounds (``+H(f)`` and ``-H(f)``)
    cancel, so what remains is

        0.5 * (log z_ff - log (1/K) sum_l exp(-KL(f || g_l)) - log (1/K) sum_l t_fl).

    Both :func:`gaussian_mixture_mutual_information` (``f`` each of the mixture's own components) and the
    social-influence bonus (``f`` the factual prediction, the ``g_l`` counterfactual ones) reduce to it.

    :param log_self_overlap: ``log z_ff`` ``(...)``.
    :param pair_kl: ``KL(f || g_l)`` for the ``K`` mixture components ``(..., K)``.
    :param log_overlap: ``log t_fl``, the log overlap integral of ``f`` and ``g_l`` ``(..., K)``.
    :return: ``(...)``, not clipped (the approximation can fall slightly below 0 where the truth is 0).
    """
    log_k = math.log(pair_kl.shape[-1])
    upper = log_self_overlap - (logsumexp(-pair_kl, dim=-1) - log_k)
    lower = -(logsumexp(log_overlap, dim=-1) - log_k)
    return 0.5 * (upper + lower)


def _mixture_mutual_information(mean: th.Tensor, var: th.Tensor, zero_logit: th.Tensor | None) -> th.Tensor:
    if zero_logit is None:
        # log z_kk = log N(mu_k; mu_k, 2 Sigma_k), the self-overlap.
        log_self_overlap = gaussian_log_self_overlap(var)
        pair_kl = pairwise_gaussian_kl(mean, var)
        log_overlap = pairwise_log_overlap(mean, var)
    else:
        log_p, log_q = F.logsigmoid(zero_logit), F.logsigmoid(-zero_logit)
        log_self_overlap = th.logaddexp(2.0 * log_p, 2.0 * log_q - 0.5 * th.log(4.0 * math.pi * var)).sum(dim=-1)
        pair_kl = pairwise_atom_gaussian_kl(mean, var, zero_logit)
        log_overlap = pairwise_atom_log_overlap(mean, var, zero_logit)
    return durrieu_mixture_kl(log_self_overlap, pair_kl, log_overlap).mean(dim=-1)


def gaussian_mixture_mutual_information(
    mean: th.Tensor, var: th.Tensor, zero_logit: th.Tensor | None = None, clip_at_zero: bool = True
) -> th.Tensor:
    """
    ``(1/K) sum_k KL(N_k || (1/K) sum_l N_l)`` for diagonal Gaussians, with the Durrieu et al. (2012) approximation.

    :param mean: Component means ``(..., K, D)``.
    :param var: Component variances ``(..., K, D)`` (positive).
    :param zero_logit: Logits ``(..., K, D)`` of an atom at zero in every dimension of every component
        (``sigmoid(zero_logit) * delta_0 + (1 - sigmoid(zero_logit)) * N(mean, var)``); plain Gaussians if ``None``.
    :param clip_at_zero: Clip the estimate at 0 from below (the lower bound can be negative; the mutual
        information cannot).
    :return: The estimate for every leading index, ``(...)``. It never exceeds ``log K``.
    """
    if mean.shape != var.shape or mean.dim() < 2:
        raise ValueError(f"mean and var must share a shape (..., K, D), got {tuple(mean.shape)} and {tuple(var.shape)}")
    if zero_logit is not None and zero_logit.shape != mean.shape:
        raise ValueError(f"zero_logit must have the shape of mean {tuple(mean.shape)}, got {tuple(zero_logit.shape)}")
    leading = mean.shape[:-2]
    n_components, dim = mean.shape[-2:]
    flat_mean = mean.reshape(-1, n_components, dim).float()
    flat_var = var.reshape(-1, n_components, dim).float()
    flat_logit = None if zero_logit is None else zero_logit.reshape(-1, n_components, dim).float()
    # The largest temporary of a chunk, the (rows, K, K, D) tensor of the overlap term, within the shared budget.
    rows = max(1, chunk_elements(mean.device) // (n_components * n_components * dim))
    parts = [
        _mixture_mutual_information(
            flat_mean[start : start + rows],
            flat_var[start : start + rows],
            None if flat_logit is None else flat_logit[start : start + rows],
        )
        for start in range(0, flat_mean.shape[0], rows)
    ]
    estimate = th.cat(parts) if parts else flat_mean.new_zeros(0)
    return (estimate.clamp(min=0.0) if clip_at_zero else estimate).reshape(leading)
