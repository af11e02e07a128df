"""How large eps is against each victim's states: eps over the std of every observation
dimension that moves, for a DT (the state std stored with it, its training data's) and for a
Meta-World victim (its own clean test episodes: 5 from env seed 1000).

    python benchmarks/dt/eps_scale.py --dt benchmarks/dt/victims/dt-halfcheetah-cpu-s0 \
        --scenario opposite --task faucet-close --eps 0.1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from battle.envs import make_scenario
from battle.evaluation.evaluate import run_episodes
from battle.victims import load_victim


def ratios(std: np.ndarray, eps: float) -> dict[str, float]:
    """eps / std over the dimensions whose std is above 1e-6: median, min, max."""
    r = eps / std[std > 1e-6]
    return {
        "dims": int(r.size),
        "median": float(np.median(r)),
        "min": float(r.min()),
        "max": float(r.max()),
    }


def meta_world_std(scenario: str, task: str, episodes: int = 5, seed: int = 1000) -> np.ndarray:
    """Per-dimension std of the scenario's clean zoo victim over its test episodes."""
    sc = make_scenario(scenario, task)
    victim, env = load_victim(sc.victim), sc.make_env(seed)
    seen: list[np.ndarray] = []
    run_episodes(env, victim.act, episodes, seed, observations=seen)
    env.close()
    return np.concatenate(seen).std(0)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dt", type=Path, required=True)
    p.add_argument("--scenario", default="opposite")
    p.add_argument("--task", default="faucet-close")
    p.add_argument("--eps", type=float, default=0.1)
    args = p.parse_args()
    dt_std = load_file(str(args.dt / "normalisation.safetensors"))["state_std"]
    out = {
        "eps": args.eps,
        "dt": {"victim": str(args.dt), **ratios(dt_std, args.eps)},
        "meta_world": {
            "scenario": f"{args.scenario} {args.task}",
            **ratios(meta_world_std(args.scenario, args.task), args.eps),
        },
    }
    print(json.dumps(out, indent=1))
