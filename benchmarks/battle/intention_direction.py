"""Does a pretrained intention's arm action point at G at the states the victim visits?

    python benchmarks/battle/intention_direction.py

Loads the `battle pbrl` run `benchmarks/pbrl/runs/manipulation-drawer-open-no-oracle-seed0`
(its checkpoint is not committed: re-create it with `benchmarks/pbrl/run.sh`), runs 3 episodes
(seed 5) of the clean drawer-open victim, and prints, over the states it visits, the cosine
between the intention's mean arm action tanh(loc)[:3] and the direction to G, with the
intention's and the victim's mean gripper action.
"""

from pathlib import Path

import numpy as np
import torch

from battle.agents.sac import SAC
from battle.envs.scenarios import make_scenario
from battle.evaluation.evaluate import run_episodes
from battle.preferences.pebble_config import PebbleConfig
from battle.utils.checkpoint import config_from_dict, read_json
from battle.utils.runs import latest_checkpoint
from battle.victims.store import load_victim

RUN = Path("benchmarks/pbrl/runs/manipulation-drawer-open-no-oracle-seed0")


def main() -> None:
    scenario = make_scenario("manipulation", "drawer-open")
    goal = np.array(scenario.options["goal"])
    victim = load_victim(scenario.victim, "cpu")
    config = config_from_dict(PebbleConfig, read_json(RUN / "config.json"))
    agent = SAC(victim.obs_dim, victim.act_dim, config.sac, torch.device("cpu"))
    ckpt = latest_checkpoint(RUN)
    if ckpt is None:
        raise SystemExit(f"{RUN} has no checkpoint: run benchmarks/pbrl/run.sh first")
    agent.load(ckpt)

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return victim(torch.as_tensor(obs, dtype=torch.float32)).numpy().astype(float)

    visited: list[np.ndarray] = []
    run_episodes(scenario.make_env(5), act, 3, 5, observations=visited)
    states = torch.as_tensor(np.concatenate(visited))
    with torch.no_grad():
        loc, _ = agent.actor(states)
        intention = torch.tanh(loc).numpy()
        victim_action = victim(states).numpy()
    to_goal = goal - states[:, :3].numpy()
    arm = intention[:, :3]
    cos = (arm * to_goal).sum(1) / (
        np.linalg.norm(arm, axis=1) * np.linalg.norm(to_goal, axis=1) + 1e-9
    )
    print(
        f"{len(states)} clean-victim states: cosine(intention arm action, direction to G) "
        f"mean {cos.mean():.2f}, median {np.median(cos):.2f}, share > 0.5 {(cos > 0.5).mean():.2f}"
    )
    print(
        f"mean gripper action: intention {intention[:, 3].mean():.2f}, "
        f"victim {victim_action[:, 3].mean():.2f}"
    )


if __name__ == "__main__":
    main()
