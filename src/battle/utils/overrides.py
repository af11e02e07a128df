"""Field overrides of nested frozen dataclass configs, written as ``path=value`` text.

A preset names a whole recipe; an override changes one field of it without a new preset, e.g.
``pebble.sac.actor_lr=3e-4 pebble.sac.hidden=256,256 adversary_lr=1e-4``. Pairs are separated
by whitespace; tuples are comma-separated (an empty value is the empty tuple); ``none`` sets an
optional field to None; booleans are true/false (also 1/0, yes/no). Each value is converted to
the field's declared type and the config's own validation runs on the result, so a bad path or
value fails with the valid choices before any training starts.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, TypeVar, get_args, get_origin

from battle.errors import BattleError

T = TypeVar("T")

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def parse_overrides(text: str) -> list[tuple[str, str]]:
    """``"a.b=1 c=x"`` -> ``[("a.b", "1"), ("c", "x")]``, in order."""
    pairs = []
    for token in text.split():
        path, sep, value = token.partition("=")
        if not sep or not path:
            raise BattleError(f"bad override {token!r}: write path=value, e.g. pebble.seed=3")
        pairs.append((path, value))
    return pairs


def _optional_inner(tp: Any) -> Any | None:
    """``X`` for ``X | None`` (or ``Optional[X]``), else None."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0]
    return None


def convert(text: str, tp: Any, name: str = "value") -> Any:
    """``text`` as a value of type ``tp`` (int, float, bool, str, Literal, tuples, optionals)."""
    inner = _optional_inner(tp)
    if inner is not None:
        return None if text.lower() == "none" else convert(text, inner, name)
    origin = get_origin(tp)
    try:
        if tp is bool:
            if text.lower() in _TRUE + _FALSE:
                return text.lower() in _TRUE
            raise ValueError("expected true or false")
        if tp in (int, float, str):
            return tp(text)
        if origin is Literal:
            choices = get_args(tp)
            for choice in choices:
                if text == str(choice):
                    return choice
            raise ValueError(f"expected one of {list(choices)}")
        if origin is tuple:
            args = get_args(tp)
            item = args[0] if args else str
            parts = [p for p in text.split(",") if p.strip()]
            return tuple(convert(p.strip(), item, name) for p in parts)
    except ValueError as exc:
        raise BattleError(f"override {name}={text!r}: {exc}") from None
    raise BattleError(f"override {name}: fields of type {tp} cannot be set from text")


def _set(config: Any, items: list[tuple[list[str], str, str]], where: str = "the config") -> Any:
    """``config`` with every ``(path, text, full)`` of ``items`` set (nested configs rebuilt).

    All changes to one config go into one ``dataclasses.replace``, so its validation sees
    them together: fields that must agree may be overridden in any order.
    """
    fields = {f.name for f in dataclasses.fields(config) if not f.name.startswith("_")}
    hints = typing.get_type_hints(type(config))
    changes: dict[str, Any] = {}
    nested: dict[str, list[tuple[list[str], str, str]]] = {}
    for path, text, full in items:
        name = path[0]
        if name not in fields:
            raise BattleError(
                f"override {full}: {where} has no field {name!r}; valid: {sorted(fields)}"
            )
        current = getattr(config, name)
        if len(path) > 1:
            if not dataclasses.is_dataclass(current):
                raise BattleError(
                    f"override {full}: {name!r} is a {type(current).__name__}, not a config"
                )
            nested.setdefault(name, []).append((path[1:], text, full))
        elif dataclasses.is_dataclass(current):
            valid = sorted(f.name for f in dataclasses.fields(current))
            raise BattleError(f"override {full}: {name!r} is a nested config; set one of {valid}")
        else:
            changes[name] = convert(text, hints[name], full)  # a later value of a field wins
    for name, sub in nested.items():
        inner = name if where == "the config" else f"{where}.{name}"
        changes[name] = _set(getattr(config, name), sub, inner)
    try:
        return dataclasses.replace(config, **changes)
    except (TypeError, ValueError) as exc:
        named = " ".join(f"{full}={text}" for _, text, full in items)
        raise BattleError(f"override {named!r}: {exc}") from None


def apply_overrides(config: T, text: str) -> T:
    """``config`` with every ``path=value`` of ``text`` applied (a later one of a path wins)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"expected a dataclass instance, got {type(config).__name__}")
    items = [(path.split("."), value, path) for path, value in parse_overrides(text)]
    return _set(config, items) if items else config


def config_overrides(config: Any, base: Any) -> dict[str, Any]:
    """Every field in which ``config`` differs from ``base`` (both dataclass configs of one
    class), as ``{dotted path: value}`` in field order (tuples as lists): the overrides that
    turn ``base`` into ``config``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        mine, theirs = getattr(config, f.name), getattr(base, f.name)
        if dataclasses.is_dataclass(mine) and type(mine) is type(theirs):
            out.update({f"{f.name}.{k}": v for k, v in config_overrides(mine, theirs).items()})
        elif mine != theirs:
            out[f.name] = list(mine) if isinstance(mine, tuple) else mine
    return out


def format_overrides(overrides: dict[str, Any]) -> str:
    """``{path: value}`` as ``path=value`` text that :func:`apply_overrides` reads back."""

    def text(value: Any) -> str:
        if value is None:
            return "none"
        if isinstance(value, bool):
            return str(value).lower()
        if isinstance(value, list | tuple):
            return ",".join(text(v) for v in value)
        return str(value)

    return " ".join(f"{path}={text(value)}" for path, value in overrides.items())


__all__ = [
    "apply_overrides",
    "config_overrides",
    "convert",
    "format_overrides",
    "parse_overrides",
]
