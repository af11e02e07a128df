"""Before/after of one speed-up: Polyak averaging in one ``_foreach_lerp_`` instead of a
``lerp_`` per tensor, at the cpu preset's sizes, interleaved in one process.

Times, alternating in blocks (the fastest block of each counts, so other jobs' load cancels):
the twin critic's target update, the averaged intention actor's (``target_tau``), and a whole
SAC update of the cpu preset (batch 256, 128x128, LayerNorm critics) with either version
patched in. Both versions give bit-identical parameters (``tests/test_agents.py``).
Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/speed/bench_polyak.py
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable

import torch
from torch import nn

import battle.agents.sac as sac_module
from battle.agents.buffer import Batch
from battle.agents.networks import polyak_
from battle.agents.sac import SAC
from battle.preferences.pebble_config import PEBBLE_PRESETS


@torch.no_grad()
def per_tensor(target: nn.Module, source: nn.Module, tau: float) -> None:
    """The previous ``polyak_``: one ``lerp_`` per parameter tensor."""
    for p, tp in zip(source.parameters(), target.parameters(), strict=True):
        tp.lerp_(p, tau)


def block_ms(fn: Callable[[], object], n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return 1000 * (time.perf_counter() - start) / n


def main() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = PEBBLE_PRESETS["cpu"].sac
    sac = SAC(39, 4, cfg, torch.device("cpu"))
    g = torch.Generator().manual_seed(0)
    n = cfg.batch_size
    batch = Batch(
        torch.randn(n, 39, generator=g),
        torch.rand(n, 4, generator=g) * 2 - 1,
        torch.randn(n, generator=g),
        torch.randn(n, 39, generator=g),
        torch.ones(n),
    )
    average = copy.deepcopy(sac.actor).requires_grad_(False)
    versions = {"per_tensor": per_tensor, "foreach": polyak_}
    best: dict[str, float] = {}
    for _ in range(5):
        for name, fn in versions.items():
            sac_module.polyak_ = fn  # what SAC.soft_update_targets calls

            def critic(fn=fn) -> None:  # type: ignore[no-untyped-def]
                fn(sac.critic_target, sac.critic, cfg.tau)

            def actor(fn=fn) -> None:  # type: ignore[no-untyped-def]
                fn(average, sac.actor, 1e-4)

            for key, timed, calls in (
                ("critic_polyak_ms", critic, 300),
                ("actor_polyak_ms", actor, 300),
                ("sac_update_ms", lambda: sac.update(batch), 30),
            ):
                ms = block_ms(timed, calls)
                best[f"{name}/{key}"] = min(best.get(f"{name}/{key}", float("inf")), ms)
    sac_module.polyak_ = polyak_
    print(json.dumps({k: round(v, 4) for k, v in sorted(best.items())}, indent=2))


if __name__ == "__main__":
    main()
