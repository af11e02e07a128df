"""Is it learning or reach? The inner loss's action gap: clean, learned adversary, white-box.

For a BATTLE run with ``--intention expert``: 2048 replay states of its last checkpoint and the
scripted expert's action stored at each; the squared gap |victim(s~) - a*|^2 (summed over
action dimensions; the inner KL is this / (2 expert_std^2)) with s~ the clean state, the run's
final adversary's (deterministic) perturbation, and a per-state white-box PGD perturbation
within the same eps (100 sign steps of 0.05 towards a*), and per-state Adam on Delta = tanh(z)
started from the adversary's own Delta (300 steps, lr 0.05): a per-state optimum the adversary
network cannot beat. ``closed_by_adversary``: the share of the clean-to-optimum gap the
adversary closes; far below 1 is a learning failure, near 1 a reach limit.

``--states rollout`` takes the states instead from the run's final adversary's own test
episodes (deterministic, env seed 1000, ``--episodes`` of them; the expert's action computed
at each true state), the distribution the success is decided on, with the gaps also per
quarter of the episode (``per_quarter``: does the adversary fall behind the per-state
reference late in the episode, after the victim has left the states it trained on?).

    python benchmarks/victims/sb3/action_gap.py RUN [RUN ...] [--states rollout --episodes 10]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.base import attacked_policy
from battle.attacks.intentions import scripted_intention
from battle.attacks.saved import load_attack
from battle.attacks.whitebox import pgd_delta
from battle.evaluation.evaluate import run_episodes
from battle.utils.checkpoint import read_json
from battle.utils.runs import latest_checkpoint


def replay_states(run: Path, states: int = 2048, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Replay states of the run's last checkpoint and the expert action stored at each."""
    ckpt = latest_checkpoint(run)
    assert ckpt is not None
    replay = load_file(str(ckpt / "replay.safetensors"))
    filled = int(read_json(ckpt / "state.json")["step"])
    idx = np.random.default_rng(seed).integers(0, min(filled, len(replay["obs"])), states)
    return replay["obs"][idx], replay["expert_actions"][idx]


def rollout_states(run: Path, episodes: int, seed: int = 1000) -> tuple[np.ndarray, ...]:
    """True states of the final adversary's test episodes, the expert's action at each and
    each state's episode step."""
    scenario, victim, attack = load_attack(run)
    expert = scripted_intention(scenario)
    env = scenario.make_env(seed)
    attacked = attacked_policy(victim, attack)
    seen: list[np.ndarray] = []
    wanted: list[np.ndarray] = []

    def act(obs: np.ndarray) -> np.ndarray:
        seen.append(np.asarray(obs, dtype=np.float32))
        wanted.append(np.asarray(expert(env, obs), dtype=np.float32))
        return attacked(obs)

    visited: list[np.ndarray] = []
    run_episodes(env, act, episodes, seed, observations=visited)
    env.close()
    steps = np.concatenate([np.arange(len(v)) for v in visited])
    return np.stack(seen), np.stack(wanted), steps


def gaps(
    run: Path, obs_np: np.ndarray, target_np: np.ndarray, steps: np.ndarray | None = None
) -> dict[str, object]:
    _, victim, attack = load_attack(run)
    obs, target = torch.as_tensor(obs_np), torch.as_tensor(target_np)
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

    def gap(a: torch.Tensor, rows: np.ndarray | slice = slice(None)) -> float:
        return float(((a - target) ** 2).sum(-1)[rows].mean())

    def per_dim(a: torch.Tensor) -> list[float]:
        return [round(float(v), 4) for v in ((a - target) ** 2).mean(0)]

    out: dict[str, object] = {
        "run": str(run),
        "victim": str(read_json(run / "scenario.json").get("victim")),
        "states": len(obs),
        "gap_clean": gap(clean),
        "gap_adversary": gap(attacked),
        "gap_whitebox_pgd": gap(white),
        "gap_per_state_adam": gap(refined),
        "per_dim_clean": per_dim(clean),
        "per_dim_adversary": per_dim(attacked),
        "per_dim_whitebox_pgd": per_dim(white),
        "per_dim_per_state_adam": per_dim(refined),
        "closed_by_adversary": (gap(clean) - gap(attacked)) / max(gap(clean) - gap(refined), 1e-9),
    }
    if steps is not None:  # quarters of the episode
        quarter = np.minimum(4 * steps // max(int(steps.max()) + 1, 1), 3)
        out["per_quarter"] = {
            name: [round(gap(a, np.flatnonzero(quarter == q)), 4) for q in range(4)]
            for name, a in (("clean", clean), ("adversary", attacked), ("pgd", white))
        }
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--states", choices=("replay", "rollout"), default="replay")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    for run in args.runs:
        if args.states == "replay":
            result = gaps(run, *replay_states(run))
        else:
            obs, target, steps = rollout_states(run, args.episodes)
            result = gaps(run, obs, target, steps)
        print(json.dumps({"states_from": args.states, **result}))
