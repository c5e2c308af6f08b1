"""Reductions in the log domain that stay clear of denormal floats, and the random subsets of a batch.

On x86 CPUs, arithmetic on denormal floats (below about 1e-38 in float32) takes a slow microcode
path, about a hundred times slower than normal floats. ``exp`` of a very negative number, as happens
in a log-sum-exp over widely spread terms (pairwise KLs of sharp Gaussians, MINE statistics), lands
exactly there, and one such reduction then costs more than the networks. Raising every term to at
least ``max - 60`` changes the result by less than ``n * exp(-60)`` relative (far below float32
precision) and keeps every ``exp`` normal, without touching the process-wide denormal mode.
"""

from __future__ import annotations

import math

import torch as th

_LOG_SUM_EXP_FLOOR = 60.0


def logsumexp(x: th.Tensor, dim: int | tuple[int, ...]) -> th.Tensor:
    """
    ``log(sum(exp(x)))`` over ``dim``, as :func:`torch.logsumexp` but without denormal intermediates.

    :param x: Input tensor (finite).
    :param dim: Dimension(s) to reduce.
    :return: The reduced tensor.
    """
    floor = x.detach().amax(dim=dim, keepdim=True) - _LOG_SUM_EXP_FLOOR
    return th.logsumexp(th.maximum(x, floor), dim=dim)


def log_mean_exp(x: th.Tensor, dim: int | tuple[int, ...]) -> th.Tensor:
    """
    ``log(mean(exp(x)))`` over ``dim``.

    :param x: Input tensor (finite).
    :param dim: Dimension(s) to reduce.
    :return: The reduced tensor.
    """
    dims = (dim,) if isinstance(dim, int) else dim
    count = math.prod(x.shape[d] for d in dims)
    return logsumexp(x, dims) - math.log(count)


def random_subset(batch_size: int, size: int, generator: th.Generator | None, device: th.device) -> th.Tensor:
    """
    Indices of ``size`` distinct rows out of ``batch_size``, in random order.

    :param batch_size: Number of rows to choose from.
    :param size: Number of rows chosen (at most ``batch_size``).
    :param generator: Generator of the permutation; the global one if ``None``.
    :param device: Device of the generator and of the indices.
    :return: ``(size,)`` long tensor.
    """
    return th.randperm(batch_size, generator=generator, device=device)[:size]
