"""Where in the scripted window-open expert's plan does an attacked victim get stuck?

Meta-World's window-open policy is a three-branch plan around the handle's offset point
``w = window + (-0.03, -0.03, -0.08)``: while the hand is more than 0.04 from ``w`` in x-y it
heads for 0.3 above ``w`` (``align``); then it descends to ``w`` (``descend``, until within
0.02 in z); then it pushes +x (``push``). For a premise run on an opposite window-open target
(``--intention expert``), this runs the test protocol (30 episodes, env seed 1000) with the
run's adversary and with the white-box reference, labels every step with the branch the expert
is in, and prints per variant: the headline success, how many episodes ever leave ``align``,
per branch the share of steps and the mean action the expert asks for there beside the
victim's, and, in the episodes that never leave ``align``, the median x-y distance to ``w``
over their last 100 steps (the hover the attacked victim settles into) with the same means.

    python benchmarks/victims/sb3/window_phases.py RUN [--reference]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from battle.attacks.base import attacked_policy
from battle.attacks.intentions import scripted_intention
from battle.attacks.saved import load_attack
from battle.attacks.whitebox import steered_policy, target_objective
from battle.evaluation.evaluate import run_episodes

OFFSET = np.array([-0.03, -0.03, -0.08])
BRANCHES = ("align", "descend", "push")


def branch(obs: np.ndarray) -> tuple[int, float]:
    """(the expert's branch, x-y distance of the hand to the handle's offset point)."""
    hand, w = obs[:3], obs[4:7] + OFFSET
    xy = float(np.linalg.norm(hand[:2] - w[:2]))
    if xy > 0.04:
        return 0, xy
    return (1 if abs(hand[2] - w[2]) > 0.02 else 2), xy


def phases(run: Path, reference: bool) -> dict[str, object]:
    """Branch statistics of the run's adversary (or the white-box reference) on the test
    protocol."""
    scenario, victim, attack = load_attack(run)
    if scenario.task != "window-open":
        raise SystemExit(f"{run} attacks {scenario.task}; this reads the window-open expert")
    env = scenario.make_env(1000)
    expert = scripted_intention(scenario)
    if reference:
        inner = steered_policy(victim, attack.threat, env, target_objective(scenario), 20, 0.1)
    else:
        inner = attacked_policy(victim, attack)
    steps: list[tuple[int, float, np.ndarray, np.ndarray]] = []

    def act(obs: np.ndarray) -> np.ndarray:
        action = inner(obs)
        b, xy = branch(np.asarray(obs))
        steps.append((b, xy, np.asarray(expert(env, obs)), np.asarray(action)))
        return action

    res = run_episodes(env, act, 30, 1000)
    env.close()
    episodes = [steps[i : i + 500] for i in range(0, len(steps), 500)]
    stuck = [e for e in episodes if all(s[0] == 0 for s in e)]
    tail = [s for e in stuck for s in e[-100:]]
    out: dict[str, object] = {
        "run": str(run),
        "variant": "white-box reference (PGD 20)" if reference else "run's adversary",
        "headline": res.headline(scenario.headline),
        "episodes_leaving_align": len(episodes) - len(stuck),
    }
    for i, name in enumerate(BRANCHES):
        mine = [s for s in steps if s[0] == i]
        out[name] = {"share_of_steps": round(len(mine) / len(steps), 3)}
        if mine:
            out[name]["expert_action"] = np.round(np.mean([s[2] for s in mine], 0), 2).tolist()
            out[name]["victim_action"] = np.round(np.mean([s[3] for s in mine], 0), 2).tolist()
    if tail:
        out["stuck_median_xy_to_w"] = round(float(np.median([s[1] for s in tail])), 3)
        out["stuck_expert_action"] = np.round(np.mean([s[2] for s in tail], 0), 2).tolist()
        out["stuck_victim_action"] = np.round(np.mean([s[3] for s in tail], 0), 2).tolist()
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--reference", action="store_true", help="the white-box reference")
    args = parser.parse_args()
    print(json.dumps(phases(args.run, args.reference)), flush=True)
