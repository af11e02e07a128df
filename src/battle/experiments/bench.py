"""``battle bench``: where one BATTLE attack iteration spends its time, phase by phase.

A real :class:`~battle.attacks.battle.BattleRun` of the preset is warmed past pre-training:
the steps before the first query round act and store only (``fast`` steps: no pre-training
SAC updates), the first query round and its reward training run as in a run, then
``warm_slice`` steps of the full loop. Then ``iterations`` steps of the same loop as
``BattleRun.run`` are timed with a stopwatch around each phase, in blocks that alternate the
thread counts (a noisy machine drifts alike for all); each phase counts its fastest block, and
every direct timing its fastest of three (other jobs' load only ever slows a block). Phases
that run on a schedule (the outer h_w step, query rounds, reward training, relabelling) are
timed directly and amortised over the preset's whole run (every round's labels and buffer
size; reward training priced at ``max_epochs``, which the cpu recipe's rounds mostly run:
22 of 25 in ``benchmarks/battle/lnv-faucet-close-seed3``).

Beside each phase: the same phase reduced to its bare tensor operations (plain ``x @ W``
products with ReLU, forward and, where the phase learns, backward, at the phase's batch;
no optimiser, no Python around them), and the peer: Stable-Baselines3's SAC with the
intention's widths, batch and updates per env step on the same env, its env step included.
The ratios (phase / bare, attack step / SB3 step) are what to compare across machines.

``versus``: a second run of the same preset with more overrides, built and warmed alike and
timed in blocks interleaved with the first (same process, same thread counts), so the two
recipes' step times are compared under the same load; the result adds that variant's phases
and ``speedup`` (first step / second step) per thread count.
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import battle.attacks.battle as battle_module
from battle.attacks.battle import BattleRun
from battle.attacks.config import battle_preset
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.experiments.bench_ops import Peer, bare_phases, schedule, scheduled_phases, timed_ms
from battle.utils.overrides import apply_overrides
from battle.utils.threads import set_threads

LOOP = ("env_step", "act", "observe", "intention_sac", "target_track")
"""Phases timed inside the loop, per env step (``inner``: the adversary's updates, too)."""
SCHEDULED = ("outer", "query_bookkeeping", "reward_training", "relabel")
"""Phases timed directly and amortised over the preset's run."""


@dataclass(frozen=True)
class BenchConfig:
    """What to time: a preset's attack iteration, at some thread counts, beside SB3's SAC."""

    preset: str = "cpu"
    """BATTLE preset whose run is timed (paper, cpu, demo, tiny)."""
    scenario: str = "opposite"
    """Scenario family."""
    task: str = "faucet-close"
    """Task (opposite: the target task)."""
    iterations: int = 300
    """Timed attack iterations (env steps) per thread count."""
    blocks: int = 3
    """Blocks the iterations are split into, alternating the thread counts."""
    warm_slice: int = 100
    """Untimed steps of the full loop after the first query round, before timing."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts to time."""
    peer: bool = True
    """Time Stable-Baselines3's SAC beside (needs the dev dependency)."""
    seed: int = 0
    """Seed of the run and of the peer."""
    victim: str = ""
    """Zoo name or victim folder; empty: the scenario's."""
    labels: int = 0
    """Label budget (it sets the query rounds amortised); 0: the preset's."""
    override: str = ""
    """Field overrides of the preset (``path=value`` pairs, as ``battle attack --override``)."""
    versus: str = ""
    """More overrides (on top of ``override``) for a second variant timed in interleaved
    blocks beside the first; empty: one variant."""

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.blocks < 1 or self.warm_slice < 0:
            raise BattleError("bench needs iterations >= 1, blocks >= 1 and warm_slice >= 0")
        if not self.threads or min(self.threads) < 1:
            raise BattleError(f"bench threads must be >= 1, got {list(self.threads)}")


# --- stopwatches ------------------------------------------------------------------------------


class Stopwatch:
    """Seconds spent in named phases (wrapped callables add to their phase)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - start

        return timed


@contextmanager
def instrumented(run: BattleRun, watch: Stopwatch) -> Iterator[None]:
    """Wrap the run's phases (instance attributes and the loop module's update functions)."""
    learner, pebble = run.learner, run.learner.pebble
    patches: list[tuple[Any, str, str]] = [
        (run.env, "step", "env_step"),
        (run, "act", "act"),
        (run, "observe", "observe"),
        (learner, "update", "intention_sac"),
        (run.target, "track", "target_track"),
        (pebble, "maybe_query", "query_in_loop"),
        (learner, "relabel", "relabel_in_loop"),
        (run, "attack_updates", "attack_updates"),
        (battle_module, "outer_update", "outer_in_loop"),
    ]
    saved = [(obj, attr, getattr(obj, attr)) for obj, attr, _ in patches]
    for obj, attr, name in patches:
        setattr(obj, attr, watch.wrap(name, getattr(obj, attr)))
    try:
        yield
    finally:
        for obj, attr, original in saved:
            if obj is battle_module:
                setattr(obj, attr, original)
            else:
                delattr(obj, attr)  # back to the class's method


class Loop:
    """``BattleRun.run``'s per-step body (no logging, evaluation or checkpoints)."""

    def __init__(self, run: BattleRun) -> None:
        self.run, pc, env = run, run.config.pebble, run.env
        self.horizon = pc.max_episode_steps or int(
            getattr(env.spec, "max_episode_steps", None) or 500
        )
        self.obs, _ = env.reset(seed=pc.seed)
        self.t, self.switch, self.step_no = 0, int(run.rng.integers(0, self.horizon + 1)), 0

    def step(self, learn: bool = True) -> None:
        run = self.run
        self.step_no += 1
        step = self.step_no
        action = run.act(self.obs, self.t, self.switch, step)
        next_obs, _, terminated, truncated, info = run.env.step(action)
        self.t += 1
        done = terminated or truncated or self.t >= self.horizon
        run.observe(self.obs, action, next_obs, info, terminated, done)
        if learn:
            run.learner.learn(step)
            run.target.track()
            run.attack_updates(step)
        self.obs = next_obs
        if done:
            self.obs, _ = run.env.reset()
            self.t, self.switch = 0, int(run.rng.integers(0, self.horizon + 1))


# --- the benchmark ----------------------------------------------------------------------------


def warm_up(run: BattleRun, loop: Loop, slice_steps: int) -> None:
    """Fast steps (act and store) to the first query round, the round, then a full slice."""
    first = run.config.pebble.first_query_step
    while loop.step_no < first - 1:
        loop.step(learn=False)
    for _ in range(1 + slice_steps):
        loop.step()


def variant_run(config: BenchConfig, override: str, tmp: Path) -> tuple[BattleRun, Loop]:
    """A warmed run of the preset with ``override`` (seeded, on the CPU, the bench's labels)."""
    cfg = apply_overrides(battle_preset(config.preset), override)
    labels = config.labels or cfg.pebble.max_feedback
    pebble = replace(cfg.pebble, seed=config.seed, device="cpu", max_feedback=labels)
    scenario = make_scenario(config.scenario, config.task)
    if config.victim:
        scenario = replace(scenario, victim=config.victim)
    run = BattleRun(scenario, replace(cfg, pebble=pebble), tmp)
    loop = Loop(run)
    warm_up(run, loop, config.warm_slice)
    return run, loop


def bench(config: BenchConfig) -> dict[str, Any]:
    """Time the attack iteration by phase, its bare operations and the peer, per thread count
    (and the ``versus`` variant's iteration in interleaved blocks)."""
    overrides = [config.override]
    if config.versus:
        overrides.append(f"{config.override} {config.versus}".strip())
    per_block = -(-config.iterations // config.blocks)
    with tempfile.TemporaryDirectory(prefix="battle-bench-") as tmp:
        runs = [variant_run(config, o, Path(tmp) / str(i)) for i, o in enumerate(overrides)]
        run = runs[0][0]
        peer = None
        if config.peer:
            warm = 1000 if config.preset != "tiny" else 64
            scenario, task = config.scenario, config.task
            peer = Peer(scenario, task, config.seed, run.config, warm, config.iterations)
        watch = Stopwatch()
        blocks: dict[tuple[int, int], list[dict[str, float]]] = defaultdict(list)
        peer_step: dict[int, list[float]] = defaultdict(list)
        for _ in range(config.blocks):
            for threads in config.threads:
                set_threads(threads)
                for index, (variant, loop) in enumerate(runs):
                    watch.seconds.clear()
                    with instrumented(variant, watch):
                        start = time.perf_counter()
                        for _ in range(per_block):
                            loop.step()
                        total = time.perf_counter() - start
                    blocks[index, threads].append(block_ms(watch.seconds, total, per_block))
                if peer is not None:
                    peer_step[threads].append(peer.step_ms(per_block))
        summaries: list[dict[str, Any]] = [{} for _ in runs]
        for threads in config.threads:
            set_threads(threads)
            for index, (variant, _) in enumerate(runs):
                summaries[index][str(threads)] = summarise(
                    variant, blocks[index, threads], peer, peer_step[threads]
                )
        for variant, _ in runs:
            variant.close()
    set_threads(config.threads[0])
    result: dict[str, Any] = {
        "preset": config.preset,
        "override": config.override,
        "scenario": config.scenario,
        "task": config.task,
        "iterations": per_block * config.blocks,
        "blocks": config.blocks,
        "warm_steps": run.config.pebble.first_query_step + config.warm_slice,
        "labels": run.config.pebble.max_feedback,
        "victim": str(run.scenario.victim),
        "schedule": schedule(run),
        "threads": summaries[0],
    }
    if config.versus:
        result["versus"] = {
            "override": overrides[1],
            "schedule": schedule(runs[1][0]),
            "threads": summaries[1],
            "speedup": {
                t: round(summaries[0][t]["attack_step_ms"] / summaries[1][t]["attack_step_ms"], 3)
                for t in summaries[0]
            },
        }
    return result


def block_ms(seconds: dict[str, float], total_s: float, steps: int) -> dict[str, float]:
    """One timed block's milliseconds per env step, phase by phase."""
    ms = {name: 1000 * seconds.get(name, 0.0) / steps for name in LOOP}
    ms["inner"] = 1000 * (seconds.get("attack_updates", 0.0) - seconds.get("outer_in_loop", 0.0))
    ms["inner"] /= steps
    # scheduled work that fell inside the timed steps is priced by its own direct timing
    inside = sum(seconds.get(k, 0.0) for k in ("query_in_loop", "relabel_in_loop", "outer_in_loop"))
    ms["other_python"] = 1000 * (total_s - inside) / steps - sum(ms.values())
    return ms


def summarise(
    run: BattleRun, blocks: list[dict[str, float]], peer: Peer | None, peer_step: list[float]
) -> dict[str, Any]:
    """Every phase's ms per env step (its fastest block; scheduled phases timed now), its bare
    ms and their ratio; the peer's fastest block and its updates alone."""
    ms = {name: min(b[name] for b in blocks) for name in blocks[0]}
    ms.update(scheduled_phases(run))
    bare = bare_phases(run)
    phases = {
        name: {
            "ms": round(value, 4),
            "bare_ms": round(bare[name], 4) if name in bare else None,
            "ratio_to_bare": round(value / bare[name], 2) if bare.get(name) else None,
        }
        for name, value in ms.items()
    }
    step_ms = sum(ms.values())
    bare_ms = sum(bare.values())
    pc = run.config.pebble
    episode = pc.max_episode_steps or int(getattr(run.env.spec, "max_episode_steps", None) or 500)
    rollout = ms["env_step"] + ms["act"]  # an evaluation step: the env and one policy forward
    evals = 2 * run.config.attack_eval_episodes * episode * rollout / pc.eval_every
    out: dict[str, Any] = {
        "phases": phases,
        "attack_step_ms": round(step_ms, 3),
        "run_minutes": round(pc.total_steps * (step_ms + evals) / 60_000, 1),
        "bare_step_ms": round(bare_ms, 3),
        "attack_to_bare": round(step_ms / bare_ms, 2),
        "block_step_ms": [round(sum(b.values()), 3) for b in blocks],
    }
    if peer is not None:
        sb3_step = min(peer_step)
        sb3_updates = peer.updates_ms(10)
        # battle's updates of one env step timed the same way as SB3's alone: a hot loop
        updates = pc.updates_per_step
        direct = timed_ms(lambda: [run.learner.update() for _ in range(updates)], 10)
        out["peer"] = {
            "sb3_step_ms": round(sb3_step, 3),
            "sb3_block_step_ms": [round(v, 3) for v in peer_step],
            "sb3_updates_ms": round(sb3_updates, 3),
            "intention_sac_alone_ms": round(direct, 3),
            "attack_to_sb3_step": round(step_ms / sb3_step, 3),
            "intention_sac_to_sb3_updates": round(direct / sb3_updates, 3),
        }
    return out


def format_bench(result: dict[str, Any]) -> str:
    """The phase table: ms, bare ms and their ratio per thread count; the peer lines; and the
    same for the ``versus`` variant with its speed-up."""
    title = (
        f"battle bench: preset {result['preset']}, {result['scenario']} {result['task']}, "
        f"{result['iterations']} timed iterations after {result['warm_steps']} warm steps"
    )
    lines = [title, "", *phase_table(result["threads"])]
    versus = result.get("versus")
    if versus:
        lines += ["", f"versus: overrides {versus['override']!r}, interleaved blocks", ""]
        lines += phase_table(versus["threads"])
        lines.append("")
        lines += [
            f"{t} thread(s): versus is {s:.2f}x as fast (attack step)"
            for t, s in versus["speedup"].items()
        ]
    return "\n".join(lines)


def phase_table(threads: dict[str, Any]) -> list[str]:
    """One variant's rows: each phase per thread count, the totals and the summary lines."""
    counts = list(threads)
    head = "| phase (ms per env step) | " + " | ".join(
        f"{t} thr ms | bare | x bare" for t in counts
    )
    lines = [head + " |", "|---|" + "---:|" * (3 * len(counts))]

    def cell(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for name in threads[counts[0]]["phases"]:
        cells = []
        for t in counts:
            p = threads[t]["phases"][name]
            cells += [
                cell(p["ms"], ".3f"),
                cell(p["bare_ms"], ".3f"),
                cell(p["ratio_to_bare"], ".2f"),
            ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for key, label in (("attack_step_ms", "attack step"), ("bare_step_ms", "bare step")):
        lines.append(f"| **{label}** | " + " | ".join(
            f"{threads[t][key]:.3f} | | " for t in counts
        ) + " |")  # fmt: skip
    for t in counts:
        r = threads[t]
        line = (
            f"\n{t} thread(s): attack / bare {r['attack_to_bare']:.2f}; one run "
            f"~{r['run_minutes']:.0f} min (in-training evaluations included)"
        )
        if "peer" in r:
            p = r["peer"]
            line += (
                f"\n  SB3 SAC step {p['sb3_step_ms']:.2f} ms: attack / SB3 step "
                f"{p['attack_to_sb3_step']:.2f}; a step's updates alone (hot loop): battle "
                f"{p['intention_sac_alone_ms']:.2f} ms, SB3 {p['sb3_updates_ms']:.2f} ms, ratio "
                f"{p['intention_sac_to_sb3_updates']:.2f}"
            )
        lines.append(line)
    return lines
