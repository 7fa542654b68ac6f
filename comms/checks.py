"""Checks of the numbers a user, a file or the network hands us: one definition of each.

Every package validates with these (``comms`` is the bottom layer, so
``agents`` and ``swarm`` may import it), and so every bad number gets the same
kind of one-line error naming what is wrong. ``bool`` is not a number here
(``True`` for a probability is a mistake, not 1.0); numpy scalars are.

>>> positive("speed", 0.5), whole("ticks", 3, least=1), probability("loss", 0)
(0.5, 3, 0.0)
>>> positive("speed", float("nan"))
Traceback (most recent call last):
ValueError: speed must be a number, got nan
"""

from __future__ import annotations

import math
import numbers


def number(name: str, value: object, *, finite: bool = True) -> float:
    """``value`` as a float: a real number, not NaN, and finite unless ``finite=False``.

    A float (numpy's float64 is one) is checked without asking the ``numbers.Real`` ABC: brains check
    their sensors' readings every tick, and the ABC's check costs ten times the rest.
    """
    real = isinstance(value, float) or (not isinstance(value, bool) and isinstance(value, numbers.Real))
    if not real or math.isnan(value):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if finite and math.isinf(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)


def positive(name: str, value: object) -> float:
    """A finite number above 0."""
    v = number(name, value)
    if not v > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def nonnegative(name: str, value: object) -> float:
    """A finite number at least 0."""
    v = number(name, value)
    if v < 0:
        raise ValueError(f"{name} must be at least 0, got {value!r}")
    return v


def probability(name: str, value: object) -> float:
    """A number in ``[0, 1]``."""
    v = number(name, value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


def whole(name: str, value: object, least: int = 0) -> int:
    """An integer (not a bool, not a float) at least ``least``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)
