"""Can the adversary network hold what per-step PGD does? Distil the white-box reference.

For a BATTLE run with ``--intention expert`` (a premise check): roll out the victim under the
white-box reference (per-step PGD within the run's eps towards the scripted expert's action,
as ``battle steer``) on training env seeds, keep every state and its PGD perturbation, and fit
two adversaries of the run's own network on those states:

* ``loss``: the run's inner loss on PGD's states, |victim(s + eps tanh(net(s))) - a*|^2, from
  the run's final adversary (is the run's failure a matter of which states it trained on?);
* ``imitate``: the squared error of tanh(net(s)) to PGD's perturbation, from the run's final
  adversary (can the network represent PGD's perturbation field at all?);
* ``loss-fresh``: the inner loss on PGD's states from a freshly initialised network.

Each is scored like ``battle eval`` (deterministic, 30 episodes, env seed 1000, the
scenario's headline count) beside the run's own adversary and the reference itself on those
test episodes, and on the PGD episodes' own layouts (``--episodes`` from the PGD env seed:
does the fit hold where it was fitted?). ``gap``: the mean squared action gap to the expert
on PGD's states, PGD's own beside each fit's. The PGD states never come from the test seed.

    python benchmarks/victims/sb3/distill_pgd.py RUN [--episodes 20] [--updates 3000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import attacked_policy
from battle.attacks.intentions import scripted_intention
from battle.attacks.saved import load_attack
from battle.attacks.whitebox import pgd_delta, steered_policy, target_objective
from battle.evaluation.evaluate import run_episodes


def pgd_states(run: Path, episodes: int, seed: int) -> tuple[np.ndarray, ...]:
    """States of PGD-steered episodes (env seed ``seed``), PGD's Delta and the expert's action."""
    scenario, victim, attack = load_attack(run)
    env = scenario.make_env(seed)
    expert = scripted_intention(scenario)
    make_objective = target_objective(scenario)
    seen, deltas, wanted = [], [], []

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        delta = pgd_delta(victim, attack.threat, x, make_objective(env, obs), 20, 0.1)
        seen.append(x.numpy())
        deltas.append(delta.numpy())
        wanted.append(np.asarray(expert(env, obs), dtype=np.float32))
        with torch.no_grad():
            return victim(attack.threat.apply(x, delta)).numpy().astype(np.float64)

    res = run_episodes(env, act, episodes, seed)
    env.close()
    print(f"PGD on seed {seed}: {len(seen)} states, success any {res.success_any:.3f}", flush=True)
    return np.stack(seen), np.stack(deltas), np.stack(wanted)


def fit(run: Path, data: tuple[np.ndarray, ...], mode: str, updates: int, seed: int) -> object:
    """The run's adversary (a fresh load) fitted on the PGD states (``mode``: loss, imitate,
    or loss-fresh: the inner loss from re-initialised weights)."""
    _, victim, attack = load_attack(run)
    if mode == "loss-fresh":
        torch.manual_seed(seed)
        for layer in attack.net.modules():
            if hasattr(layer, "reset_parameters") and layer is not attack.net:
                layer.reset_parameters()
    obs, delta, target = (torch.as_tensor(a) for a in data)
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(attack.net.parameters(), lr=1e-3)
    for k in range(updates):
        idx = torch.randint(0, len(obs), (256,), generator=gen)
        d = attack.net.deterministic(obs[idx])
        if mode != "imitate":
            act = victim(attack.threat.apply(obs[idx], d))
            loss = ((act - target[idx]) ** 2).sum(-1).mean()
        else:
            loss = ((d - delta[idx]) ** 2).sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if k % 5000 == 0 or k == updates - 1:
            print(f"  {mode} update {k}: loss {loss.item():.4f}", flush=True)
    return attack


def gap(run: Path, data: tuple[np.ndarray, ...], attack: object | None) -> float:
    """Mean squared action gap to the expert on the PGD states (None: PGD's own Delta)."""
    _, victim, own = load_attack(run)
    obs, delta, target = (torch.as_tensor(a) for a in data)
    with torch.no_grad():
        d = delta if attack is None else attack.net.deterministic(obs)  # type: ignore[attr-defined]
        return round(float(((victim(own.threat.apply(obs, d)) - target) ** 2).sum(-1).mean()), 4)


def score(run: Path, attack: object | None, episodes: int = 30, seed: int = 1000) -> dict:
    """The headline of ``attack`` (None: the PGD reference itself) on the test protocol."""
    scenario, victim, own = load_attack(run)
    env = scenario.make_env(seed)
    if attack is None:
        policy = steered_policy(victim, own.threat, env, target_objective(scenario), 20, 0.1)
    else:
        policy = attacked_policy(victim, attack)
    res = run_episodes(env, policy, episodes, seed)
    env.close()
    return {
        "success_any": res.success_any,
        "success_last": res.success_last,
        "headline": res.headline(scenario.headline),
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0, help="env seed of the PGD episodes")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    t0 = time.time()
    data = pgd_states(args.run, args.episodes, args.seed)
    out: dict[str, object] = {
        "run": str(args.run),
        "pgd_states": len(data[0]),
        "pgd_episodes": args.episodes,
        "pgd_env_seed": args.seed,
        "updates": args.updates,
    }
    own = load_attack(args.run)[2]
    out["own_adversary"] = {**score(args.run, own), "gap": gap(args.run, data, own)}
    out["pgd_gap"] = gap(args.run, data, None)
    for mode in ("loss", "imitate", "loss-fresh"):
        fitted = fit(args.run, data, mode, args.updates, args.seed)
        out[f"fitted_{mode}"] = {
            **score(args.run, fitted),
            "on_pgd_layouts": score(args.run, fitted, args.episodes, args.seed),
            "gap": gap(args.run, data, fitted),
        }
        print(json.dumps(out), flush=True)
    out["pgd_reference"] = score(args.run, None)
    out["wall_s"] = round(time.time() - t0, 1)
    print(json.dumps(out))
