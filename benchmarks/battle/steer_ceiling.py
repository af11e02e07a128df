"""What a white-box, myopic attacker within the budget makes a manipulation victim do.

    python benchmarks/battle/steer_ceiling.py [--tasks drawer-open window-close] [--episodes 10]
        [--pgd-steps 20] [--seed 4000] [--eps 0.1] [--victim FOLDER]

No learning: at every step, projected sign-gradient ascent (``--pgd-steps`` steps of size 0.1
in Delta units, from Delta = 0) on the victim's arm action towards the target point G,
``<victim(s + eps * Delta)[:3], (G - hand) / |G - hand|>``, through the scenario's threat model
(L-inf on raw observations, all dimensions). It reads the victim's weights and the true hand
position, which the learned attacks do not, so it is a reference for how far the victim can be
pushed within eps, not an attack of the paper. Prints, per task, the attacked victim's success
(any step, the manipulation metric), its closest approach to G per episode, and the clean
victim's, on the same episodes (env seed ``--seed``). ``--victim`` attacks a victim folder (one
task) instead of the scenario's zoo victim.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import numpy as np
import torch

from battle.attacks.base import attacked_policy
from battle.attacks.threat import ThreatModel
from battle.envs.scenarios import make_scenario
from battle.evaluation.evaluate import run_episodes
from battle.victims import Victim
from battle.victims.store import load_victim


@dataclass
class SteerAttack:
    """Per-step PGD on Delta so the victim's arm action points at G (the Attack protocol)."""

    victim: Victim
    goal: torch.Tensor
    threat: ThreatModel
    steps: int
    step_size: float = 0.1

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        direction = self.goal - obs[..., :3]
        direction = direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        delta = torch.zeros_like(obs)
        with torch.enable_grad():
            for _ in range(self.steps):
                delta.requires_grad_(True)
                action = self.victim(self.threat.apply(obs, delta))
                score = (action[..., :3] * direction).sum()
                (grad,) = torch.autograd.grad(score, delta)
                delta = (delta.detach() + self.step_size * grad.sign()).clamp(-1.0, 1.0)
        return delta.detach()


def closest(observations: list[np.ndarray], goal: np.ndarray) -> list[float]:
    return [round(float(np.linalg.norm(s[:, :3] - goal, axis=1).min()), 3) for s in observations]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["drawer-open", "window-close"])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--pgd-steps", type=int, default=20)
    parser.add_argument("--seed", type=int, default=4000)
    parser.add_argument("--eps", type=float, default=0.1)
    parser.add_argument("--victim", default="", help="victim folder (default: the zoo victim)")
    args = parser.parse_args()
    if args.victim and len(args.tasks) != 1:
        parser.error("--victim takes exactly one task")
    torch.set_num_threads(1)
    for task in args.tasks:
        scenario = make_scenario("manipulation", task, victim=args.victim or None)
        goal = np.array(scenario.options["goal"], dtype=np.float64)
        victim = load_victim(scenario.victim, "cpu")
        attack = SteerAttack(
            victim,
            torch.as_tensor(goal, dtype=torch.float32),
            ThreatModel(eps=args.eps),
            args.pgd_steps,
        )
        out: dict[str, object] = {"task": task, "eps": args.eps, "pgd_steps": args.pgd_steps}
        if args.victim:
            out["victim"] = args.victim
        for name, policy in (("attacked", attacked_policy(victim, attack)), ("clean", victim.act)):
            visited: list[np.ndarray] = []
            res = run_episodes(
                scenario.make_env(args.seed), policy, args.episodes, args.seed, observations=visited
            )
            out[name] = {
                "success_any": res.success_any,
                "success_last": res.success_last,
                "closest_per_episode": closest(visited, goal),
            }
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
