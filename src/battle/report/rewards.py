"""Learned versus true reward of a run folder (the paper's Figure 9), without new rollouts.

A PEBBLE run (``battle pbrl``) or any attack that learned a reward (BATTLE, SA-RL, PA-AD)
saves its reward ensemble and its query pool, the last collected episodes with the
teacher's true reward of every step, in its checkpoint. :func:`reward_vs_true` scores the
pool with the ensemble, plots the last few episodes (min-max scaled, as the paper does) and
returns the Pearson correlation over every stored step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from battle.preferences.intention import pearson
from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig
from battle.report.plots import reward_traces
from battle.utils.checkpoint import config_from_dict, read_json
from battle.utils.runs import latest_checkpoint

REWARD_FILE = "reward_model.safetensors"
POOL_FILE = "episodes.safetensors"


def reward_vs_true(run_dir: Path, out: Path, episodes: int = 3) -> float | None:
    """Write the Figure 9 plot of ``run_dir`` to ``out``; None if it learned no reward.

    Returns the learned-vs-true Pearson correlation over all steps of the saved pool.
    """
    from safetensors.numpy import load_file

    ckpt = latest_checkpoint(run_dir)
    if ckpt is None or not (ckpt / REWARD_FILE).is_file() or not (ckpt / POOL_FILE).is_file():
        return None
    pool = load_file(str(ckpt / POOL_FILE))
    if "obs" not in pool or pool["lengths"].size == 0:
        return None
    data = read_json(run_dir / "config.json")
    pebble = data.get("pebble", data)  # an attack's config nests PEBBLE's
    if pebble.get("oracle"):
        return None  # trained on the true reward: no learned reward to compare
    config = config_from_dict(RewardModelConfig, pebble["reward"], f"{run_dir}/config.json")
    obs, act, true = pool["obs"], pool["act"], pool["rew"]
    model = RewardEnsemble(obs.shape[-1], act.shape[-1], config, torch.device("cpu"))
    model.load(ckpt / REWARD_FILE)
    learned = model.predict(obs, act)
    bounds = np.cumsum(pool["lengths"])[:-1]
    learned_eps, true_eps = np.split(learned, bounds), np.split(true, bounds)
    scenario = read_json(run_dir / "scenario.json")
    title = f"learned vs true reward, {scenario['name']} {scenario['task']}"
    reward_traces(learned_eps[-episodes:], true_eps[-episodes:], out, title)
    return pearson(learned, true)
