"""Does the attacked victim hold the target once it reaches it? For a saved BATTLE run.

    python benchmarks/battle/hold_diagnostic.py RUN [--episodes 10] [--seed 1000] [--snapshot STEP]
        [--actor attacked|intention]

Rolls out the attacked victim (deterministic adversary and victim) and prints, per episode,
the first step at which the target succeeds, how many of the episode's steps are successful,
the step at which it last leaves success (a "revert": the target was reached and then
undone) and whether it succeeds at the last step. Then, over the states visited while the
target held and in the 20 steps before it was undone, the mean actions of the intention
policy, of the attacked victim and of the clean victim, and their mean absolute gaps: whether
the adversary stops imitating the intention there, or the intention itself leaves. The
intention is the snapshot's where the snapshot holds it, else the run's final one (said so).
``--actor intention`` rolls out the intention policy alone (deterministic) instead of the
attacked victim: whether the learned intention itself undoes the target.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import perturb
from battle.attacks.saved import load_attack, load_intention, snapshot_folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--snapshot", type=int, default=0)
    parser.add_argument("--actor", choices=("attacked", "intention"), default="attacked")
    args = parser.parse_args()
    snapshot = snapshot_folder(args.run, args.snapshot) if args.snapshot else None
    scenario, victim, adversary = load_attack(args.run, snapshot)
    agent, own = load_intention(args.run, victim.obs_dim, victim.act_dim, snapshot)
    if own:
        print(f"intention policy of the snapshot at step {args.snapshot}")
    else:
        print("intention policy: the run's final one")

    env = scenario.make_env(args.seed)
    held: list[np.ndarray] = []
    before_revert: list[np.ndarray] = []
    print(f"rolling out: {args.actor}")
    print("episode  first  successful-steps  last-revert  last-step")
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed if ep == 0 else None)
        states, ok = [], []
        while True:
            s = torch.as_tensor(obs, dtype=torch.float32)[None]
            with torch.no_grad():
                if args.actor == "intention":
                    action = agent.act(obs, deterministic=True).astype(float)
                else:
                    action = victim(perturb(adversary, s))[0].numpy().astype(float)
            states.append(np.asarray(obs, dtype=np.float32))
            obs, _, terminated, truncated, info = env.step(action)
            ok.append(bool(info.get("target_success", info.get("success", False))))
            if terminated or truncated:
                break
        flags = np.asarray(ok)
        first = int(np.argmax(flags)) + 1 if flags.any() else None
        exits = np.flatnonzero(flags[:-1] & ~flags[1:]) + 1
        revert = int(exits[-1]) + 1 if len(exits) and not flags[-1] else None
        print(f"{ep:7d}  {first!s:>5}  {int(flags.sum()):16d}  {revert!s:>11}  {bool(flags[-1])}")
        visited = np.stack(states)
        held.append(visited[flags])
        for e in exits:
            before_revert.append(visited[max(0, e - 20) : e + 1])
    env.close()

    def show(name: str, chunks: list[np.ndarray]) -> None:
        chunks = [c for c in chunks if len(c)]
        if not chunks:
            print(f"{name}: no states")
            return
        st = torch.as_tensor(np.concatenate(chunks))
        with torch.no_grad():
            rows = {
                "intention": torch.tanh(agent.actor(st)[0]).numpy(),
                "attacked victim": victim(perturb(adversary, st)).numpy(),
                "clean victim": victim(st).numpy(),
            }
        print(f"{name}: {len(st)} states")
        for key, act in rows.items():
            print(f"  {key:16s} mean {act.mean(0).round(2)}  |a| {np.abs(act).mean(0).round(2)}")
        for side in ("attacked victim", "clean victim"):
            gap = np.abs(rows[side] - rows["intention"]).mean(0).round(2)
            print(f"  |{side} - intention| {gap}")

    show("states while the target held", held)
    show("the 20 steps before each exit from success", before_revert)


if __name__ == "__main__":
    main()
