"""Victims: the frozen differentiable interface, victim folders, the zoo, training, import."""

from battle.victims.base import (
    ActionDistribution,
    ModuleVictim,
    TanhGaussianVictim,
    Victim,
    check_fits,
)
from battle.victims.store import (
    load_victim,
    load_victim_folder,
    resolve_victim,
    save_victim_actor,
    victim_record,
    zoo_card,
    zoo_names,
)

__all__ = [
    "ActionDistribution",
    "ModuleVictim",
    "TanhGaussianVictim",
    "Victim",
    "check_fits",
    "load_victim",
    "load_victim_folder",
    "resolve_victim",
    "save_victim_actor",
    "victim_record",
    "zoo_card",
    "zoo_names",
]
