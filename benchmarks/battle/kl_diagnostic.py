"""Where the inner loss's KL sits for a saved BATTLE run: per action dimension, on states of
its saved query pool, between the perturbed victim and the run's intention policy.

    python benchmarks/battle/kl_diagnostic.py RUN_FOLDER

Prints each side's mean |pre-tanh mean| and median std per dimension, the exact KL per
dimension, and the mean action gap |tanh(m_victim) - tanh(m_theta)| attacked and clean.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.bilevel import intention_distribution
from battle.attacks.config import BattleConfig
from battle.attacks.kl import gaussian_kl
from battle.attacks.saved import load_attack, load_intention
from battle.utils.checkpoint import config_from_dict, read_json


def main(run: Path, states: int = 4096) -> None:
    _, victim, adversary = load_attack(run)
    config = config_from_dict(BattleConfig, read_json(run / "config.json"))
    agent, _ = load_intention(run, victim.obs_dim, victim.act_dim, victim=victim)
    pool = load_file(str(run / "checkpoint" / "episodes.safetensors"))["obs"]
    pool = pool.reshape(-1, victim.obs_dim)
    idx = np.random.default_rng(0).integers(0, len(pool), states)
    obs = torch.as_tensor(pool[idx])
    target = intention_distribution(agent.actor, obs)
    with torch.no_grad():
        attacked = victim.distribution(config.threat.apply(obs, adversary.delta(obs)))
        clean = victim.distribution(obs)
    for name, d in (("intention", target), ("attacked victim", attacked), ("clean victim", clean)):
        print(
            f"{name:16s} |pre-tanh mean| {d.loc.abs().mean(0).numpy().round(2)}"
            f"  median std {d.scale.median(0).values.numpy().round(3)}"
        )
    per_dim = torch.stack(
        [
            gaussian_kl(
                attacked.loc[:, [j]],
                attacked.scale[:, [j]],
                target.loc[:, [j]],
                target.scale[:, [j]],
            )
            for j in range(victim.act_dim)
        ],
        -1,
    )
    per_dimension = per_dim.mean(0).numpy().round(2)
    print(f"exact KL {per_dim.sum(-1).mean():.2f} nats; per dimension {per_dimension}")
    for name, d in (("attacked", attacked), ("clean", clean)):
        gap = (torch.tanh(d.loc) - torch.tanh(target.loc)).abs().mean(0)
        print(f"action gap {name:8s} {gap.numpy().round(3)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
