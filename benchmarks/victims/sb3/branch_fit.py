"""Can one adversary network hold the scripted expert's plan, or only one per branch of it?

The window-open expert switches its target on a 0.04 x-y threshold (``window_phases.py``):
just outside it the expert's z action is up, just inside it is -1 (descend). For a premise
run on an opposite window-open target, this collects the states of PGD-steered episodes
(``distill_pgd.pgd_states``: training env seed, never the test seed), fits the run's
adversary on them by its inner loss (``distill_pgd.fit``) once on all states and once per
expert branch (three networks), and scores on the test protocol (30 episodes, env seed 1000,
headline count) the one network and the three switched by the expert's branch of the state.
Three networks that succeed where one fails say that one smooth network cannot hold the
plan's discontinuity for this victim.

    python benchmarks/victims/sb3/branch_fit.py RUN [--episodes 20] [--updates 3000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from distill_pgd import fit, pgd_states
from window_phases import BRANCHES, branch

from battle.attacks.saved import load_attack
from battle.evaluation.evaluate import run_episodes


def score(run: Path, nets: list[object]) -> dict[str, float]:
    """Headline of the victim under ``nets[branch(obs)]`` (one net: always that one)."""
    scenario, victim, own = load_attack(run)
    env = scenario.make_env(1000)

    def act(obs: np.ndarray) -> np.ndarray:
        net = nets[branch(np.asarray(obs))[0] if len(nets) > 1 else 0]
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        with torch.no_grad():
            delta = net.net.deterministic(x)  # type: ignore[attr-defined]
            return victim(own.threat.apply(x, delta)).numpy().astype(np.float64)

    res = run_episodes(env, act, 30, 1000)
    env.close()
    return {"headline": res.headline(scenario.headline), "success_any": res.success_any}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0, help="env seed of the PGD episodes")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    start = time.time()
    data = pgd_states(args.run, args.episodes, args.seed)
    labels = np.array([branch(s)[0] for s in data[0]])
    out: dict[str, object] = {"run": str(args.run), "pgd_states": len(labels)}
    out["states_per_branch"] = {n: int((labels == i).sum()) for i, n in enumerate(BRANCHES)}
    one = fit(args.run, data, "loss", args.updates, args.seed)
    out["one_network"] = score(args.run, [one])
    nets = []
    for i in range(len(BRANCHES)):
        mask = labels == i
        part = tuple(a[mask] for a in data) if mask.any() else data
        nets.append(fit(args.run, part, "loss", args.updates, args.seed))
    out["one_per_branch"] = score(args.run, nets)
    out["wall_s"] = round(time.time() - start, 1)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
