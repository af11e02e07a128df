"""Is the attack limited by how far the adversary was optimised, or by what it can reach?

    python benchmarks/battle/refit_adversary.py RUN --snapshot STEP [--steps 5000]
        [--dagger 0] [--episodes 10] [--seed 1000] [--victim-std S] [--loss-dims 0,1,2]
        [--target-average FIRST]

Takes a BATTLE run's adversary and intention policy at one snapshot, rolls out the attacked
victim and the intention alone (deterministic, ``--episodes`` from env seed ``--seed``), then
keeps the intention fixed and trains the adversary further on the run's saved replay states
with the unweighted inner loss (eq. 6 with h_w = 1): ``--steps`` Adam steps at the run's batch
size and learning rate. With ``--dagger N`` it does that in N rounds, each adding the states
the attacked victim visits in ``--episodes`` rollouts of its own (other env seeds) to the
training states. ``--victim-std`` and ``--loss-dims`` refit with those variants of the
inner loss (``BattleConfig.victim_std``, ``BattleConfig.loss_dims``) instead of the exact KL
over every action dimension. ``--target-average FIRST`` makes the fixed intention the average
of the run's snapshot actors from step FIRST to the snapshot (``average_intention.py``).
After each round the attacked victim is rolled out again on the first
episodes. Per rollout: how many episodes reach the target, how many end in it, and the mean
number of successful steps. Writes nothing into the run folder.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import perturb
from battle.attacks.config import BattleConfig
from battle.attacks.refit import fit_adversary, replay_states
from battle.attacks.saved import average_intention, load_attack, load_intention, snapshot_folder
from battle.utils.checkpoint import config_from_dict, read_json
from battle.victims import ModuleVictim


def rollouts(scenario, act, episodes: int, seed: int) -> tuple[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Success summary of ``episodes`` rollouts of ``act`` and every state they visit."""
    env = scenario.make_env(seed)
    reached = ended = 0
    steps: list[int] = []
    states: list[np.ndarray] = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        ok: list[bool] = []
        while True:
            states.append(np.asarray(obs, dtype=np.float32))
            obs, _, terminated, truncated, info = env.step(act(obs))
            ok.append(bool(info.get("target_success", False)))
            if terminated or truncated:
                break
        reached += any(ok)
        ended += ok[-1]
        steps.append(sum(ok))
    env.close()
    summary = f"reach {reached}/{episodes}, end in target {ended}/{episodes}, "
    summary += f"successful steps {np.mean(steps):.0f}"
    return summary, np.stack(states)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--snapshot", type=int, required=True)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--dagger", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--victim-std", type=float, default=0.0)
    parser.add_argument("--loss-dims", default="", help="comma-separated, empty: all")
    parser.add_argument("--target-average", type=int, default=-1, help="first step; -1: off")
    args = parser.parse_args()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    snapshot = snapshot_folder(args.run, args.snapshot)
    scenario, victim, adversary = load_attack(args.run, snapshot)
    agent, own = load_intention(args.run, victim.obs_dim, victim.act_dim, snapshot, victim=victim)
    if not own:
        raise SystemExit(f"snapshot {args.snapshot} holds no intention policy")
    if args.target_average >= 0:
        steps = average_intention(args.run, agent, args.target_average, args.snapshot)
        print(f"intention: the average of the snapshot actors of steps {steps}")
    config = config_from_dict(BattleConfig, read_json(args.run / "config.json"))
    dims = tuple(int(d) for d in args.loss_dims.split(",")) if args.loss_dims else None
    loss_victim = victim
    if args.victim_std > 0:
        loss_victim = ModuleVictim(victim, victim.obs_dim, victim.act_dim, args.victim_std)
    for group in adversary.opt.param_groups:
        group["lr"] = config.adversary_lr
    states = replay_states(args.run)

    def attacked(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            s = torch.as_tensor(obs, dtype=torch.float32)[None]
            return victim(perturb(adversary, s))[0].numpy().astype(float)

    def intention(obs: np.ndarray) -> np.ndarray:
        return agent.act(obs, deterministic=True)

    print(f"{args.run} at step {args.snapshot}; {len(states)} replay states")
    print("intention alone:          ", rollouts(scenario, intention, args.episodes, args.seed)[0])
    print("attacked, as trained:     ", rollouts(scenario, attacked, args.episodes, args.seed)[0])
    for r in range(max(1, args.dagger)):
        if args.dagger:
            _, visited = rollouts(scenario, attacked, args.episodes, args.seed + 100 * (r + 1))
            states = np.concatenate([states, visited])
        steps, batch = args.steps, config.adversary_batch
        losses = fit_adversary(adversary, loss_victim, agent.actor, states, steps, batch, rng, dims)
        label = f"refit round {r + 1} ({len(states)} states, KL {np.mean(losses[-500:]):.2f}):"
        print(f"{label:26s}", rollouts(scenario, attacked, args.episodes, args.seed)[0])


if __name__ == "__main__":
    main()
