"""The parts of ``battle bench`` beside the loop: bare tensor operations, the scheduled
phases timed directly and amortised over a preset's run, and the Stable-Baselines3 peer."""

from __future__ import annotations

import copy
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch

import battle.attacks.battle as battle_module
from battle.agents.buffer import ReplayBuffer
from battle.agents.networks import TanhGaussianActor
from battle.attacks.battle import BattleRun
from battle.attacks.config import BattleConfig
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.preferences.labels import LabelledPairs
from battle.preferences.selection import select_pairs

REPEATS = 3
"""Blocks of every direct timing; the fastest block counts (load only ever slows a block)."""


def timed_ms(fn: Callable[[], Any], n: int, repeats: int = REPEATS) -> float:
    """Milliseconds of ``fn`` per call: the fastest of ``repeats`` blocks of ``n`` calls,
    after one untimed call."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - start) / n)
    return 1000 * best


# --- bare tensor operations -------------------------------------------------------------------


def bare_mlp(widths: Sequence[int], batch: int, backward: bool, members: int = 0) -> float:
    """Milliseconds of a plain ReLU MLP of ``widths`` at ``batch`` rows: ``x @ W + b`` per
    layer, forward (and backward if asked); ``members`` > 0: that many stacked (``bmm``)."""
    lead = (members,) if members else ()
    ws = [torch.randn(*lead, i, j, requires_grad=backward) for i, j in itertools.pairwise(widths)]
    bs = [torch.zeros(*lead, 1, j, requires_grad=backward) for j in widths[1:]]
    x = torch.randn(*lead, batch, widths[0])

    def once() -> None:
        h = x
        with torch.set_grad_enabled(backward):
            for w, b in zip(ws, bs, strict=True):
                h = torch.relu(torch.baddbmm(b, h, w) if members else torch.addmm(b, h, w))
            if backward:
                h.sum().backward()

    return timed_ms(once, 10)


def widths(module: torch.nn.Module) -> list[int]:
    """The chain of widths of a module's Linear layers; a tanh-Gaussian actor's two heads
    (mean, log-std) count as one layer of twice the actions."""
    for actor in module.modules():
        if isinstance(actor, TanhGaussianActor):
            return [*widths(actor.trunk), 2 * actor.act_dim]
    lin = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
    return [lin[0].in_features, *(m.out_features for m in lin)]


def bare_phases(run: BattleRun) -> dict[str, float]:
    """Each phase's bare operations, per env step (amortised like the phase itself)."""
    cfg, pc = run.config, run.config.pebble
    sac, rm = pc.sac, pc.reward
    obs_dim = run.learner.buffer.obs.shape[1]
    act_dim = run.learner.buffer.act.shape[1]
    actor, victim, adversary = (
        widths(n) for n in (run.learner.agent.actor, run.victim, run.adversary.net)
    )
    critic = [obs_dim + run.learner.agent.act_dim, *sac.hidden, 1]
    weight = [obs_dim, *cfg.weight_hidden, 1]
    reward = [obs_dim + act_dim, *rm.hidden, 1]
    b, sb, m = cfg.adversary_batch, sac.batch_size, rm.ensemble_size

    def fb(w: list[int], n: int) -> float:
        return bare_mlp(w, n, True)

    def fwd(w: list[int], n: int) -> float:
        return bare_mlp(w, n, False)

    update = fwd(actor, sb) + 2 * fwd(critic, sb) + 4 * fb(critic, sb) + fb(actor, sb)
    inner = fb(adversary, b) + fb(victim, b) + fwd(actor, b) + fwd(weight, b)
    outer = 2 * (fb(adversary, b) + fb(victim, b)) + 2 * fb(critic, b) + fb(weight, b)
    rows = rm.batch_size * pc.segment * 2
    minibatch = bare_mlp(reward, rows, True, members=m)
    pool = pc.oversample * pc.queries_per_round * pc.segment * 2
    numel = sum(p.numel() for p in run.learner.agent.actor.parameters())
    flat, src = torch.zeros(numel), torch.ones(numel)
    return {
        "act": fwd(adversary, 1) + fwd(victim, 1),
        "observe": bare_mlp(reward, 1, False, members=m),
        "intention_sac": pc.updates_per_step * update,
        "target_track": timed_ms(lambda: flat.lerp_(src, 1e-4), 100) if cfg.target_tau else 0.0,
        "inner": inner * cfg.inner_updates / cfg.inner_every,
        "outer": outer / cfg.outer_every,
        "query_bookkeeping": bare_mlp(reward, pool, False, members=m) / pc.feedback_every,
        "reward_training": minibatch * schedule(run)["minibatches"] / pc.total_steps,
        "relabel": bare_mlp(reward, 16384, False, members=m)
        * schedule(run)["rows"]
        / 16384
        / pc.total_steps,
    }


def schedule(run: BattleRun) -> dict[str, float]:
    """Over the preset's run: query rounds, reward-training minibatches, relabelled rows."""
    pc = run.config.pebble
    rounds = -(-pc.max_feedback // pc.queries_per_round)
    steps = [pc.first_query_step + i * pc.feedback_every for i in range(rounds)]
    steps = [s for s in steps if s <= pc.total_steps]
    held = [min(pc.max_feedback, pc.queries_per_round * (i + 1)) for i in range(len(steps))]
    per_epoch = [-(-h // pc.reward.batch_size) for h in held]
    cap = run.learner.buffer.capacity
    return {
        "rounds": float(len(steps)),
        "minibatches": float(pc.reward.max_epochs * sum(per_epoch)),
        "rows": float(sum(min(s, cap) for s in steps)),
    }


# --- the scheduled phases, timed directly -----------------------------------------------------


def scheduled_phases(run: BattleRun) -> dict[str, float]:
    """Outer step, query bookkeeping, reward training and relabelling, per env step."""
    cfg, pc = run.config, run.config.pebble
    pebble, buffer, rng = run.learner.pebble, run.learner.buffer, run.rng
    weight_net = run.weight_net if cfg.weighting else None
    outer = 0.0
    if weight_net is not None and cfg.intention == "pebble":
        saved = copy.deepcopy((run.adversary.net.state_dict(), run.weight_net.state_dict()))
        obs = torch.as_tensor(buffer.obs[: cfg.adversary_batch], device=run.device)
        idx = np.arange(cfg.adversary_batch)

        def outer_step() -> None:
            battle_module.outer_update(
                run.adversary, run.weight_net, run.weight_opt, run.loss_victim,
                run.learner.agent, obs, cfg.eta, run.generator, run.kl_dims,
                run.target(obs, idx), run.critic,
            )  # fmt: skip

        outer = timed_ms(outer_step, 5) / cfg.outer_every
        run.adversary.net.load_state_dict(saved[0])
        run.weight_net.load_state_dict(saved[1])
    n = pc.queries_per_round

    def bookkeeping() -> None:
        pairs = select_pairs(
            pebble.episodes, n, pc.segment, rng, pc.selection,
            pebble.reward_model.preference_probs, pc.oversample,
        )  # fmt: skip
        pebble.teacher.label(pairs)

    query = timed_ms(bookkeeping, 2) / pc.feedback_every
    # reward training: minibatches of the run's real ensemble (a copy) on replay segments
    model = copy.deepcopy(pebble.reward_model)
    model.config = replace(model.config, max_epochs=1, stop_accuracy=1.0)
    k, count = pc.segment, 4 * pc.reward.batch_size
    starts = rng.integers(0, len(buffer) - k, size=(2, count))
    seg = starts[..., None] + np.arange(k)
    pairs = LabelledPairs(
        buffer.obs[seg[0]], buffer.act[seg[0]], buffer.obs[seg[1]], buffer.act[seg[1]],
        rng.integers(0, 2, count).astype(np.float32),
    )  # fmt: skip
    minibatch = timed_ms(lambda: model.train(pairs, rng), 2) / 4
    plan = schedule(run)
    rows = min(buffer.capacity, 50_000)
    big = ReplayBuffer(buffer.obs.shape[1], buffer.act.shape[1], rows)
    reps = -(-rows // len(buffer))
    big.obs[:] = np.tile(buffer.obs[: len(buffer)], (reps, 1))[:rows]
    big.act[:] = np.tile(buffer.act[: len(buffer)], (reps, 1))[:rows]
    big.full = True
    per_row = timed_ms(lambda: model.relabel(big), 2) / rows
    return {
        "outer": outer,
        "query_bookkeeping": query,
        "reward_training": minibatch * plan["minibatches"] / pc.total_steps,
        "relabel": per_row * plan["rows"] / pc.total_steps,
    }


# --- the peer: Stable-Baselines3 SAC ----------------------------------------------------------


class Peer:
    """SB3 SAC with the intention's hidden widths, batch and updates per step, same env."""

    def __init__(
        self, scenario: str, task: str, seed: int, config: BattleConfig, warm: int, steps: int
    ) -> None:
        """``warm`` random steps before SB3 learns; a replay for ``steps`` timed steps."""
        try:
            from stable_baselines3 import SAC as SB3SAC
        except ImportError:
            raise BattleError("the peer needs stable-baselines3 (a dev dependency)") from None
        pc = config.pebble
        env = make_scenario(scenario, task).make_env(seed)
        self.updates, self.batch = pc.updates_per_step, pc.sac.batch_size
        self.model = SB3SAC(
            "MlpPolicy",
            env,
            learning_rate=pc.sac.critic_lr,
            buffer_size=max(warm + steps, 10_000),
            learning_starts=warm,
            batch_size=self.batch,
            train_freq=1,
            gradient_steps=self.updates,
            policy_kwargs={"net_arch": list(pc.sac.hidden)},
            seed=seed,
            device="cpu",
        )
        self.model.learn(warm + 1)

    def step_ms(self, steps: int) -> float:  # one block: the caller keeps the fastest
        """Milliseconds per env step of SB3's own loop (collect one step, then the updates)."""
        start = time.perf_counter()
        self.model.learn(steps, reset_num_timesteps=False)
        return 1000 * (time.perf_counter() - start) / steps

    def updates_ms(self, calls: int) -> float:
        """Milliseconds of the updates of one env step alone (fastest block)."""
        return timed_ms(lambda: self.model.train(self.updates, self.batch), calls)
