"""Diagnostic: BATTLE with the intention's mean action sharpened into a scripted-like target.

    python benchmarks/battle/sharpened_target.py GAIN battle attack ARGS...

Runs `battle attack ARGS...` with the inner loss's target replaced by
``clip(GAIN * tanh(m_theta(s)), -1, 1)`` as a deterministic target of std
``BattleConfig.expert_std`` (the form the scripted expert takes), in place of the intention
policy's own distribution. Asks whether the learned intention's direction suffices as a KL
target once its actions are as large as the scripted reach controller's (which saturate),
i.e. whether the small magnitude of the learned actions is what makes the adversary fail.
Not a product option: a monkeypatch of :meth:`battle.attacks.battle.BattleRun.target`.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from battle.attacks import battle as battle_module
from battle.attacks.bilevel import intention_distribution, sharpened_target
from battle.cli.main import main
from battle.victims.base import ActionDistribution


def sharpened(gain: float):  # type: ignore[no-untyped-def]
    def target(self, obs: torch.Tensor, idx: np.ndarray) -> ActionDistribution:  # type: ignore[no-untyped-def]
        dist = intention_distribution(self.learner.agent.actor, obs)
        return sharpened_target(dist, gain, self.config.expert_std)

    return target


if __name__ == "__main__":
    if len(sys.argv) < 4 or sys.argv[2:4] != ["battle", "attack"]:
        raise SystemExit(__doc__)
    battle_module.BattleRun.target = sharpened(float(sys.argv[1]))  # type: ignore[method-assign]
    raise SystemExit(main(sys.argv[3:]))
