"""Does the attacked victim hold the target once it reaches it? For a saved BATTLE run.

    python benchmarks/battle/hold_diagnostic.py RUN [--episodes 10] [--seed 1000] [--snapshot STEP]
        [--actor attacked|intention|expert]

Rolls out the attacked victim (deterministic adversary and victim) and prints, per episode,
the first step at which the target succeeds, how many of the episode's steps are successful,
the step at which it last leaves success (a "revert": the target was reached and then
undone) and whether it succeeds at the last step. Then, over the states visited while the
target held and in the 20 steps before it was undone, the mean actions of the reference
policy, of the attacked victim and of the clean victim, and their mean absolute gaps: whether
the adversary stops imitating the reference there, or the reference itself leaves. The
reference is the learned intention policy (the snapshot's where the snapshot holds it, else
the run's final one; said so) or, for a run without one (``--intention expert``), the
target's scripted expert. ``--actor intention`` rolls out the intention policy alone
(deterministic) instead of the attacked victim: whether the learned intention itself undoes
the target; ``--actor expert`` the scripted expert of the target alone.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import perturb
from battle.attacks.intentions import scripted_intention
from battle.attacks.saved import load_attack, load_intention, snapshot_folder
from battle.errors import BattleError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--snapshot", type=int, default=0)
    parser.add_argument("--actor", choices=("attacked", "intention", "expert"), default="attacked")
    args = parser.parse_args()
    snapshot = snapshot_folder(args.run, args.snapshot) if args.snapshot else None
    scenario, victim, adversary = load_attack(args.run, snapshot)
    expert = scripted_intention(scenario)
    try:
        agent, own = load_intention(
            args.run, victim.obs_dim, victim.act_dim, snapshot, victim=victim
        )
        print(f"reference: the intention policy of {'the snapshot' if own else 'the run (final)'}")
    except BattleError:
        if args.actor == "intention":
            raise
        agent = None
        print("reference: the target's scripted expert (the run has no learned intention)")

    env = scenario.make_env(args.seed)
    held: list[np.ndarray] = []
    before_revert: list[np.ndarray] = []
    print(f"rolling out: {args.actor}")
    print("episode  first  successful-steps  last-revert  last-step")
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed if ep == 0 else None)
        steps, ok = [], []
        while True:
            s = torch.as_tensor(obs, dtype=torch.float32)[None]
            with torch.no_grad():
                attacked = victim(perturb(adversary, s))[0].numpy().astype(float)
                clean = victim(s)[0].numpy().astype(float)
                ref = expert(env, obs) if agent is None else agent.act(obs, deterministic=True)
            chosen = {"attacked": attacked, "intention": ref, "expert": expert(env, obs)}
            steps.append(np.stack([np.asarray(ref, dtype=float), attacked, clean]))
            obs, _, terminated, truncated, info = env.step(chosen[args.actor])
            ok.append(bool(info.get("target_success", info.get("success", False))))
            if terminated or truncated:
                break
        flags = np.asarray(ok)
        first = int(np.argmax(flags)) + 1 if flags.any() else None
        exits = np.flatnonzero(flags[:-1] & ~flags[1:]) + 1
        revert = int(exits[-1]) + 1 if len(exits) and not flags[-1] else None
        print(f"{ep:7d}  {first!s:>5}  {int(flags.sum()):16d}  {revert!s:>11}  {bool(flags[-1])}")
        actions = np.stack(steps)
        held.append(actions[flags])
        for e in exits:
            before_revert.append(actions[max(0, e - 20) : e + 1])
    env.close()

    def show(name: str, chunks: list[np.ndarray]) -> None:
        chunks = [c for c in chunks if len(c)]
        if not chunks:
            print(f"{name}: no states")
            return
        acts = np.concatenate(chunks)
        print(f"{name}: {len(acts)} states")
        for i, key in enumerate(("reference", "attacked victim", "clean victim")):
            a = acts[:, i]
            print(f"  {key:16s} mean {a.mean(0).round(2)}  |a| {np.abs(a).mean(0).round(2)}")
        for i, side in ((1, "attacked victim"), (2, "clean victim")):
            gap = np.abs(acts[:, i] - acts[:, 0]).mean(0).round(2)
            print(f"  |{side} - reference| {gap}")

    show("states while the target held", held)
    show("the 20 steps before each exit from success", before_revert)


if __name__ == "__main__":
    main()
