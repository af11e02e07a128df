"""``battle refit RUN``: the finishing phase of a BATTLE run (see :mod:`battle.attacks.refit`)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.attacks.refit import REFIT_FOLDER, RefitConfig, refit
from battle.cli.args import collect
from battle.errors import BattleError
from battle.utils.checkpoint import config_to_dict
from battle.utils.seeding import seed_everything


@dataclass(frozen=True)
class RefitArgs:
    """Fit a finished BATTLE run's adversary to its final (or a snapshot's) intention on the
    run's replay (no labels; no env steps unless --select validation/attack, which report
    what their episodes cost); evaluate the result with `battle eval RUN --refit`."""

    run: str = ""
    """Run folder written by battle attack (a learned intention: --intention pebble)."""
    name: str = REFIT_FOLDER
    """Folder inside the run that receives the refit adversary (an existing one is replaced)."""
    progress: bool = True
    """Progress bar on stderr."""


def run_refit(ns: argparse.Namespace, argv: list[str]) -> tuple[dict[str, Any], str]:
    args = RefitArgs(**collect(RefitArgs, ns))
    if not args.run:
        raise BattleError("give the run folder: battle refit RUN")
    config = RefitConfig(**collect(RefitConfig, ns))
    seed_everything(config.seed)
    result = refit(Path(args.run), config, args.name, args.progress)
    source = f"step {result['source_step']}" if result["source_step"] else "the run's end"
    text = (
        f"refit {config.steps} steps on {result['states']} replay states towards the "
        f"intention of {source}: "
        f"KL {result['kl']['first']:.3f} -> {result['kl']['last']:.3f}\n"
        + (
            f"its episodes ran {result['selection_env_steps']} env steps\n"
            if result["selection_env_steps"]
            else ""
        )
        + f"wrote {result['refit_folder']}; evaluate it with "
        f"`battle eval {args.run} --refit {args.name}`"
    )
    return {**result, "config": config_to_dict(config)}, text
