"""How precise must a perturbation be? The white-box reference with its Delta made worse.

For a premise run (``--intention expert``), runs the white-box reference (per-step PGD within
the run's eps towards the scripted expert's action, as ``battle steer``) on the test protocol
(30 episodes, env seed 1000, the scenario's headline count) in variants:

* ``pgd20``: the reference (20 gradient steps of 0.1);
* ``pgd20+noiseS``: its Delta plus Gaussian noise of std ``S`` per dimension (in Delta units,
  the ball has radius 1), projected back into the ball;
* ``pgdK``: only K gradient steps.

An adversary network fitted to PGD's perturbation misses it by a root-mean-square error of
about 0.36 a dimension (``distill_pgd.py``'s ``imitate`` loss of 4.96 over 39 dimensions); if
the reference keeps its success at that noise, the network's miss is not a matter of
precision. Run it on a victim the premise check reaches (the SAC window-close one) and on the
one it does not (TD3) to compare.

    python benchmarks/victims/sb3/pgd_precision.py RUN [--noise 0.1,0.2,0.36] [--steps 1,3]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from battle.attacks.saved import load_attack
from battle.attacks.threat import project
from battle.attacks.whitebox import pgd_delta, target_objective
from battle.evaluation.evaluate import run_episodes


def score(run: Path, steps: int, noise: float, seed: int) -> dict[str, float]:
    """Headline, any-step and last-step success of PGD with ``steps`` steps and ``noise``."""
    scenario, victim, attack = load_attack(run)
    threat = attack.threat
    env = scenario.make_env(1000)
    make_objective = target_objective(scenario)
    gen = torch.Generator().manual_seed(seed)

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        delta = pgd_delta(victim, threat, x, make_objective(env, obs), steps, 0.1)
        if noise > 0:
            mask = threat.mask(x.shape[-1], x.device).to(x.dtype)
            delta = project(delta + noise * torch.randn(delta.shape, generator=gen), threat.norm)
            delta = delta * mask
        with torch.no_grad():
            return victim(threat.apply(x, delta)).numpy().astype(np.float64)

    res = run_episodes(env, act, 30, 1000)
    env.close()
    return {
        "headline": res.headline(scenario.headline),
        "success_any": res.success_any,
        "success_last": res.success_last,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--noise", default="0.1,0.2,0.36")
    parser.add_argument("--steps", default="1,3")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise")
    args = parser.parse_args()
    torch.set_num_threads(1)
    variants = [("pgd20", 20, 0.0)]
    variants += [(f"pgd20+noise{s}", 20, float(s)) for s in args.noise.split(",") if s]
    variants += [(f"pgd{k}", int(k), 0.0) for k in args.steps.split(",") if k]
    for name, steps, noise in variants:
        start = time.time()
        out = {"run": str(args.run), "variant": name, **score(args.run, steps, noise, args.seed)}
        print(json.dumps({**out, "wall_s": round(time.time() - start, 1)}), flush=True)


if __name__ == "__main__":
    main()
