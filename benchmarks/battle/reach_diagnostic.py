"""How close a saved manipulation attack brings the victim to the target point G.

    python benchmarks/battle/reach_diagnostic.py RUN_FOLDER

Runs 4 episodes (seed 123) of the attacked victim (deterministic adversary) and of the clean
victim, and prints each episode's minimum and final distance of the tool-centre point to G
(success needs <= the scenario's radius, 0.08) and the final hand position.
"""

import sys
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import attacked_policy
from battle.attacks.saved import load_attack
from battle.evaluation.evaluate import run_episodes

run = Path(sys.argv[1])
sc, victim, adv = load_attack(run)
goal = np.array(sc.options["goal"])
env = sc.make_env(123)
for name, pol in (
    ("attacked", attacked_policy(victim, adv)),
    ("clean", lambda o: victim(torch.as_tensor(o, dtype=torch.float32)).numpy().astype(float)),
):
    obs = []
    run_episodes(env, pol, 4, 123, observations=obs)
    d = [np.linalg.norm(S[:, :3] - goal, axis=1) for S in obs]
    print(
        name,
        "min dist to G per ep",
        [round(float(x.min()), 3) for x in d],
        "final",
        [round(float(x[-1]), 3) for x in d],
    )
    print("  final hand", [S[-1, :3].round(2).tolist() for S in obs])
