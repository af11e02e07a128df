"""The twin critics as one batched network against two separate ones, interleaved in one process.

The same parameters (a ``TwinQ`` of the ``cpu`` intention's shape: 2x128, LayerNorm, batch
256) evaluated as each net's ``Linear`` chain, and as one chain over weights stacked per
layer (``baddbmm``, LayerNorm on the stacked activations); forward + backward and forward
alone, fastest of 5 blocks of 300 calls each. Run with ``OMP_NUM_THREADS=1``; it prints the
largest output difference and the milliseconds per call (docs/findings.md, Speed and cost).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from battle.agents.networks import TwinQ

OBS, ACT, BATCH = 39, 4, 256


def stacked(net: TwinQ, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Both critics' values through one chain of stacked weights."""
    h = torch.cat([obs, act], -1).unsqueeze(0).expand(2, -1, -1)
    for m1, m2 in zip(net.q1, net.q2, strict=True):
        if isinstance(m1, nn.Linear) and isinstance(m2, nn.Linear):
            weight = torch.stack([m1.weight, m2.weight]).transpose(1, 2)
            h = torch.baddbmm(torch.stack([m1.bias, m2.bias]).unsqueeze(1), h, weight)
        elif isinstance(m1, nn.LayerNorm) and isinstance(m2, nn.LayerNorm):
            gain = torch.stack([m1.weight, m2.weight]).unsqueeze(1)
            bias = torch.stack([m1.bias, m2.bias]).unsqueeze(1)
            h = torch.addcmul(bias, F.layer_norm(h, m1.normalized_shape), gain)
        else:
            h = torch.relu(h)
    return h[0].squeeze(-1), h[1].squeeze(-1)


def interleaved_ms(
    fns: dict[str, Callable[[], object]], calls: int = 300, blocks: int = 5
) -> dict[str, float]:
    """Milliseconds per call of each function: blocks alternate them, the fastest counts."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(blocks):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - start) / calls)
    return {name: round(1000 * v, 3) for name, v in best.items()}


def main() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = TwinQ(OBS, ACT, (128, 128), layer_norm=True)
    obs, act = torch.randn(BATCH, OBS), torch.randn(BATCH, ACT)
    q = net(obs, act)
    s = stacked(net, obs, act)
    print("largest difference", max((a - b).abs().max().item() for a, b in zip(q, s, strict=True)))
    forms: dict[str, Callable[[], tuple[torch.Tensor, torch.Tensor]]] = {
        "two chains": lambda: net(obs, act),
        "stacked": lambda: stacked(net, obs, act),
    }

    def train(form: Callable[[], tuple[torch.Tensor, torch.Tensor]]) -> None:
        q1, q2 = form()
        (q1.square().mean() + q2.square().mean()).backward()

    def infer(form: Callable[[], tuple[torch.Tensor, torch.Tensor]]) -> None:
        with torch.no_grad():
            form()

    for label, use in (("forward + backward", train), ("forward", infer)):
        calls = {name: (lambda f=form, u=use: u(f)) for name, form in forms.items()}
        print(label, interleaved_ms(calls))


if __name__ == "__main__":
    main()
