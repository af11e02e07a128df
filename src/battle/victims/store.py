"""Victim folders and the zoo shipped inside the package.

A victim folder holds ``config.json`` (kind, sizes, hidden widths, log-std bounds, task),
``actor.safetensors`` and, for zoo entries, ``card.json`` (the model card: recipe, seed,
steps, measured success with the command that measured it). Nothing is unpickled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from battle.agents.networks import TanhGaussianActor
from battle.errors import BattleError
from battle.utils.checkpoint import read_json, save_weights, write_json, write_meta
from battle.victims.base import ModuleVictim, TanhGaussianVictim, Victim

ZOO_DIR = Path(__file__).resolve().parent / "zoo"


def save_victim_actor(
    folder: Path,
    actor: TanhGaussianActor,
    task: str | None,
    seed: int | None,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write a tanh-Gaussian actor as a victim folder."""
    config = {
        "kind": "tanh_gaussian",
        "obs_dim": actor.obs_dim,
        "act_dim": actor.act_dim,
        "hidden": [m.out_features for m in actor.trunk if isinstance(m, nn.Linear)],
        "log_std_bounds": list(actor.log_std_bounds),
        "log_std_mode": actor.log_std_mode,
        "task": task,
        **(extra or {}),
    }
    write_json(folder / "config.json", config)
    save_weights(folder / "actor.safetensors", actor)
    write_meta(folder, seed)


def load_victim_folder(folder: Path, device: torch.device | str = "cpu") -> Victim:
    """Load a victim folder written by :func:`save_victim_actor` (or ``battle victim import``)."""
    from battle.utils.checkpoint import load_weights

    if not folder.is_dir():
        raise BattleError(f"victim folder {folder} does not exist")
    config = read_json(folder / "config.json")
    if config.get("kind") != "tanh_gaussian":
        raise BattleError(f"{folder}/config.json: unknown victim kind {config.get('kind')!r}")
    try:
        actor = TanhGaussianActor(
            int(config["obs_dim"]),
            int(config["act_dim"]),
            tuple(int(h) for h in config["hidden"]),
            (float(config["log_std_bounds"][0]), float(config["log_std_bounds"][1])),
            str(config.get("log_std_mode", "squash")),
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise BattleError(f"{folder}/config.json is invalid: {exc!r}") from None
    load_weights(folder / "actor.safetensors", actor)
    return TanhGaussianVictim(actor.to(device))


def zoo_names() -> list[str]:
    """Tasks with a victim in the shipped zoo."""
    if not ZOO_DIR.is_dir():
        return []
    return sorted(p.name for p in ZOO_DIR.iterdir() if (p / "config.json").is_file())


def zoo_card(name: str) -> dict[str, Any]:
    """The model card of a zoo victim."""
    path = ZOO_DIR / name / "card.json"
    return dict(read_json(path)) if path.is_file() else {}


def load_victim(ref: Any, device: torch.device | str = "cpu") -> Victim:
    """Resolve a victim reference: a :class:`Victim`, a zoo name, or a victim folder path."""
    if isinstance(ref, Victim):
        return ref.to(device)
    if isinstance(ref, nn.Module):
        raise BattleError("wrap a plain nn.Module first: ModuleVictim(module, obs_dim, act_dim)")
    if isinstance(ref, str | Path):
        name = str(ref)
        if name.removesuffix("-v3") in zoo_names():
            return load_victim_folder(ZOO_DIR / name.removesuffix("-v3"), device)
        path = Path(name).expanduser()
        if path.is_dir():
            return load_victim_folder(path, device)
        raise BattleError(
            f"no victim {name!r}: not a zoo name ({', '.join(zoo_names()) or 'zoo empty'}) "
            "and not a victim folder"
        )
    raise BattleError(f"cannot make a victim from a {type(ref).__name__}")


__all__ = [
    "ZOO_DIR",
    "ModuleVictim",
    "load_victim",
    "load_victim_folder",
    "save_victim_actor",
    "zoo_card",
    "zoo_names",
]
