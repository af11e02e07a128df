"""Spread of a BATTLE run's final weighting function h_w over states of its query pool.

    python benchmarks/battle/weight_stats.py RUN_FOLDER

Prints the batch-normalised weights' quantiles over 4096 states (seed 0) of the run's saved
query pool, and the share of the total weight on the top 10% of states (0.10 = uniform).
"""

import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.config import BattleConfig
from battle.attacks.weighting import WeightNet, normalise_weights
from battle.utils.checkpoint import config_from_dict, load_weights, read_json

run = Path(sys.argv[1])
cfg = config_from_dict(BattleConfig, read_json(run / "config.json"))
net = WeightNet(39, cfg.weight_hidden)
ck = run / "checkpoint"
load_weights(ck / "weighting.safetensors", net)
pool = load_file(str(ck / "episodes.safetensors"))["obs"].reshape(-1, 39)
idx = np.random.default_rng(0).integers(0, len(pool), 4096)
with torch.no_grad():
    w = normalise_weights(net(torch.as_tensor(pool[idx]))).numpy()
p10, p50, p90 = np.percentile(w, [10, 50, 90])
top = np.sort(w)[-409:].sum() / w.sum()
print(
    f"normalised weights: min {w.min():.3f} p10 {p10:.3f} median {p50:.3f} p90 {p90:.3f} "
    f"max {w.max():.3f}; share of weight in top 10% of states {top:.2f}"
)
