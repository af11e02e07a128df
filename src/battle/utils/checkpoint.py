"""Run folders and checkpoints.

A checkpoint is a folder: ``config.json`` (the frozen config that made it), ``meta.json``
(package, torch, gymnasium, Meta-World and MuJoCo versions, git revision, seed, time, torch
threads) and one ``<name>.safetensors`` per module. Loading reads only JSON and safetensors, so a
folder handed over by someone else cannot run code on this machine.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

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


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (write then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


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


def config_from_dict(cls: type[T], data: dict[str, Any], source: str = "config") -> T:
    """Rebuild a (possibly nested) dataclass config from a dict, refusing unknown keys by name."""
    import typing

    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise BattleError(f"{source}: unknown key(s) {unknown}; valid: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints.get(name)
        if isinstance(value, dict) and isinstance(hint, type) and dataclasses.is_dataclass(hint):
            value = config_from_dict(hint, value, f"{source}.{name}")
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise BattleError(f"{source}: {exc}") from None


def save_weights(path: Path, module: torch.nn.Module) -> None:
    """Save a module's state dict as safetensors (contiguous CPU copies)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    save_file(state, str(path))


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
