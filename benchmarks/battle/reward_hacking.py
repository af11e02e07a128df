"""Does the intention policy exploit its learned reward late in a run? For a saved BATTLE run.

    python benchmarks/battle/reward_hacking.py RUN --snapshots 130000 140000 150000
        [--episodes 20] [--seed 3000]

Rolls out the intention policy alone of each snapshot (deterministic; ``reward_refit.rollouts``,
cached in /tmp) and scores every step with the run's final reward ensemble (the one the
intention trained on once the label budget ran out) and with the teacher's true target
reward. Prints, per snapshot, the mean learned and true return per episode, the last-step
success, and the mean learned reward per step on states where the target holds and where it
does not. If a later snapshot has a higher learned return and a lower true return than an
earlier one, the intention's decline is reward hacking
(the preference side); if both fall, it is the intention's optimiser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from reward_refit import rollouts

from battle.attacks.saved import load_attack, load_reward
from battle.preferences.intention import pearson
from battle.utils.runs import latest_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--snapshots", type=int, nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=3000)
    args = parser.parse_args()

    _, victim, _ = load_attack(args.run)
    model = load_reward(args.run, victim.obs_dim, victim.act_dim)
    print(f"reward ensemble of {latest_checkpoint(args.run)}")
    print("snapshot  learned-return  true-return  last-step  learned/step(held)  (not held)  r")
    for step in args.snapshots:
        r = rollouts(args.run, step, args.episodes, args.seed)
        bounds = np.flatnonzero(np.diff(r["episode"])) + 1
        learned = model.predict(r["obs"], r["act"])
        ok = r["ok"].astype(bool)
        learned_ret = np.mean([e.sum() for e in np.split(learned, bounds)])
        true_ret = np.mean([e.sum() for e in np.split(r["rew"], bounds)])
        last = np.mean([e[-1] for e in np.split(ok, bounds)])
        h = float(learned[ok].mean()) if ok.any() else float("nan")
        n = float(learned[~ok].mean()) if (~ok).any() else float("nan")
        corr = pearson(learned, r["rew"])
        print(
            f"{step:8d}  {learned_ret:14.1f}  {true_ret:11.1f}"
            f"  {last:9.2f}  {h:18.3f}  {n:10.3f}  {corr:.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
