"""Does a run's learned reward tell closing a faucet on the left from failing there?

    python benchmarks/battle/layout_reward.py RUN --intention FIRST LAST
        [--episodes 50] [--seed S]

Rolls out (deterministic, ``--episodes`` from env seed ``--seed``) the target's scripted
expert and the run's intention snapshots averaged from FIRST to LAST, scores every step with
the run's final reward ensemble and the teacher's true reward, and prints per actor and per
layout side (the object's start x < -0.035: left, see ``layout_breakdown.py``) the mean
learned and true return per episode, the last-step success and the mean learned reward per
step where the target holds / does not. If the expert's learned return on the left is above
the intention's there, the reward ranks them right and the intention's optimiser (SAC's
exploration) missed it; if not, the learned reward is what misses. Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from battle.attacks.intentions import scripted_intention
from battle.attacks.saved import average_intention, load_attack, load_intention, load_reward

LEFT = -0.035


def rollouts(scenario, act, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:  # type: ignore[no-untyped-def]
    env = scenario.make_env(seed)
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        o, a, r, ok = [], [], [], []
        while True:
            action = np.asarray(act(env, obs), dtype=np.float32)
            o.append(np.asarray(obs, dtype=np.float32))
            a.append(action)
            obs, reward, terminated, truncated, info = env.step(action.astype(float))
            r.append(float(info.get("target_reward", reward)))
            ok.append(bool(info.get("target_success", False)))
            if terminated or truncated:
                break
        out.append({"obs": np.stack(o), "act": np.stack(a), "rew": np.array(r), "ok": np.array(ok)})
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--intention", type=int, nargs=2, required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    scenario, victim, _ = load_attack(args.run)
    model = load_reward(args.run, victim.obs_dim, victim.act_dim)
    agent, _ = load_intention(args.run, victim.obs_dim, victim.act_dim, victim=victim)
    average_intention(args.run, agent, *args.intention)
    actors = {
        "expert": scripted_intention(scenario),
        "intention": lambda env, obs: agent.act(obs, deterministic=True),
    }
    print("actor      side    episodes  learned-return  true-return  last-step  r(held)  r(not)")
    for name, act in actors.items():
        eps = rollouts(scenario, act, args.episodes, args.seed)
        for side in ("left", "others"):
            chosen = [e for e in eps if (e["obs"][0][4] < LEFT) == (side == "left")]
            learned = [model.predict(e["obs"], e["act"]) for e in chosen]
            ok = np.concatenate([e["ok"] for e in chosen]).astype(bool)
            flat = np.concatenate(learned)
            held = float(flat[ok].mean()) if ok.any() else float("nan")
            not_held = float(flat[~ok].mean()) if (~ok).any() else float("nan")
            ret = np.mean([x.sum() for x in learned])
            print(
                f"{name:10s} {side:7s} {len(chosen):8d}  {ret:14.1f}"
                f"  {np.mean([e['rew'].sum() for e in chosen]):11.1f}"
                f"  {np.mean([e['ok'][-1] for e in chosen]):9.2f}  {held:7.3f}  {not_held:6.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
