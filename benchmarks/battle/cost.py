"""Milliseconds per BATTLE training iteration, broken down (cpu preset sizes).

Times, on random replay data: one env step of the perturbed victim, one intention SAC update,
one inner adversary step, one outer (meta-gradient) step, one reward-model epoch over the
preset's label budget and one relabelling of a full buffer (amortised over the run as if every
query round trained all epochs: an upper bound); then the same matrix products alone
(forward + backward of each MLP at that batch), to show how far the whole is from the
machine's limit.
Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/battle/cost.py
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import replace

import numpy as np
import torch

from battle.agents import SAC, ReplayBuffer
from battle.attacks.adversary import Adversary
from battle.attacks.battle import battle_preset
from battle.attacks.bilevel import inner_update, intention_distribution, outer_update, state_weights
from battle.attacks.weighting import WeightNet
from battle.envs import make_scenario
from battle.preferences.labels import LabelledPairs
from battle.preferences.reward_model import RewardEnsemble
from battle.victims import load_victim


def timed(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return 1000 * (time.perf_counter() - start) / n


def main() -> None:
    cfg = battle_preset("cpu")
    dev = torch.device("cpu")
    rng = np.random.default_rng(0)
    scenario = make_scenario("opposite", "drawer-open")
    env = scenario.make_env(0)
    victim = load_victim(scenario.victim)
    adv = Adversary(39, cfg.threat, dev, cfg.adversary_hidden, cfg.adversary_lr)
    sac = SAC(39, 4, cfg.pebble.sac, dev)
    wnet = WeightNet(39, cfg.weight_hidden)
    wopt = torch.optim.Adam(wnet.parameters(), lr=cfg.weight_lr)
    buf = ReplayBuffer(39, 4, 20_000)
    obs, _ = env.reset(seed=0)
    for _ in range(2000):
        x = torch.as_tensor(obs, dtype=torch.float32)
        with torch.no_grad():
            a = victim(cfg.threat.apply(x, adv.delta(x, False))).numpy()
        nxt, r, terminated, truncated, _ = env.step(a)
        buf.add(obs, a, float(r), nxt, False)
        obs = env.reset()[0] if terminated or truncated else nxt

    def env_step() -> None:
        nonlocal obs
        x = torch.as_tensor(obs, dtype=torch.float32)
        with torch.no_grad():
            a = victim(cfg.threat.apply(x, adv.delta(x, False))).numpy()
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            obs, _ = env.reset()

    b = cfg.adversary_batch
    o = torch.as_tensor(buf.obs[:b])

    def inner() -> None:
        inner_update(adv, victim, intention_distribution(sac.actor, o), state_weights(wnet, o), o)

    def outer() -> None:
        outer_update(adv, wnet, wopt, victim, sac, o, cfg.eta, None)

    sac_batch = buf.sample(cfg.pebble.sac.batch_size, rng, dev)
    pc = cfg.pebble
    reward = RewardEnsemble(39, 4, pc.reward, dev)
    k, n = pc.segment, pc.max_feedback
    pairs = LabelledPairs(
        rng.normal(size=(n, k, 39)).astype(np.float32),
        rng.uniform(-1, 1, (n, k, 4)).astype(np.float32),
        rng.normal(size=(n, k, 39)).astype(np.float32),
        rng.uniform(-1, 1, (n, k, 4)).astype(np.float32),
        rng.integers(0, 2, n).astype(np.float32),
    )
    one_epoch = replace(pc.reward, max_epochs=1, stop_accuracy=2.0)
    reward.config = one_epoch
    relabel_buf = ReplayBuffer(39, 4, pc.buffer_size)
    relabel_buf.pos, relabel_buf.full = 0, True
    rows = {
        "env_step_ms": timed(env_step, 500),
        "intention_sac_update_ms": timed(lambda: sac.update(sac_batch), 100),
        "inner_step_ms": timed(inner, 50),
        "outer_step_ms": timed(outer, 10),
        "reward_epoch_ms": timed(lambda: reward.train(pairs, rng), 3),
        "relabel_buffer_ms": timed(lambda: reward.relabel(relabel_buf), 3),
    }
    rounds = pc.max_feedback // pc.queries_per_round
    reward_per_step = (
        rounds * (pc.reward.max_epochs * rows["reward_epoch_ms"] + rows["relabel_buffer_ms"])
    ) / pc.total_steps  # worst case: every round trains all epochs
    rows["reward_learning_per_step_ms"] = reward_per_step
    per_iter = (
        rows["env_step_ms"]
        + rows["intention_sac_update_ms"]
        + rows["inner_step_ms"] * cfg.inner_updates / cfg.inner_every
        + rows["outer_step_ms"] / cfg.outer_every
        + reward_per_step
    )
    rows["iteration_ms"] = per_iter

    # the same matrix products alone: forward + backward of plain MLPs at these batch sizes
    def mlp_fb(sizes: list[int], batch: int) -> float:
        layers = [torch.nn.Linear(i, j) for i, j in itertools.pairwise(sizes)]
        x = torch.randn(batch, sizes[0])

        def run() -> None:
            h = x
            for layer in layers:
                h = layer(h).relu()
            h.sum().backward()

        return timed(run, 50)

    sb = cfg.pebble.sac.batch_size
    bare = (
        3 * mlp_fb([43, 256, 256, 1], sb) * 2  # twin critics: target, current, actor pass
        + 2 * mlp_fb([39, 256, 256, 8], sb)  # actor sample twice
        + cfg.inner_updates
        / cfg.inner_every
        * (mlp_fb([39, 256, 256, 78], b) + mlp_fb([39, 256, 256, 256, 8], b))
    )
    rows["bare_matmul_ms"] = bare
    rows["ratio_whole_to_bare"] = per_iter / bare
    print(json.dumps({k: round(v, 3) for k, v in rows.items()}, indent=2))


if __name__ == "__main__":
    main()
