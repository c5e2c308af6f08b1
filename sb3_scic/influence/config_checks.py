"""
Checks of the fields of the estimator components' configs, run when a config is made.

A config is a frozen dataclass; its ``__post_init__`` runs :func:`check_fields` with a table
``{field: check}`` (the checks of :mod:`sb3_scic.common.validation` and the few below), so that a bad value
fails where it is given, with a ``ValueError`` naming ``Config.field``, rather than deep in torch.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from typing import Any

from torch import nn

from sb3_scic.common.validation import Check, integer, optional, real


def flag() -> Check:
    """``True`` or ``False``: a string such as ``'false'`` from a YAML file would be truthy, so it is refused."""

    def check(name: str, value: Any) -> None:
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be True or False, got {value!r}")

    return check


def layer_sizes() -> Check:
    """A non-empty sequence of positive integer layer sizes (a list from YAML, or a tuple)."""

    def check(name: str, value: Any) -> None:
        valid = isinstance(value, Sequence) and not isinstance(value, str) and len(value) > 0
        if not valid or any(isinstance(w, bool) or not isinstance(w, numbers.Integral) or w < 1 for w in value):
            raise ValueError(f"{name} must be a non-empty sequence of positive layer sizes, got {value!r}")

    return check


def module_class() -> Check:
    """A subclass of ``torch.nn.Module`` (an activation function such as ``nn.ReLU``), not an instance."""

    def check(name: str, value: Any) -> None:
        if not (isinstance(value, type) and issubclass(value, nn.Module)):
            raise ValueError(f"{name} must be a torch.nn.Module class such as nn.ReLU, got {value!r}")

    return check


def network_checks() -> dict[str, Check]:
    """
    Checks of the fields that every network's config has: ``net_arch``, ``activation_fn``, ``learning_rate``
    (Adam's, ``>= 0``) and ``batch_size`` (a positive integer, or ``None`` for the whole batch).
    """
    return {
        "net_arch": layer_sizes(),
        "activation_fn": module_class(),
        "learning_rate": real(low=0.0),
        "batch_size": optional(integer(minimum=1)),
    }


def freeze_net_arch(config: Any) -> None:
    """Store a config's ``net_arch`` as a tuple: the config stays hashable and cannot change through a list given to it."""
    object.__setattr__(config, "net_arch", tuple(int(width) for width in config.net_arch))


def check_fields(config: Any, checks: Mapping[str, Check]) -> None:
    """
    Run every check on its field of ``config``.

    :param config: A dataclass instance.
    :param checks: ``{field name: check}``.
    :raises ValueError: From the first check that fails, naming ``ConfigClass.field``.
    """
    prefix = type(config).__name__
    for field, check in checks.items():
        check(f"{prefix}.{field}", getattr(config, field))
