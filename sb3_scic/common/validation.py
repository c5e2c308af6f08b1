"""
Argument checks that fail early with a ValueError naming the argument and what was expected.

Each factory returns a check ``check(name, value)``; an algorithm keeps a table ``{argument: check}`` and
runs it once on its constructor arguments and once on its attributes after ``load`` (where ``**kwargs``
set attributes without going through the constructor). Real-valued checks are finite-range checks:
NaN and inf fail them, unlike comparisons such as ``x < 0``, which NaN passes silently.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Collection, Mapping
from typing import Any

Check = Callable[[str, Any], None]


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def integer(minimum: int | None = None) -> Check:
    """
    An integer (a Python or NumPy int, not a bool and not a float such as ``64.0``), at least ``minimum``.

    :param minimum: the smallest value accepted, ``None`` for no bound
    """

    def check(name: str, value: Any) -> None:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{name} must be an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise ValueError(f"{name} must be >= {minimum}, got {value}")

    return check


def real(
    low: float | None = None, high: float | None = None, *, low_open: bool = False, high_open: bool = False
) -> Check:
    """
    A finite real number in the interval from ``low`` to ``high``.

    :param low: lower bound, ``None`` for none
    :param high: upper bound, ``None`` for none
    :param low_open: exclude ``low`` itself
    :param high_open: exclude ``high`` itself
    """
    interval = "{}{}, {}{}".format(
        "(" if low_open or low is None else "[",
        "-inf" if low is None else low,
        "inf" if high is None else high,
        ")" if high_open or high is None else "]",
    )

    def check(name: str, value: Any) -> None:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{name} must be a real number in {interval}, got {_describe(value)}")
        number = float(value)
        below = low is not None and (number <= low if low_open else number < low)
        above = high is not None and (number >= high if high_open else number > high)
        if not math.isfinite(number) or below or above:
            raise ValueError(f"{name} must be a finite number in {interval}, got {value}")

    return check


def choice(choices: Collection[Any]) -> Check:
    """
    One of ``choices``.

    :param choices: the accepted values
    """

    def check(name: str, value: Any) -> None:
        if value not in choices:
            raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")

    return check


def boolean() -> Check:
    """``True`` or ``False`` (not ``0``, ``1`` or a string such as ``"false"`` from a command line)."""

    def check(name: str, value: Any) -> None:
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be True or False, got {_describe(value)}")

    return check


def mapping() -> Check:
    """A dict of keyword arguments (a mapping)."""

    def check(name: str, value: Any) -> None:
        if not isinstance(value, Mapping):
            raise ValueError(f"{name} must be a dict, got {_describe(value)}")

    return check


def optional(inner: Check) -> Check:
    """
    ``None``, or a value that passes ``inner``.

    :param inner: the check of a value that is not ``None``
    """

    def check(name: str, value: Any) -> None:
        if value is not None:
            inner(name, value)

    return check


def learning_rate() -> Check:
    """A schedule (a callable of the remaining progress) or a finite number >= 0 (torch's optimizers' rule)."""
    constant = real(low=0)

    def check(name: str, value: Any) -> None:
        if not callable(value):
            constant(name, value)

    return check


def train_frequency() -> Check:
    """
    SB3's ``train_freq``: an integer >= 1 (steps), or a pair ``(frequency, "step" | "episode")`` as a tuple
    (SB3's own ``TrainFreq`` after loading) or a list (JSON and YAML have no tuples).
    """
    frequency, unit_names = integer(minimum=1), ("step", "episode")

    def check(name: str, value: Any) -> None:
        if isinstance(value, (tuple, list)):
            if len(value) != 2:
                raise ValueError(f"{name} must be an integer or a tuple (frequency, unit), got {value!r}")
            frequency(f"{name}[0]", value[0])
            unit = getattr(value[1], "value", value[1])  # TrainFrequencyUnit after load
            if unit not in unit_names:
                raise ValueError(f"{name}[1] must be one of {unit_names}, got {value[1]!r}")
        else:
            frequency(name, value)

    return check


def check_arguments(checks: Mapping[str, Check], values: Mapping[str, Any]) -> None:
    """
    Run every check whose argument is present in ``values``.

    :param checks: ``{argument name: check}``
    :param values: the arguments (``locals()`` of a constructor, or ``vars(model)``)
    :raises ValueError: from the first check that fails
    """
    for name, check in checks.items():
        if name in values:
            check(name, values[name])
