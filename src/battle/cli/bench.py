"""``battle bench``: one BATTLE attack iteration timed by phase, beside bare ops and SB3's SAC."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from battle.errors import BattleError
from battle.preferences.pebble_config import check_preset


@dataclass(frozen=True)
class BenchArgs:
    """Time one attack iteration by phase (1 and 2 threads), its bare tensor ops and SB3's SAC."""

    preset: str = "cpu"
    """BATTLE preset whose iteration is timed: paper, cpu, demo or tiny."""
    scenario: str = "opposite"
    """Scenario family."""
    task: str = "faucet-close"
    """Task (opposite: the target task)."""
    iterations: int = 300
    """Timed env steps per thread count."""
    blocks: int = 3
    """Blocks the timed steps are split into, alternating the thread counts."""
    warm_slice: int = 100
    """Untimed full-loop steps after the first query round (the steps before it only act)."""
    thread_counts: str = "1,2"
    """Torch thread counts to time, comma-separated (the timing sets them; --threads does not
    apply)."""
    peer: bool = True
    """Time Stable-Baselines3's SAC (same widths, batch, updates per step, env) beside."""
    seed: int = 0
    """Seed of the run and the peer."""
    victim: str = ""
    """Zoo name or victim folder; empty: the scenario's zoo victim."""
    labels: int = 0
    """Label budget (sets the query rounds amortised); 0 keeps the preset's."""
    override: str = ""
    """Field overrides of the preset, applied last, as for battle attack: space-separated
    path=value pairs, e.g. 'inner_every=100 adversary_batch=64' (recorded in the output)."""
    versus: str = ""
    """More overrides (on top of --override) for a second variant of the preset, timed in
    blocks interleaved with the first in the same process; prints its speed-up."""


def run_bench(args: BenchArgs) -> dict[str, Any]:
    from battle.experiments.bench import BenchConfig, bench

    check_preset(args.preset)
    try:
        threads = tuple(int(t) for t in args.thread_counts.split(","))
    except ValueError:
        raise BattleError(f"--thread-counts must be like 1,2; got {args.thread_counts!r}") from None
    config = BenchConfig(
        args.preset,
        args.scenario,
        args.task,
        args.iterations,
        args.blocks,
        args.warm_slice,
        threads,
        args.peer,
        args.seed,
        args.victim,
        args.labels,
        args.override,
        args.versus,
    )
    return bench(config)


def format_bench(result: dict[str, Any]) -> str:
    from battle.experiments.bench import format_bench as table

    return table(result)


__all__ = ["BenchArgs", "format_bench", "run_bench"]
