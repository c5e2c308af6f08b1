"""Stacks of independent small networks evaluated with one batched matrix product.

MADDPG has one actor and one critic per agent, and SCIC one forward model and one statistics network per
ordered pair of agents. Looping over them in Python would launch one tiny matmul per member and layer;
stacking the weights of all members and calling :func:`torch.baddbmm` once per layer keeps the cost
independent of the number of Python-level operations, and each member's gradient touches only its own
slice of the weights.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch as th
from torch import nn


class BatchedLinear(nn.Module):
    """
    ``n_members`` independent affine maps ``y_m = x_m W_m + b_m`` computed with one batched matmul.

    :param n_members: Number of independent layers (one per agent, or per ordered pair of agents).
    :param in_features: Input size of every member.
    :param out_features: Output size of every member.
    :param bias: Whether each member has a bias.
    :param fan_in: Fan-in used for the initialisation scale. Defaults to ``in_features``; a layer that
        is one part of a larger (factorised) input layer passes the fan-in of the whole layer so that
        the sum of the parts is initialised like a single ``nn.Linear``.
    """

    def __init__(
        self,
        n_members: int,
        in_features: int,
        out_features: int,
        bias: bool = True,
        fan_in: int | None = None,
    ) -> None:
        super().__init__()
        if n_members < 1 or in_features < 1 or out_features < 1:
            raise ValueError(
                f"n_members, in_features and out_features must be positive, got {n_members}, {in_features}, {out_features}"
            )
        self.n_members = n_members
        self.in_features = in_features
        self.out_features = out_features
        self.fan_in = in_features if fan_in is None else fan_in
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features))
        self.bias: nn.Parameter | None = nn.Parameter(th.empty(n_members, 1, out_features)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Same distribution as ``nn.Linear``'s default (kaiming_uniform with a=sqrt(5)), member by member.
        bound = 1.0 / math.sqrt(self.fan_in)
        nn.init.uniform_(self.weight, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: Input of shape ``(n_members, *batch_shape, in_features)``.
        :return: Output of shape ``(n_members, *batch_shape, out_features)``.
        """
        batch_shape = x.shape[1:-1]
        flat = x.reshape(self.n_members, -1, self.in_features)
        if self.bias is None:
            out = th.bmm(flat, self.weight)
        else:
            out = th.baddbmm(self.bias, flat, self.weight)
        return out.reshape(self.n_members, *batch_shape, self.out_features)

    def extra_repr(self) -> str:
        return (
            f"n_members={self.n_members}, in_features={self.in_features}, out_features={self.out_features}, "
            f"bias={self.bias is not None}"
        )


def make_activation(activation_fn: type[nn.Module]) -> nn.Module:
    """
    Instantiate an activation, in place when that is safe.

    Hidden tensors here are ``M * B * K * width`` elements; writing the activation into the tensor it
    reads avoids one large allocation per layer, which dominates the cost on CPU. ReLU-like
    activations compute their gradient from their output, and every tensor they act on is a fresh
    matmul or sum output that nothing else needs, so in place is correct under autograd too.

    :param activation_fn: Activation class.
    :return: An instance, with ``inplace=True`` for ``nn.ReLU`` and ``nn.LeakyReLU``.
    """
    if activation_fn in (nn.ReLU, nn.LeakyReLU):
        return activation_fn(inplace=True)
    return activation_fn()


class BatchedMLP(nn.Module):
    """
    ``n_members`` independent MLPs with identical architecture, evaluated together.

    :param n_members: Number of independent networks.
    :param in_features: Input size of every member.
    :param out_features: Output size of every member.
    :param net_arch: Hidden layer sizes.
    :param activation_fn: Activation between layers (none after the last layer).
    """

    def __init__(
        self,
        n_members: int,
        in_features: int,
        out_features: int,
        net_arch: Sequence[int] = (),
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.n_members = n_members
        self.in_features = in_features
        self.out_features = out_features
        layers: list[nn.Module] = []
        last = in_features
        for width in net_arch:
            layers += [BatchedLinear(n_members, last, width), make_activation(activation_fn)]
            last = width
        layers.append(BatchedLinear(n_members, last, out_features))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: Input of shape ``(n_members, *batch_shape, in_features)``.
        :return: Output of shape ``(n_members, *batch_shape, out_features)``.
        """
        return self.layers(x)

    def forward_unhooked(self, x: th.Tensor) -> th.Tensor:
        """
        :meth:`forward` with each layer's ``forward`` called directly: the same operations on the same tensors,
        without ``nn.Module``'s dispatch (a few microseconds per layer, more than a layer's arithmetic at batch
        1). For acting one env step at a time; forward hooks on the layers do not run.

        :param x: Input of shape ``(n_members, *batch_shape, in_features)``.
        :return: Output of shape ``(n_members, *batch_shape, out_features)``.
        """
        for layer in self.layers:
            x = layer.forward(x)
        return x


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
