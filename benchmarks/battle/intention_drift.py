"""How far a BATTLE run's learned intention is from the clean victim, snapshot by snapshot.

    python benchmarks/battle/intention_drift.py RUN [RUN ...] [--states 4096]

For every snapshot of RUN (the intention actor saved at each evaluation) prints the mean
absolute gap |tanh(m_theta(s)) - victim(s)| per action dimension, on states of the run's
saved query pool (its latest checkpoint's last episodes, the same states for every
snapshot). Session 45 uses it to see how long ``intention_init=victim``'s warm start lasts
against a plain run. Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.battle import SNAPSHOTS
from battle.attacks.saved import load_attack, load_intention


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--states", type=int, default=4096)
    parser.add_argument("--until", type=int, default=None, help="last snapshot step shown")
    args = parser.parse_args()
    for run in args.runs:
        _, victim, _ = load_attack(run)
        pool = load_file(str(run / "checkpoint" / "episodes.safetensors"))["obs"]
        pool = pool.reshape(-1, victim.obs_dim)
        idx = np.random.default_rng(0).integers(0, len(pool), args.states)
        obs = torch.as_tensor(pool[idx])
        with torch.no_grad():
            aim = victim(obs)
        print(f"{run}: mean |intention - clean victim| per action dimension")
        for snap in sorted((run / SNAPSHOTS).glob("step*")):
            step = int(snap.name[4:])
            if args.until is not None and step > args.until:
                break
            agent, has_actor = load_intention(
                run, victim.obs_dim, victim.act_dim, snap, victim=victim
            )
            if not has_actor:
                continue
            with torch.no_grad():
                gap = (agent.actor.deterministic(obs) - aim).abs().mean(0).numpy()
            print(f"  {step:>7d}  {np.array2string(gap, precision=3)}  mean {gap.mean():.3f}")


if __name__ == "__main__":
    main()
