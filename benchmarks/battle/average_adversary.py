"""Is the attack steadier with the adversary's weights averaged over its last snapshots?

    python benchmarks/battle/average_adversary.py RUN --first STEP --last STEP
        [--episodes 30] [--seed 3000] [--each]

The in-training evaluations of a BATTLE run swing from one 5k-step snapshot to the next,
and the weights of the intention policy averaged over its last snapshots held the target far
better than its last weights (``average_intention.py``). This evaluates, with ``battle
eval``'s test (``battle.evaluation.evaluate_attack``: deterministic adversary mean and
victim, ``--episodes`` from env seed ``--seed``), the adversary whose weights are the plain
average of the run's adversary snapshots from ``--first`` to ``--last``, and with ``--each``
every one of those snapshots first; with ``--outputs``, the attack whose perturbation is
the mean of those snapshots' perturbations instead. Prints last-step / any-step success.
Writes nothing. (``battle eval RUN --average N`` evaluates the weight average of the last N
steps' snapshots.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from battle.attacks.adversary import ADVERSARY_FILE
from battle.attacks.base import evaluate_attack
from battle.attacks.saved import load_attack, mean_weights, snapshot_weights
from battle.utils.seeding import seed_everything


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--first", type=int, required=True)
    parser.add_argument("--last", type=int, required=True)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=3000)
    parser.add_argument("--each", action="store_true")
    parser.add_argument("--outputs", action="store_true", help="average the perturbations")
    args = parser.parse_args()
    saved, steps = snapshot_weights(args.run, ADVERSARY_FILE, "an adversary", args.first, args.last)
    scenario, victim, adversary = load_attack(args.run)

    def test(name: str, weights: list[dict[str, torch.Tensor]]) -> None:
        adversary.net.load_state_dict(mean_weights(weights))
        seed_everything(args.seed)
        a = evaluate_attack(
            scenario, victim, adversary, args.episodes, args.seed, with_clean=False
        ).attack
        print(f"{name}: last step {a.success_last:.1%}, any step {a.success_any:.1%}", flush=True)

    if args.each:
        for step, w in zip(steps, saved, strict=True):
            test(f"step{step:08d}", [w])
    if args.outputs:
        nets = []
        for w in saved:
            _, _, a = load_attack(args.run)
            a.net.load_state_dict(w)
            nets.append(a)

        class Mean:
            threat = adversary.threat

            def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
                return torch.stack([a.delta(obs, True) for a in nets]).mean(0)

        seed_everything(args.seed)
        a = evaluate_attack(scenario, victim, Mean(), args.episodes, args.seed, with_clean=False)
        r = a.attack
        print(
            f"mean perturbation of {len(nets)}: last step {r.success_last:.1%}, "
            f"any step {r.success_any:.1%}"
        )
        return
    test(f"average of step{steps[0]:08d}..step{steps[-1]:08d} ({len(steps)})", saved)


if __name__ == "__main__":
    main()
