"""Milliseconds per SAC update at the demo preset's sizes (128x2 networks, batch 256).

``--preset cpu|paper`` times a named SAC preset instead (``paper``: 3x256, batch 1024, the
victims' pure-SAC recipe).

One critic step, one actor and temperature step and (every second update) the target update,
on a fixed random batch of Meta-World-sized transitions (39-d observations, 4-d actions), one
thread. Prints the fastest of five blocks of 200 updates, and all five. To compare two
versions of the package on the same machine and load, run it with ``PYTHONPATH`` pointing at
each one's ``src`` in turn.
Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/battle/sac_update_ms.py [--preset paper]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from battle.agents.buffer import Batch
from battle.agents.sac import SAC, SAC_PRESETS, SACConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="", choices=["", *SAC_PRESETS])
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    data = torch.Generator().manual_seed(0)
    config = (
        SAC_PRESETS[args.preset] if args.preset else SACConfig(hidden=(128, 128), batch_size=256)
    )
    sac = SAC(39, 4, config, torch.device("cpu"))
    n = config.batch_size
    batch = Batch(
        torch.randn(n, 39, generator=data),
        torch.rand(n, 4, generator=data) * 2 - 1,
        torch.randn(n, generator=data),
        torch.randn(n, 39, generator=data),
        torch.ones(n),
    )
    for _ in range(50):
        sac.update(batch)
    blocks = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(200):
            sac.update(batch)
        blocks.append(round((time.perf_counter() - start) / 200 * 1e3, 2))
    print(
        json.dumps(
            {"preset": args.preset or "demo", "sac_update_ms": min(blocks), "blocks_ms": blocks}
        )
    )


if __name__ == "__main__":
    main()
