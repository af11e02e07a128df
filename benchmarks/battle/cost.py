"""Milliseconds per BATTLE training iteration, broken down, at a preset's sizes.

Times, on random replay data: one env step of the perturbed victim, one intention SAC update,
one inner adversary step, one outer (meta-gradient) step, one reward-model epoch over the
label budget and one relabelling of a full buffer; then the same matrix products alone
(forward + backward of each MLP at that batch), to show how far the whole is from the
machine's limit.

Reward learning is amortised two ways, both as if every query round trained all its epochs
(the runs' accuracy stays near 0.8, under the 0.97 early stop, so they do): ``reward_learning
_per_step_ms`` prices every round at the full label budget (an upper bound; the only figure
in ``cost-idle.json``), ``reward_schedule_per_step_ms`` at the labels each round really has (an
epoch's cost grows linearly with them). ``run_minutes`` adds the in-training evaluations
(attack and intention, ``attack_eval_episodes`` each, every ``eval_every`` steps) and
estimates one run's compute on an otherwise idle machine.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/battle/cost.py
       [--preset cpu --scenario manipulation --task drawer-open
        --victim benchmarks/victims/sac300k-drawer-open-seed1 --labels 9000]
The bracketed arguments give ``cost-long-drawer-open.json`` (its file says ``--preset long``,
the former name of ``cpu``). ``cost-idle.json`` and ``cost-loaded.json`` were measured with the
defaults (opposite drawer-open, its zoo victim) under the retired 30k-step preset that ``cpu``
replaced.
"""

from __future__ import annotations

import argparse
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


def mlp_fb(sizes: list[int], batch: int) -> float:
    """Forward + backward of a plain ReLU MLP of these widths at this batch (ms)."""
    layers = [torch.nn.Linear(i, j) for i, j in itertools.pairwise(sizes)]
    x = torch.randn(batch, sizes[0])

    def run() -> None:
        h = x
        for layer in layers:
            h = layer(h).relu()
        h.sum().backward()

    return timed(run, 50)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scenario", default="opposite")
    parser.add_argument("--task", default="drawer-open")
    parser.add_argument("--victim", default="", help="zoo name or folder; empty: the scenario's")
    parser.add_argument("--labels", type=int, default=0, help="label budget; 0: the preset's")
    args = parser.parse_args()
    cfg = battle_preset(args.preset)
    if args.labels:
        cfg = replace(cfg, pebble=replace(cfg.pebble, max_feedback=args.labels))
    dev = torch.device("cpu")
    rng = np.random.default_rng(0)
    scenario = make_scenario(args.scenario, args.task)
    if args.victim:
        scenario = replace(scenario, victim=args.victim)
    env = scenario.make_env(0)
    victim = load_victim(scenario.victim)
    pc = cfg.pebble
    adv = Adversary(39, cfg.threat, dev, cfg.adversary_hidden, cfg.adversary_lr)
    sac = SAC(39, 4, pc.sac, dev)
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

    sac_batch = buf.sample(pc.sac.batch_size, rng, dev)
    reward = RewardEnsemble(39, 4, pc.reward, dev)
    k, n = pc.segment, pc.max_feedback
    pairs = LabelledPairs(
        rng.normal(size=(n, k, 39)).astype(np.float32),
        rng.uniform(-1, 1, (n, k, 4)).astype(np.float32),
        rng.normal(size=(n, k, 39)).astype(np.float32),
        rng.uniform(-1, 1, (n, k, 4)).astype(np.float32),
        rng.integers(0, 2, n).astype(np.float32),
    )
    reward.config = replace(pc.reward, max_epochs=1, stop_accuracy=2.0)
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
    epochs, relabel = pc.reward.max_epochs, rows["relabel_buffer_ms"]
    q = pc.queries_per_round
    rounds = n // q
    rows["reward_learning_per_step_ms"] = (
        rounds * (epochs * rows["reward_epoch_ms"] + relabel) / pc.total_steps
    )
    held = [min(n, q * (i + 1)) for i in range(-(-n // q))]  # labels held at each round
    rows["reward_schedule_per_step_ms"] = (
        sum(epochs * rows["reward_epoch_ms"] * h / n + relabel for h in held) / pc.total_steps
    )
    per_iter = (
        rows["env_step_ms"]
        + pc.updates_per_step * rows["intention_sac_update_ms"]
        + rows["inner_step_ms"] * cfg.inner_updates / cfg.inner_every
        + rows["outer_step_ms"] / cfg.outer_every
    )
    rows["iteration_ms"] = per_iter + rows["reward_learning_per_step_ms"]
    episode = pc.max_episode_steps or int(getattr(env.spec, "max_episode_steps", None) or 500)
    rows["eval_per_step_ms"] = (
        2 * cfg.attack_eval_episodes * episode * rows["env_step_ms"] / pc.eval_every
    )
    rows["run_minutes"] = (
        pc.total_steps
        * (per_iter + rows["reward_schedule_per_step_ms"] + rows["eval_per_step_ms"])
        / 60_000
    )

    sac_widths = list(pc.sac.hidden)
    adv_widths = list(cfg.adversary_hidden)
    victim_widths = [m.in_features for m in victim.modules() if isinstance(m, torch.nn.Linear)]
    sb = pc.sac.batch_size
    bare = pc.updates_per_step * (
        3 * mlp_fb([43, *sac_widths, 1], sb) * 2  # twin critics: target, current, actor pass
        + 2 * mlp_fb([39, *sac_widths, 8], sb)  # actor sample twice
    ) + cfg.inner_updates / cfg.inner_every * (
        mlp_fb([39, *adv_widths, 78], b) + mlp_fb([*victim_widths, 8], b)
    )
    rows["bare_matmul_ms"] = bare
    rows["ratio_whole_to_bare"] = rows["iteration_ms"] / bare
    print(json.dumps({k: round(v, 3) for k, v in rows.items()}, indent=2))


if __name__ == "__main__":
    main()
