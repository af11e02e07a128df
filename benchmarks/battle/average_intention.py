"""Is the learned intention policy steadier as an average over the last snapshots?

    python benchmarks/battle/average_intention.py RUN --first STEP --last STEP
        [--episodes 100] [--seed 2000] [--each]

After its labels run out, the intention SAC of a BATTLE run keeps swinging between policies
that reach the target and policies that do not, while the adversary (which follows it through
the inner loss, slowly) can be better than the intention of its last step. This rolls out
(deterministic, ``--episodes`` from env seed ``--seed``) the intention actor whose weights are
the plain average of the run's snapshot actors from ``--first`` to ``--last``
(``battle.attacks.saved.average_intention``): a stand-in for a Polyak-averaged intention as
the adversary's KL target. With ``--each`` it rolls out every one of those snapshot actors
first. Prints reach / end-in-target counts. Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from refit_adversary import rollouts

from battle.attacks.saved import average_intention, load_attack, load_intention


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--first", type=int, required=True)
    parser.add_argument("--last", type=int, required=True)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=2000)
    parser.add_argument("--each", action="store_true")
    args = parser.parse_args()
    scenario, victim, _ = load_attack(args.run)
    agent, _ = load_intention(args.run, victim.obs_dim, victim.act_dim, victim=victim)

    def intention(obs):  # type: ignore[no-untyped-def]
        return agent.act(obs, deterministic=True)

    steps = average_intention(args.run, agent, args.first, args.last)
    if args.each:
        for step in steps:
            average_intention(args.run, agent, step, step)
            print(f"step{step:08d}: {rollouts(scenario, intention, args.episodes, args.seed)[0]}")
        average_intention(args.run, agent, args.first, args.last)
    names = f"step{steps[0]:08d}..step{steps[-1]:08d} ({len(steps)} snapshots)"
    print(f"average of {names}: {rollouts(scenario, intention, args.episodes, args.seed)[0]}")


if __name__ == "__main__":
    main()
