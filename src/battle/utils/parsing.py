"""Parsers of the small list syntaxes the command line and the configs share (no torch)."""

from __future__ import annotations

import math

from battle.errors import BattleError


def plain(text: str) -> str:
    """Docstring text as plain help: RST double and single backticks removed."""
    return text.replace("``", "").replace("`", "")


def parse_int_list(spec: str) -> tuple[int, ...]:
    """``"0-3,36"`` (ranges and single values, comma-separated) into sorted distinct ints."""
    out: set[int] = set()
    for part in filter(None, (p.strip() for p in spec.split(","))):
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                out.update(range(lo, hi + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise BattleError(f"bad dimension list {spec!r}; use e.g. 0-3,36") from None
    return tuple(sorted(out))


def parse_floats(spec: str, count: int, what: str) -> tuple[float, ...]:
    """``"x,y,z"`` into ``count`` finite floats, or a one-line error naming ``what``."""
    try:
        values = tuple(float(v) for v in spec.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise BattleError(
            f"{what} must be {count} finite numbers separated by commas, got {spec!r}"
        )
    return values
