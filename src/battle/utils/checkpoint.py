"""Run folders and checkpoints.

A checkpoint is a folder: ``config.json`` (the frozen config that made it, with its
``schema_version``; see :func:`migrate_config`), ``meta.json``
(package, torch, gymnasium, Meta-World and MuJoCo versions, git revision, seed, time, torch
threads) and one ``<name>.safetensors`` per module. Loading reads only JSON and safetensors, so a
folder handed over by someone else cannot run code on this machine.

Every file battle writes goes through :func:`atomic_path` (directly or through
:func:`write_text`, :func:`write_json`, :func:`save_tensors`, :func:`save_arrays` and
:func:`save_weights`): it is written to a temporary file in the same folder and renamed onto
its name (``os.replace``), so a kill at any moment leaves either the old file or the new one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import time
import types
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

if TYPE_CHECKING:
    import numpy as np

from battle.errors import BattleError

T = TypeVar("T")

_PACKAGES = ("battle", "torch", "gymnasium", "metaworld", "mujoco", "numpy")


def versions() -> dict[str, str]:
    """Installed versions of the packages a result depends on."""
    out: dict[str, str] = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_revision() -> str:
    """The git revision of the source tree battle runs from, or ``unknown``."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if rev.returncode != 0:
        return "unknown"
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=here,
        capture_output=True,
        text=True,
        timeout=5,
    )
    return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A fresh temporary path in ``path``'s folder to write ``path`` to: renamed onto ``path``
    (``os.replace``) when the block ends, removed if it raises. The one way battle writes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (:func:`atomic_path`)."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_tensors(path: Path, tensors: Mapping[str, torch.Tensor]) -> None:
    """Write torch tensors as a safetensors file, atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        save_file(dict(tensors), str(tmp))


def save_arrays(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write numpy arrays as a safetensors file, atomically (:func:`atomic_path`)."""
    from safetensors.numpy import save_file as save_numpy

    with atomic_path(path) as tmp:
        save_numpy(dict(arrays), str(tmp))


def file_sha256(*paths: Path) -> str:
    """The sha256 of the files' bytes, in the order given (a content hash of weights)."""
    digest = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def read_json(path: Path) -> Any:
    """Read a JSON file with a clear error when it is missing or corrupt."""
    if not path.is_file():
        raise BattleError(f"missing file {path}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise BattleError(f"corrupt JSON in {path}: {exc}") from None


def write_meta(folder: Path, seed: int | None, **extra: Any) -> None:
    """Write ``meta.json``: versions, git revision, seed, creation time, torch threads, extras.

    The thread count is recorded because float sums split over a different number of threads
    round differently, so the same seed and config give the same run only at the same count.
    """
    meta = {
        "versions": versions(),
        "git_revision": git_revision(),
        "seed": seed,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "torch_threads": torch.get_num_threads(),
        **extra,
    }
    write_json(folder / "meta.json", meta)


def config_to_dict(config: Any) -> dict[str, Any]:
    """A frozen dataclass config as a JSON-ready dict (tuples become lists)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"expected a dataclass instance, got {type(config).__name__}")
    return dataclasses.asdict(config)


SCHEMA_KEY = "schema_version"
"""Key of the layout version in a written ``config.json`` (absent: version 1)."""
SCHEMA_VERSION = 2
"""The layout this battle writes and reads: version 1 less the options version 2 retired."""
RETIRED_IN_V2: dict[str, tuple[str, ...]] = {
    "BattleConfig": ("critic_weight", "intention_follow", "intention_init", "intention_init_steps"),
    "PebbleConfig": ("late_labels", "late_from", "late_every", "explore_bonus", "explore_decay"),
    "RefitConfig": (
        "intention",
        "rollout_steps",
        "rollout_rounds",
        "rollout_share",
        "rollout_seed",
    ),
}
"""Per config class: the fields version 2 removed (options the measurements rejected; see
docs/findings.md). A version-1 config drops them when it is read."""


def with_schema(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a config as a dict) marked with the current :data:`SCHEMA_VERSION`."""
    return {**data, SCHEMA_KEY: SCHEMA_VERSION}


def schema_version(data: dict[str, Any], source: str = "config") -> int:
    """The layout version of a read ``config.json`` (1 when unmarked); a newer one is refused."""
    version = data.get(SCHEMA_KEY, 1)
    if type(version) is not int or not 1 <= version <= SCHEMA_VERSION:
        raise BattleError(
            f"{source}: schema_version {version!r} is not one this battle reads "
            f"(1 to {SCHEMA_VERSION}); a newer battle wrote it?"
        )
    return version


def migrate_config(cls_name: str, data: dict[str, Any], version: int) -> dict[str, Any]:
    """The one migration of read configs: ``data``, a ``cls_name`` config written at layout
    ``version``, as the current layout has it (version 1: the retired fields dropped; their
    values stay in the file, but no code reads them any more)."""
    out = {k: v for k, v in data.items() if k != SCHEMA_KEY}
    if version < 2:
        out = {k: v for k, v in out.items() if k not in RETIRED_IN_V2.get(cls_name, ())}
    return out


def retired_paths() -> set[str]:
    """Dotted keys a version-1 run ``config.json`` may hold that version 2 dropped (the
    attack's, its ``pebble``'s and a ``battle pbrl`` run's own), and the version key."""
    pebble = RETIRED_IN_V2["PebbleConfig"]
    return {SCHEMA_KEY, *RETIRED_IN_V2["BattleConfig"], *pebble, *(f"pebble.{k}" for k in pebble)}


def check_json_type(value: Any, hint: Any, where: str) -> None:
    """Refuse (one line) a JSON ``value`` that a field typed ``hint`` cannot hold: a bool is no
    number, an int field takes no float, a tuple field takes a list, a nested config a dict,
    a ``Literal`` one of its values (other hints pass)."""
    import typing

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is None or hint is Any:
        return
    if origin in (typing.Union, types.UnionType):
        if not any(_fits(value, arg) for arg in args):
            raise BattleError(f"{where}: {value!r} is not a {' or '.join(map(_name, args))}")
        return
    if not _fits(value, hint):
        raise BattleError(f"{where}: {value!r} is not a {_name(hint)}")


def _fits(value: Any, hint: Any) -> bool:
    import typing

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is typing.Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        return len(args) == len(value) and all(map(_fits, value, args))
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in args)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return isinstance(value, dict)
    return True


def _name(hint: Any) -> str:
    return "null" if hint is type(None) else getattr(hint, "__name__", str(hint))


def config_from_dict(
    cls: type[T], data: dict[str, Any], source: str = "config", version: int | None = None
) -> T:
    """Rebuild a (possibly nested) dataclass config from a dict, refusing unknown keys by name.

    ``data`` may be a ``config.json`` of any layout version this battle reads (the
    ``schema_version`` key, else ``version``, else 1): :func:`migrate_config` brings it up
    to date first, and its nested configs likewise.
    """
    import typing

    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    if version is None or SCHEMA_KEY in data:
        version = schema_version(data, source)
    data = migrate_config(cls.__name__, data, version)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise BattleError(f"{source}: unknown key(s) {unknown}; valid: {sorted(fields)}")
    missing = sorted(set(fields) - set(data))
    if missing and version == SCHEMA_VERSION:  # the run wrote them all; older layouts: defaults
        raise BattleError(f"{source}: missing key(s) {missing}: not the file the run wrote")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints.get(name)
        check_json_type(value, hint, f"{source}.{name}")
        if isinstance(value, dict) and isinstance(hint, type) and dataclasses.is_dataclass(hint):
            value = config_from_dict(hint, value, f"{source}.{name}", version)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise BattleError(f"{source}: {exc}") from None


def save_weights(path: Path, module: torch.nn.Module) -> None:
    """Save a module's state dict as safetensors (contiguous CPU copies)."""
    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    save_tensors(path, state)


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    """Read a safetensors file with a one-line error when it is missing or corrupt."""
    if not path.is_file():
        raise BattleError(f"missing checkpoint file {path}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise BattleError(f"corrupt checkpoint file {path}: {exc}") from None


def load_weights(path: Path, module: torch.nn.Module) -> None:
    """Load safetensors weights into ``module``, checking every name and shape."""
    state = load_tensors(path)
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise BattleError(
            f"{path}: weights do not fit (missing {missing}, unexpected {unexpected})"
        )
    for key, value in state.items():
        if value.shape != own[key].shape:
            raise BattleError(
                f"{path}: {key} has shape {tuple(value.shape)}, expected {tuple(own[key].shape)}"
            )
    module.load_state_dict(state)
