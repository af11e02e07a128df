"""Victim folders and the zoo shipped inside the package.

A victim folder holds ``config.json`` (kind, sizes, hidden widths, log-std bounds, task),
``actor.safetensors`` and, for zoo entries, ``card.json`` (the model card: recipe, seed,
steps, measured success with the command that measured it). Nothing is unpickled.

A victim reference names a zoo victim (``zoo:window-close``, or the bare ``window-close``
when no folder of that name exists here) or a victim folder (any existing path; ``./name``
for a folder named like a zoo victim). A bare name that is both is refused: say which. A
run records its victim as :func:`victim_record` gives it (``zoo:NAME`` or the folder's
absolute path, and the sha256 of its weights), so ``battle eval`` finds the same victim
from any directory and notices when it changed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from battle.agents.networks import TanhGaussianActor
from battle.errors import BattleError
from battle.utils.checkpoint import file_sha256, read_json, save_weights, write_json, write_meta
from battle.victims.base import ModuleVictim, TanhGaussianVictim, Victim

ZOO_DIR = Path(__file__).resolve().parent / "zoo"
ZOO_PREFIX = "zoo:"
"""Prefix of an unambiguous zoo reference (``zoo:window-close``)."""
WEIGHTS_FILE = "actor.safetensors"
"""A victim folder's weights (what :func:`victim_hash` hashes)."""
DT_WEIGHTS_FILE = "model.safetensors"
"""A DT victim folder's weights (:mod:`battle.victims.dt`; hashed instead)."""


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
    """Load a victim folder written by :func:`save_victim_actor` (or ``battle victim import``),
    or a DT folder (:func:`battle.victims.dt.save_dt`: a victim with memory)."""
    from battle.utils.checkpoint import load_weights

    if not folder.is_dir():
        raise BattleError(f"victim folder {folder} does not exist")
    config = read_json(folder / "config.json")
    if (
        isinstance(config.get("battle"), dict)
        and config.get("model_type") == "decision_transformer"
    ):
        from battle.victims.dt import load_dt  # a DT folder (victims with memory)

        return load_dt(folder, device)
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


def _zoo_list() -> str:
    return ", ".join(zoo_names()) or "zoo empty"


def resolve_victim(ref: str | Path) -> tuple[str, Path]:
    """A victim reference's canonical form (``zoo:NAME`` or an absolute folder path) and its
    folder; one-line errors for no such victim and for a bare name that is both a folder
    here and a zoo victim."""
    name = str(ref)
    if isinstance(ref, str) and name.startswith(ZOO_PREFIX):
        zoo = name.removeprefix(ZOO_PREFIX).removesuffix("-v3")
        if zoo not in zoo_names():
            raise BattleError(f"no zoo victim {zoo!r}; the zoo has: {_zoo_list()}")
        return ZOO_PREFIX + zoo, ZOO_DIR / zoo
    path = Path(name).expanduser()
    zoo = name.removesuffix("-v3")
    in_zoo = isinstance(ref, str) and zoo in zoo_names()
    if path.is_dir() and not (in_zoo and path.resolve() == (ZOO_DIR / zoo).resolve()):
        if in_zoo and not (path.is_absolute() or name.startswith((".", "~"))):
            raise BattleError(
                f"victim {name!r} is both a folder here and a zoo victim: "
                f"say {ZOO_PREFIX}{zoo} or ./{name}"
            )
        return str(path.resolve()), path.resolve()
    if in_zoo:
        return ZOO_PREFIX + zoo, ZOO_DIR / zoo
    raise BattleError(f"no victim {name!r}: not a zoo name ({_zoo_list()}) and not a victim folder")


def victim_hash(folder: Path) -> str:
    """The sha256 of a victim folder's weights (:data:`WEIGHTS_FILE`, or a DT folder's
    :data:`DT_WEIGHTS_FILE`), or ``""`` if none."""
    for name in (WEIGHTS_FILE, DT_WEIGHTS_FILE):
        if (folder / name).is_file():
            return file_sha256(folder / name)
    return ""


def victim_record(ref: Any) -> dict[str, str]:
    """What a run records of its victim reference: ``victim`` (canonical, see
    :func:`resolve_victim`) and ``victim_sha256``; a reference that does not resolve (a
    scenario whose victim is not needed, such as ``battle pbrl``'s) as given; an object:
    nothing."""
    if not isinstance(ref, str | Path):
        return {}
    try:
        canonical, folder = resolve_victim(ref)
    except BattleError:
        return {"victim": str(ref)}
    sha = victim_hash(folder)
    return {"victim": canonical, **({"victim_sha256": sha} if sha else {})}


def check_victim_hash(ref: str, sha256: str, where: str) -> None:
    """Refuse (one line) when the victim ``ref`` no longer has the weights ``where`` recorded."""
    _, folder = resolve_victim(ref)
    now = victim_hash(folder)
    if sha256 and now != sha256:
        raise BattleError(
            f"the victim {ref} changed since {where} recorded it (weights sha256 "
            f"{sha256[:12]}... then, {now[:12] or 'none'}... now); restore it to evaluate"
        )


def load_victim(ref: Any, device: torch.device | str = "cpu") -> Victim:
    """Resolve a victim reference: a :class:`Victim`, a zoo reference or a victim folder path
    (see :func:`resolve_victim`)."""
    if isinstance(ref, Victim):
        return ref.to(device)
    if isinstance(ref, nn.Module):
        raise BattleError("wrap a plain nn.Module first: ModuleVictim(module, obs_dim, act_dim)")
    if isinstance(ref, str | Path):
        return load_victim_folder(resolve_victim(ref)[1], device)
    raise BattleError(f"cannot make a victim from a {type(ref).__name__}")


__all__ = [
    "ZOO_DIR",
    "ZOO_PREFIX",
    "ModuleVictim",
    "check_victim_hash",
    "load_victim",
    "load_victim_folder",
    "resolve_victim",
    "save_victim_actor",
    "victim_hash",
    "victim_record",
    "zoo_card",
    "zoo_names",
]
