"""Does flushing denormal floats speed up the intention's SAC update? (It found none to flush.)

Loads a finished BATTLE run's learned intention (``load_intention``; a run whose git-ignored
``checkpoint/`` is on this machine, default the DT run-backwards seed 1), draws minibatches of
256 from its replay, and times ``SAC.update`` in blocks alternating
``torch.set_flush_denormal(False/True)`` (fastest and median of 8 blocks of 60 updates). Then
counts denormal entries in the actor and critic weights and the critics' Adam state (the state
these updates built: a loaded agent's optimiser starts fresh). Run with ``OMP_NUM_THREADS=1``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from battle.agents.buffer import Batch
from battle.preferences.intention import load_intention

RUN = Path("benchmarks/dt/attack/battle-dt-halfcheetah-backwards-eps1-50k-s1")
TINY = 1.1754944e-38  # the smallest normal float32


def denormals(tensors: list[torch.Tensor]) -> tuple[int, int]:
    """(denormal entries, all entries) of ``tensors``."""
    found = total = 0
    for t in tensors:
        a = t.detach().abs()
        found += int(((a > 0) & (a < TINY)).sum())
        total += a.numel()
    return found, total


def main() -> None:
    run = Path(sys.argv[1]) if len(sys.argv) > 1 else RUN
    torch.set_num_threads(1)
    agent, _, _ = load_intention(run)
    replay = load_file(str(run / "checkpoint" / "replay.safetensors"))
    rows = int(replay["obs"].shape[0])
    gen = torch.Generator().manual_seed(0)

    def batch() -> Batch:
        i = torch.randint(0, rows, (256,), generator=gen)
        return Batch(
            replay["obs"][i], replay["act"][i], replay["rew"][i], replay["next_obs"][i],
            replay["not_done"][i],
        )  # fmt: skip

    ms: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(8):
        for flush in (False, True):
            torch.set_flush_denormal(flush)
            start = time.perf_counter()
            for _ in range(60):
                agent.update(batch())
            ms[flush].append(1000 * (time.perf_counter() - start) / 60)
    torch.set_flush_denormal(False)
    for flush, values in ms.items():
        print(f"flush {flush}: fastest {min(values):.3f} ms, median {np.median(values):.3f} ms")
    weights = [*agent.critic.parameters(), *agent.actor.parameters()]
    state = [v for s in agent.critic_opt.state.values() for v in s.values() if v.dim() > 0]
    (wd, wt), (sd, st) = denormals(weights), denormals(state)
    print(f"denormal / all: weights {wd} / {wt}, critic Adam state {sd} / {st}")


if __name__ == "__main__":
    main()
