"""The one exception type the CLI turns into a one-line message and a non-zero exit, and the
range check every numeric config field goes through."""

from __future__ import annotations

import math
from typing import Any, NamedTuple


class BattleError(Exception):
    """A user-facing error: bad input, a missing file, an invalid setting.

    The message must say what is wrong and, where it helps, what is valid.
    """


class Range(NamedTuple):
    """A finite interval ``[low, high]``; an open end excludes its bound."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def text(self) -> str:
        if self.low == -math.inf and self.high == math.inf:
            return "a number"
        if self.high == math.inf:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        if self.low == -math.inf:
            return f"{'<' if self.high_open else '<='} {self.high:g}"
        return (
            f"in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}"
            f"{')' if self.high_open else ']'}"
        )

    def holds(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return math.isfinite(value) and above and below


POSITIVE = Range(0.0, low_open=True)
"""> 0 (learning rates, step sizes, std's)."""
NON_NEGATIVE = Range(0.0)
""">= 0 (coefficients, counts where 0 means off)."""
AT_LEAST_ONE = Range(1.0)
""">= 1 (counts of steps, episodes, batch rows)."""
UNIT = Range(0.0, 1.0)
"""[0, 1] (probabilities, rates)."""
FINITE = Range()
"""Any finite number."""


def check_range(name: str, value: Any, allowed: Range, owner: str = "") -> None:
    """Raise a :class:`BattleError` unless ``value`` is a finite number in ``allowed``
    (``None`` passes: an optional field left unset)."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or not allowed.holds(value):
        raise BattleError(f"{owner}{name} must be {allowed.text()} and finite, got {value!r}")


def check_fields(obj: Any, owner: str = "", /, **ranges: Range) -> None:
    """:func:`check_range` of the fields of ``obj`` named in ``ranges``."""
    for name, allowed in ranges.items():
        check_range(name, getattr(obj, name), allowed, owner)
