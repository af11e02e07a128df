"""How saturated a victim's tanh is on its own states: what the gradient through it keeps.

For each victim: 5 clean episodes on its own task (env seed 1000, deterministic action);
at every visited state the pre-tanh mean ``loc`` and std of its actor. Prints the median std,
the share of action dimensions with |loc| > 2 (tanh' < 0.071), and the mean of tanh'(loc) =
1 - tanh(loc)^2: the factor by which the gradient of an action-space loss through the victim's
tanh is shrunk against the same loss on the pre-tanh mean.

    python benchmarks/victims/sb3/saturation.py zoo:window-close window-close \
        benchmarks/victims/sb3/sac-window-close-s1/victim window-close
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from battle.envs.metaworld import make_metaworld_env
from battle.victims import load_victim


def measure(victim_path: str, task: str, episodes: int = 5) -> dict[str, float | str]:
    victim = load_victim(victim_path, torch.device("cpu"))
    env = make_metaworld_env(task, 1000)
    obs, _ = env.reset(seed=1000)
    locs, stds, successes = [], [], 0
    for _ in range(episodes):
        done, success = False, 0.0
        while not done:
            x = torch.as_tensor(obs, dtype=torch.float32)[None]
            with torch.no_grad():
                dist = victim.distribution(x)
            locs.append(dist.loc[0].numpy())
            stds.append(dist.scale[0].numpy())
            obs, _, term, trunc, info = env.step(np.tanh(dist.loc[0].numpy()))
            success = max(success, float(info.get("success", 0.0)))
            done = term or trunc
        successes += int(success > 0)
        obs, _ = env.reset()
    loc, std = np.stack(locs), np.stack(stds)
    return {
        "victim": victim_path,
        "task": task,
        "states": int(loc.shape[0]),
        "own_task_success": successes / episodes,
        "median_std": float(np.median(std)),
        "share_abs_loc_over_2": float(np.mean(np.abs(loc) > 2)),
        "median_abs_loc": float(np.median(np.abs(loc))),
        "mean_tanh_grad": float(np.mean(1 - np.tanh(loc) ** 2)),
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    pairs = sys.argv[1:]
    for path, task in zip(pairs[::2], pairs[1::2], strict=True):
        print(json.dumps(measure(path, task)))
