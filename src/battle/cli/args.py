"""Frozen dataclasses as argparse options; each field's docstring becomes its ``--help``.

Fields become kebab-case flags. ``bool`` fields become ``--flag/--no-flag``; tuples of ints
take lists such as ``0-2,5`` (or several values); ``Literal`` fields list their choices. With
``overrides=True`` every option defaults to ``None`` ("keep the preset's value") and the help
shows the default. Nothing here imports torch: parsing stays fast.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import textwrap
import typing
from functools import cache
from typing import Any, Literal, get_args, get_origin

from battle.utils.parsing import parse_int_list, plain

DEFAULT_TASK = "faucet-close"
"""The default ``--task`` of every command that attacks or evaluates a target (attack, pbrl,
compare, scenario eval): the headline target task (docs/results.md)."""
DEFAULT_VICTIM_TASK = "faucet-open"
"""The default task of the victim commands (victim eval, victim train): the victim the
default attack attacks, faucet-close's opposite."""


def _int_list(value: str) -> tuple[int, ...]:
    try:
        return parse_int_list(value)
    except Exception as exc:  # argparse reports a TypeError/ValueError as a usage error
        raise argparse.ArgumentTypeError(str(exc)) from None


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal under each field) of a dataclass."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _unwrap_optional(tp: Any) -> Any:
    args = [a for a in get_args(tp) if a is not type(None)]
    if (
        get_origin(tp) in (typing.Union, getattr(__import__("types"), "UnionType", None))
        and len(args) == 1
    ):
        return args[0]
    return tp


def add_dataclass_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    overrides: bool = False,
    skip: tuple[str, ...] = (),
    positional: tuple[str, ...] = (),
    extra_help: dict[str, str] | None = None,
) -> None:
    """Add one option per simple field of ``cls`` (nested dataclasses are skipped);
    ``extra_help`` adds a sentence to the help of the fields it names."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or f.name.startswith("_"):
            continue
        tp = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        help_text = plain(docs.get(f.name, ""))
        if extra_help and f.name in extra_help:
            help_text = f"{help_text} {extra_help[f.name]}"
        if default not in ("", (), None):
            help_text = f"{help_text} (default: {default})"
        kwargs: dict[str, Any] = {"help": help_text.replace("%", "%%")}
        kwargs["default"] = None if overrides else default
        if f.name in positional:
            nargs = "?" if default is not None else None
            parser.add_argument(f.name, **{**kwargs, "nargs": nargs, "metavar": f.name.upper()})
            continue
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif get_origin(tp) is Literal:
            kwargs["choices"] = list(get_args(tp))
        elif get_origin(tp) is tuple:
            inner = get_args(tp)[0]
            if inner is int:  # 0-2,5 (the format of --dims) or 0 1 2
                kwargs.update(nargs="+", type=_int_list, metavar="LIST")
            else:
                kwargs.update(nargs="+", type=inner)
        elif tp in (int, float, str):
            kwargs["type"] = tp
            kwargs["metavar"] = f.name.upper()
        else:
            continue
        parser.add_argument(_flag(f.name), dest=f.name, **kwargs)


def collect(cls: type, ns: argparse.Namespace, drop_none: bool = False) -> dict[str, Any]:
    """The values of ``cls``'s fields found in ``ns`` (tuples restored)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not hasattr(ns, f.name):
            continue
        value = getattr(ns, f.name)
        if drop_none and value is None:
            continue
        if isinstance(value, list):  # a list option; int lists come as tuples per token
            value = tuple(
                v for item in value for v in (item if isinstance(item, tuple) else (item,))
            )
        out[f.name] = value
    return out
