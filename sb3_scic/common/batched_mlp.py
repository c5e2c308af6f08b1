"""Stacks of independent MLPs evaluated in one batched matrix multiplication.

MADDPG has one actor and one critic per agent, and SCIC one forward model per ordered pair of agents.
Evaluating them in a Python loop costs one kernel launch per member and layer; stacking the weights as
``(n_members, in_features, out_features)`` and using :func:`torch.baddbmm` evaluates every member at once
and keeps each member's parameters independent (a member's gradient only ever touches its own slice).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch as th
from torch import nn


class BatchedLinear(nn.Module):
    """
    ``n_members`` independent affine layers applied to a stacked input.

    :param n_members: number of independent layers
    :param in_features: input size of each layer
    :param out_features: output size of each layer
    """

    def __init__(self, n_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        if n_members < 1 or in_features < 1 or out_features < 1:
            raise ValueError(
                f"BatchedLinear needs positive sizes, got n_members={n_members}, "
                f"in_features={in_features}, out_features={out_features}"
            )
        self.n_members = n_members
        self.in_features = in_features
        self.out_features = out_features
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_members, 1, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Same initialisation as torch.nn.Linear, member by member.
        bound = 1.0 / math.sqrt(self.in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: input of shape ``(n_members, batch, in_features)``
        :return: output of shape ``(n_members, batch, out_features)``
        """
        return th.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"n_members={self.n_members}, in_features={self.in_features}, out_features={self.out_features}"


class BatchedMLP(nn.Module):
    """
    ``n_members`` independent MLPs with the same architecture, evaluated together.

    :param n_members: number of independent networks
    :param in_features: input size
    :param out_features: output size
    :param net_arch: hidden layer sizes
    :param activation_fn: activation class placed after every hidden layer
    """

    def __init__(
        self,
        n_members: int,
        in_features: int,
        out_features: int,
        net_arch: Sequence[int] = (64, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.n_members = n_members
        self.in_features = in_features
        self.out_features = out_features
        layers: list[nn.Module] = []
        last = in_features
        for width in net_arch:
            layers += [BatchedLinear(n_members, last, width), activation_fn()]
            last = width
        layers.append(BatchedLinear(n_members, last, out_features))
        self.net = nn.Sequential(*layers)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: ``(n_members, batch, in_features)``; extra leading batch dimensions after the
            member dimension are flattened and restored
        :return: ``(n_members, *batch, out_features)``
        """
        if x.dim() == 3:
            return self.net(x)
        batch_shape = x.shape[1:-1]
        out = self.net(x.reshape(x.shape[0], -1, x.shape[-1]))
        return out.reshape(x.shape[0], *batch_shape, self.out_features)


def member_grad_norms(parameters: Iterable[nn.Parameter], n_members: int) -> th.Tensor:
    """
    Gradient L2 norm of each member of stacked parameters (leading dimension ``n_members``).

    :param parameters: parameters whose first dimension indexes the members
    :param n_members: number of members
    :return: tensor of shape ``(n_members,)``
    """
    squares: th.Tensor | None = None
    for param in parameters:
        if param.grad is None:
            continue
        if param.shape[0] != n_members:
            raise ValueError(f"Parameter of shape {tuple(param.shape)} is not stacked over {n_members} members")
        sq = param.grad.detach().reshape(n_members, -1).pow(2).sum(dim=1)
        squares = sq if squares is None else squares + sq
    if squares is None:
        return th.zeros(n_members)
    return squares.sqrt()


def clip_grad_norm_per_member_(parameters: Iterable[nn.Parameter], max_norm: float, n_members: int) -> th.Tensor:
    """
    Clip the gradient norm of every member separately, in place.

    This is what independent per-agent optimisers with ``clip_grad_norm_`` do in the reference MADDPG
    code, expressed on stacked weights.

    :param parameters: stacked parameters (leading dimension ``n_members``)
    :param max_norm: maximal gradient norm of each member
    :param n_members: number of members
    :return: the per-member norms before clipping
    """
    params = [p for p in parameters if p.grad is not None]
    norms = member_grad_norms(params, n_members)
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for param in params:
        assert param.grad is not None
        param.grad.mul_(scale.view(n_members, *([1] * (param.dim() - 1))).to(param.grad.dtype))
    return norms
