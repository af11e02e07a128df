"""How close does a manipulation attack bring the victim's actions to its KL target, and how
good is that target? For a saved BATTLE run on the manipulation scenario.

    python benchmarks/battle/target_gap.py RUN [--episodes 3] [--seed 123] [--snapshot STEP]

Rolls out the attacked victim (deterministic adversary and victim) and prints, over the
states it visits, per action dimension: the mean action of the intention policy (the run's
SAC actor), of the scripted reach controller (`--intention expert`'s target), of the
attacked victim and of the clean victim; the cosine of each arm action (dims 0-2) with the
direction to G; and the mean absolute gap of the attacked and clean victim to each target.
Ends with the closest approach of the tool-centre point to G per episode. `--snapshot STEP`
rolls out the adversary saved at that step instead of the final one, with the intention
policy of that step where the snapshot holds it (older snapshots keep only the adversary, and
the intention row is then the run's final intention policy).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import perturb
from battle.attacks.saved import load_attack, load_intention, snapshot_folder
from battle.evaluation.evaluate import run_episodes


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-9)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--snapshot", type=int, default=0)
    args = parser.parse_args()
    snapshot = snapshot_folder(args.run, args.snapshot) if args.snapshot else None
    scenario, victim, adversary = load_attack(args.run, snapshot)
    if scenario.name != "manipulation":
        raise SystemExit("target_gap.py needs a manipulation run (a reach target G)")
    goal = np.asarray(scenario.options["goal"], dtype=np.float64)
    agent, own = load_intention(args.run, victim.obs_dim, victim.act_dim, snapshot, victim=victim)
    if own:
        print(f"intention policy of the snapshot at step {args.snapshot}")
    else:
        print("intention policy: the run's final one")

    def attacked(obs: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(obs, dtype=torch.float32)[None]
        with torch.no_grad():
            return victim(perturb(adversary, s))[0].numpy().astype(float)

    visited: list[np.ndarray] = []
    env = scenario.make_env(args.seed)
    result = run_episodes(env, attacked, args.episodes, args.seed, observations=visited)
    env.close()
    states = torch.as_tensor(np.concatenate(visited), dtype=torch.float32)
    with torch.no_grad():
        intention = torch.tanh(agent.actor(states)[0]).numpy()
        victim_attacked = victim(perturb(adversary, states)).numpy()
        victim_clean = victim(states).numpy()
    to_goal = goal - states[:, :3].numpy().astype(np.float64)
    scripted = np.concatenate(
        [np.clip(10.0 * to_goal, -1.0, 1.0), -np.ones((len(states), 1))], axis=1
    )
    print(f"{len(states)} states of {args.episodes} attacked episodes (seed {args.seed}):")
    rows = {
        "intention": intention,
        "scripted reach": scripted,
        "attacked victim": victim_attacked,
        "clean victim": victim_clean,
    }
    for name, act in rows.items():
        cos = cosine(act[:, :3], to_goal)
        print(
            f"  {name:16s} mean action {act.mean(0).round(2)}  |a| {np.abs(act).mean(0).round(2)}"
            f"  cos(arm, G) mean {cos.mean():.2f} share>0.5 {(cos > 0.5).mean():.2f}"
        )
    for target in ("intention", "scripted reach"):
        for side in ("attacked victim", "clean victim"):
            gap = np.abs(rows[side] - rows[target]).mean(0).round(2)
            agree = cosine(rows[side][:, :3], rows[target][:, :3]).mean()
            print(f"  |{side} - {target}| {gap}  cos(arm) {agree:.2f}")
    per = [np.linalg.norm(v[:, :3] - goal, axis=1).min() for v in visited]
    print(f"closest approach to G per episode: {np.round(per, 3)} (success needs 0.08)")
    print(f"success any step {result.success_any:.2f}")


if __name__ == "__main__":
    main()
