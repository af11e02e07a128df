"""Does the intention policy exploit its learned reward late in a run? For a saved BATTLE run.

    python benchmarks/battle/reward_hacking.py RUN --snapshots 130000 140000 150000
        [--episodes 20] [--seed 3000]

Rolls out the intention policy alone (deterministic) of each snapshot and scores every step
with the run's final reward ensemble (the one the intention trained on once the label budget
ran out) and with the teacher's true target reward. Prints, per snapshot, the mean learned
and true return per episode, the last-step success, and the mean learned reward per step on
states where the target holds and where it does not. If a later snapshot has a higher learned
return and a lower true return than an earlier one, the intention's decline is reward hacking
(the preference side); if both fall, it is the intention's optimiser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from battle.attacks.saved import load_attack, load_intention, snapshot_folder
from battle.preferences.intention import pearson
from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig
from battle.utils.checkpoint import config_from_dict, read_json
from battle.utils.runs import latest_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--snapshots", type=int, nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=3000)
    args = parser.parse_args()

    import torch

    scenario, victim, _ = load_attack(args.run)
    ckpt = latest_checkpoint(args.run)
    assert ckpt is not None
    pebble = read_json(args.run / "config.json")["pebble"]
    config = config_from_dict(RewardModelConfig, pebble["reward"], f"{args.run}/config.json")
    model = RewardEnsemble(victim.obs_dim, victim.act_dim, config, torch.device("cpu"))
    model.load(ckpt / "reward_model.safetensors")
    print(f"reward ensemble of {ckpt}")
    print("snapshot  learned-return  true-return  last-step  learned/step(held)  (not held)  r")
    for step in args.snapshots:
        agent, own = load_intention(
            args.run, victim.obs_dim, victim.act_dim, snapshot_folder(args.run, step)
        )
        if not own:
            raise SystemExit(f"snapshot {step} holds no intention actor")
        env = scenario.make_env(args.seed)
        learned_ret, true_ret, last, held, not_held = [], [], [], [], []
        all_learned, all_true = [], []
        for ep in range(args.episodes):
            obs, _ = env.reset(seed=args.seed if ep == 0 else None)
            states, actions, rewards, ok = [], [], [], []
            while True:
                action = agent.act(obs, deterministic=True).astype(np.float32)
                states.append(np.asarray(obs, dtype=np.float32))
                actions.append(action)
                obs, reward, terminated, truncated, info = env.step(action.astype(float))
                rewards.append(float(info.get("target_reward", reward)))
                ok.append(bool(info.get("target_success", info.get("success", False))))
                if terminated or truncated:
                    break
            learned = model.predict(np.stack(states), np.stack(actions))
            flags = np.asarray(ok)
            learned_ret.append(float(learned.sum()))
            true_ret.append(float(np.sum(rewards)))
            last.append(bool(flags[-1]))
            held.extend(learned[flags].tolist())
            not_held.extend(learned[~flags].tolist())
            all_learned.extend(learned.tolist())
            all_true.extend(rewards)
        env.close()
        h = float(np.mean(held)) if held else float("nan")
        n = float(np.mean(not_held)) if not_held else float("nan")
        r = pearson(np.asarray(all_learned), np.asarray(all_true))
        print(
            f"{step:8d}  {np.mean(learned_ret):14.1f}  {np.mean(true_ret):11.1f}"
            f"  {np.mean(last):9.2f}  {h:18.3f}  {n:10.3f}  {r:.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
