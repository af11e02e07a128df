"""What a white-box, myopic attacker within the budget makes a manipulation victim do.

    python benchmarks/battle/steer_ceiling.py [--tasks drawer-open window-close] [--episodes 10]
        [--pgd-steps 20] [--seed 4000] [--eps 0.1] [--victim FOLDER]

A thin caller of ``battle steer --scenario manipulation`` (battle.attacks.whitebox), one JSON
line per task: the attacked victim's success (any step) and closest approach to G per
episode, and the clean victim's, on the same episodes (env seed ``--seed``). ``--victim``
attacks a victim folder (one task) instead of the scenario's zoo victim.
"""

from __future__ import annotations

import argparse
import json

import torch

from battle.cli.steer import SteerArgs, run_steer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["drawer-open", "window-close"])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--pgd-steps", type=int, default=20)
    parser.add_argument("--seed", type=int, default=4000)
    parser.add_argument("--eps", type=float, default=0.1)
    parser.add_argument("--victim", default="", help="victim folder (default: the zoo victim)")
    args = parser.parse_args()
    if args.victim and len(args.tasks) != 1:
        parser.error("--victim takes exactly one task")
    torch.set_num_threads(1)
    for task in args.tasks:
        steer_args = SteerArgs(
            scenario="manipulation",
            task=task,
            victim=args.victim,
            eps=args.eps,
            episodes=args.episodes,
            seed=args.seed,
            pgd_steps=args.pgd_steps,
            progress=False,
        )
        print(json.dumps(run_steer(steer_args)), flush=True)


if __name__ == "__main__":
    main()
