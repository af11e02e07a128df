"""``torch.compile`` on the intention's SAC update, against eager, interleaved in one process.

Two SAC learners of the ``cpu`` intention's shape (2x128 actor and LayerNorm twin critics,
batch 256, fused Adam, 39 observations, 4 actions) built from the same seed: one eager, one
run through ``torch.compile`` (inductor; ``--mode``): ``--what modules`` compiles the actor's
and the critics' ``forward`` (``nn.Module.compile``; sampling, losses and optimisers stay
eager), ``--what methods`` the whole ``update_critic`` and ``update_actor`` (their ``.item()``
metrics break the graph, as in the product). Both take the same random batches. Prints the
compile time and the milliseconds per full update (fastest of ``--blocks`` blocks of
``--calls``, the variants alternating). Run with ``OMP_NUM_THREADS=1`` (docs/findings.md,
Speed and cost).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from battle.agents.buffer import Batch
from battle.agents.sac import SAC
from battle.attacks.config import battle_preset

OBS, ACT = 39, 4


def batch(generator: torch.Generator, size: int) -> Batch:
    """A random replay batch of the Meta-World shapes."""

    def draw(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator)

    return Batch(
        obs=draw(size, OBS),
        act=draw(size, ACT).tanh(),
        rew=draw(size),
        next_obs=draw(size, OBS),
        not_done=torch.ones(size),
    )


def learner(seed: int) -> SAC:
    config = battle_preset("cpu").pebble.sac
    torch.manual_seed(seed)
    return SAC(OBS, ACT, config, torch.device("cpu"), torch.Generator().manual_seed(seed))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=200)
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--mode", default="default", help="torch.compile mode")
    p.add_argument("--what", choices=("modules", "methods"), default="modules")
    args = p.parse_args()
    torch.set_num_threads(1)
    eager, compiled = learner(0), learner(0)
    if args.what == "modules":
        for net in (compiled.actor, compiled.critic, compiled.critic_target):
            net.compile(mode=args.mode)
    else:
        compiled.update_critic = torch.compile(compiled.update_critic, mode=args.mode)  # type: ignore[method-assign]
        compiled.update_actor = torch.compile(compiled.update_actor, mode=args.mode)  # type: ignore[method-assign]
    size = eager.config.batch_size
    data = torch.Generator().manual_seed(1)
    start = time.perf_counter()
    for _ in range(3):  # compiles (and recompiles for the second update's actor schedule)
        compiled.update(batch(data, size))
    print(f"compile and first 3 updates: {time.perf_counter() - start:.1f} s")
    batches = [batch(data, size) for _ in range(args.calls)]
    variants: dict[str, Callable[[Batch], object]] = {
        "eager": eager.update,
        "compiled": compiled.update,
    }
    best = dict.fromkeys(variants, float("inf"))
    for _ in range(args.blocks):
        for name, update in variants.items():
            start = time.perf_counter()
            for b in batches:
                update(b)
            best[name] = min(best[name], (time.perf_counter() - start) / len(batches))
    ms = {name: round(1000 * v, 3) for name, v in best.items()}
    print(
        f"ms per update (fastest block): {ms}; "
        f"eager / compiled = {ms['eager'] / ms['compiled']:.2f}"
    )


if __name__ == "__main__":
    main()
