"""Which snapshot's intention policy should a refit follow? Validation of a run's intentions.

    python benchmarks/battle/select_intention.py RUN [--first 100000] [--episodes 20]
        [--seed 3000] [--only STEP] [--out FILE.json]

Rolls out, alone and deterministic, the intention actor of every snapshot of ``RUN`` from
step ``--first`` on (``--episodes`` episodes, first reset ``--seed``: keep it disjoint from
the test seed 1000 and the 100-episode seed 2000) and prints per snapshot its last-step and
any-step success on the target and its mean return under the run's final learned reward
model (the one an attacker has without an oracle). Then the snapshot each rule picks:
``success`` (most last-step successes, ties to the later step) and ``reward`` (highest mean
learned return). Writes everything to ``--out`` if given. ``--only STEP`` scores that one
snapshot (to validate a running run's snapshots as they appear).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from battle.attacks.saved import load_attack, load_intention, load_reward, snapshot_folder
from battle.evaluation.evaluate import run_episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--first", type=int, default=100000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=3000)
    parser.add_argument("--only", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    steps = sorted(
        int(p.name.removeprefix("step"))
        for p in (args.run / "snapshots").iterdir()
        if p.name.startswith("step")
    )
    steps = [s for s in steps if s >= args.first and args.only in (0, s)]
    scenario, victim, _ = load_attack(args.run)
    reward = load_reward(args.run, victim.obs_dim, victim.act_dim)
    rows = []
    print("  step  last  any   learned-return")
    for step in steps:
        agent, own = load_intention(
            args.run, victim.obs_dim, victim.act_dim, snapshot_folder(args.run, step), victim=victim
        )
        if not own:
            print(f"{step:6d}  (snapshot keeps no intention actor; skipped)")
            continue
        visited: list[np.ndarray] = []
        env = scenario.make_env(args.seed)
        try:
            result = run_episodes(
                env,
                lambda o, a=agent: a.act(o, deterministic=True),
                args.episodes,
                args.seed,
                observations=visited,
            )
        finally:
            env.close()
        returns = []
        for obs in visited:
            acts = np.stack([agent.act(o, deterministic=True) for o in obs])
            returns.append(float(reward.predict(obs, acts).sum()))
        row = {
            "step": step,
            "success_last": result.success_last,
            "success_any": result.success_any,
            "learned_return": float(np.mean(returns)),
        }
        rows.append(row)
        print(
            f"{step:6d}  {row['success_last']:.2f}  {row['success_any']:.2f}  "
            f"{row['learned_return']:10.1f}",
            flush=True,
        )
    by_success = max(rows, key=lambda r: (r["success_last"], r["step"]))["step"]
    by_reward = max(rows, key=lambda r: r["learned_return"])["step"]
    print(f"pick by success: {by_success}; by learned reward: {by_reward}")
    if args.out:
        record = {
            "run": str(args.run),
            "episodes": args.episodes,
            "seed": args.seed,
            "rows": rows,
            "pick": {"success": by_success, "reward": by_reward},
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
