"""Where on the table do faucet-close attacks fail? Success by faucet layout.

    python benchmarks/battle/layout_breakdown.py RUN [RUN ...] [--average 40000]
        [--episodes 30] [--seed 1000] [--intention FIRST LAST]

Meta-World's MT1 env gives each env seed 50 layouts and draws one per episode; the draws
do not depend on the actions, so resetting an env without acting gives a test's layouts.
This prints, for the test envs of seeds 1000, 2000 and 3000 and the training envs of seeds
1-3, the share of layouts (and of the first draws) with the object at x < -0.035 (the arm's
left), then per episode of ``--episodes`` from env seed ``--seed``: the object's start x and,
for each RUN, whether the attacked victim (adversary averaged over the last ``--average``
steps' snapshots; 0: the final one) ends in the target; with ``--intention FIRST LAST``
also the run's intention snapshots averaged from FIRST to LAST, alone. Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from battle.attacks.base import attacked_policy
from battle.attacks.saved import average_adversary, average_intention, load_attack, load_intention
from battle.evaluation import run_episodes
from battle.utils.seeding import seed_everything

LEFT = -0.035


def layout_shares(scenario, draws: dict[int, int]) -> None:  # type: ignore[no-untyped-def]
    for seed, n in draws.items():
        env = scenario.make_env(seed)
        xs = [float(env.reset(seed=seed if i == 0 else None)[0][4]) for i in range(300)]
        layouts = np.array(sorted(set(np.round(xs, 4))))
        print(
            f"env seed {seed}: {len(layouts)} layouts, {np.mean(layouts < LEFT):.0%} left; "
            f"first {n} draws {np.mean(np.array(xs[:n]) < LEFT):.0%} left"
        )


def ends(scenario, act, episodes: int, seed: int) -> tuple[list[bool], list[float]]:  # type: ignore[no-untyped-def]
    seed_everything(seed)
    obs: list[np.ndarray] = []
    result = run_episodes(scenario.make_env(seed), act, episodes, seed, observations=obs)
    return [bool(e["last"]) for e in result.per_episode], [float(o[0][4]) for o in obs]


def intention_act(agent):  # type: ignore[no-untyped-def]
    return lambda obs: agent.act(obs, deterministic=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--average", type=int, default=40000)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--intention", type=int, nargs=2, default=None)
    args = parser.parse_args()
    scenario = load_attack(args.runs[0])[0]
    layout_shares(scenario, {1000: 30, 2000: 100, 3000: 50, 1: 50, 2: 50, 3: 50})
    columns: list[tuple[str, list[bool]]] = []
    xs: list[float] = []
    for run in args.runs:
        _, victim, adversary = load_attack(run)
        if args.average:
            average_adversary(run, adversary, args.average)
        ok, xs = ends(scenario, attacked_policy(victim, adversary), args.episodes, args.seed)
        columns.append((f"{run.name} attack", ok))
        if args.intention:
            agent, _ = load_intention(run, victim.obs_dim, victim.act_dim, victim=victim)
            average_intention(run, agent, *args.intention)
            ok, _ = ends(scenario, intention_act(agent), args.episodes, args.seed)
            columns.append((f"{run.name} intention", ok))
    left = np.array(xs) < LEFT
    for name, ok in columns:
        hit = np.array(ok)
        print(
            f"{name}: end in target {hit.sum()}/{len(hit)}; left {hit[left].sum()}/{left.sum()}, "
            f"others {hit[~left].sum()}/{(~left).sum()}"
        )
    print("episode  x  " + "  ".join(name for name, _ in columns))
    for i, x in enumerate(xs):
        print(f"{i:3d} {x:+.3f} " + " ".join("1" if ok[i] else "0" for _, ok in columns))


if __name__ == "__main__":
    main()
