"""What a Decision Transformer costs on this CPU: one training step of the original recipe,
and the attack losses' forward + backward to the states, split (the stored past without
gradients, `DTVictim._predict_split`) against the whole window.

    OMP_NUM_THREADS=1 python benchmarks/dt/cost.py [--repeats 5] > benchmarks/dt/cost.json

Random weights and data of HalfCheetah's sizes (17 states, 6 actions); times are the median
of ``--repeats`` timed calls after two warm-up calls, on one torch thread.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

from battle.victims.dt import DTVictim
from battle.victims.dt_train import DTConfig, make_model
from battle.victims.memory import Context

OBS, ACT = 17, 6


def _median_s(fn: Callable[[], Any], repeats: int) -> float:
    for _ in range(2):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--batch", type=int, default=64, help="contexts per loss batch")
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = DTConfig()
    k, b = config.context, config.batch_size
    model = make_model(OBS, ACT, config)
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr)
    batch = {
        "states": torch.randn(b, k, OBS),
        "actions": torch.rand(b, k, ACT) * 2 - 1,
        "returns_to_go": torch.rand(b, k, 1),
        "timesteps": torch.randint(0, config.max_ep_len, (b, k)),
        "attention_mask": torch.ones(b, k),
    }

    def train_step() -> None:
        out = model(**batch, return_dict=True)
        loss = ((out.action_preds - batch["actions"]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    victim = DTVictim(make_model(OBS, ACT, config), np.zeros(OBS), np.ones(OBS), k, 3000.0)
    n = args.batch
    ctx = Context(
        torch.randn(n, k - 1, OBS),
        torch.rand(n, k - 1, ACT),
        torch.rand(n, k) * 3000,
        torch.arange(k).repeat(n, 1),
        torch.ones(n, k),
    )
    obs = torch.randn(n, OBS, requires_grad=True)

    def split() -> None:
        victim(obs, ctx).sum().backward()

    def whole() -> None:
        states = torch.cat([ctx.states, obs.unsqueeze(1)], dim=1)
        actions = torch.cat([ctx.actions, obs.new_zeros(n, 1, ACT)], dim=1)
        with sdpa_kernel(SDPBackend.MATH):
            victim._model(states, actions, ctx).action_preds[:, -1].sum().backward()

    result = {
        "recipe": {"batch": b, "context": k, "embed": config.embed, "layers": config.layers},
        "train_step_s": _median_s(train_step, args.repeats),
        "loss_batch": n,
        "loss_split_s": _median_s(split, args.repeats),
        "loss_whole_s": _median_s(whole, args.repeats),
        "torch": torch.__version__,
    }
    result["split_speedup"] = result["loss_whole_s"] / result["loss_split_s"]
    result["recipe_100k_steps_h"] = result["train_step_s"] * config.steps / 3600
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
