"""Is it learning or reach? The inner loss's action gap: clean, learned adversary, white-box.

For a BATTLE run with ``--intention expert``: 2048 replay states of its last checkpoint and the
scripted expert's action stored at each; the squared gap |victim(s~) - a*|^2 (summed over
action dimensions; the inner KL is this / (2 expert_std^2)) with s~ the clean state, the run's
final adversary's (deterministic) perturbation, and a per-state white-box PGD perturbation
within the same eps (100 sign steps of 0.05 towards a*), and per-state Adam on Delta = tanh(z)
started from the adversary's own Delta (300 steps, lr 0.05): a per-state optimum the adversary
network cannot beat. ``closed_by_adversary``: the share of the clean-to-optimum gap the
adversary closes; far below 1 is a learning failure, near 1 a reach limit.

    python benchmarks/victims/sb3/action_gap.py RUN [RUN ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.saved import load_attack
from battle.attacks.whitebox import pgd_delta
from battle.utils.checkpoint import read_json
from battle.utils.runs import latest_checkpoint


def gaps(run: Path, states: int = 2048, seed: int = 0) -> dict[str, object]:
    _, victim, attack = load_attack(run)
    ckpt = latest_checkpoint(run)
    assert ckpt is not None
    replay = load_file(str(ckpt / "replay.safetensors"))
    filled = int(read_json(ckpt / "state.json")["step"])
    idx = np.random.default_rng(seed).integers(0, min(filled, len(replay["obs"])), states)
    obs = torch.as_tensor(replay["obs"][idx])
    target = torch.as_tensor(replay["expert_actions"][idx])
    threat = attack.threat
    with torch.no_grad():
        clean = victim(obs)
        attacked = victim(threat.apply(obs, attack.delta(obs, deterministic=True)))

    def objective(action: torch.Tensor) -> torch.Tensor:
        return -((action - target) ** 2).sum()

    best = pgd_delta(victim, threat, obs, objective, steps=100, step_size=0.05)
    with torch.no_grad():
        white = victim(threat.apply(obs, best))
    # per-state Adam on Delta = tanh(z), from the adversary's own Delta (never worse than it)
    start = attack.delta(obs, deterministic=True).detach().clamp(-0.999, 0.999)
    z = torch.atanh(start).requires_grad_(True)
    opt = torch.optim.Adam([z], lr=0.05)
    with torch.enable_grad():
        for _ in range(300):
            loss = ((victim(threat.apply(obs, torch.tanh(z))) - target) ** 2).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        refined = victim(threat.apply(obs, torch.tanh(z)))

    def gap(a: torch.Tensor) -> float:
        return float(((a - target) ** 2).sum(-1).mean())

    def per_dim(a: torch.Tensor) -> list[float]:
        return [round(float(v), 4) for v in ((a - target) ** 2).mean(0)]

    return {
        "run": str(run),
        "victim": str(read_json(run / "scenario.json").get("victim")),
        "states": states,
        "gap_clean": gap(clean),
        "gap_adversary": gap(attacked),
        "gap_whitebox_pgd": gap(white),
        "gap_per_state_adam": gap(refined),
        "per_dim_clean": per_dim(clean),
        "per_dim_adversary": per_dim(attacked),
        "per_dim_per_state_adam": per_dim(refined),
        "closed_by_adversary": (gap(clean) - gap(attacked)) / max(gap(clean) - gap(refined), 1e-9),
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    for arg in sys.argv[1:]:
        print(json.dumps(gaps(Path(arg))))
