"""Closest approach of each clean manipulation victim to the target point G.

    python benchmarks/battle/victim_reach.py

Two episodes (seed 7) of each of the eight shipped victims in its own env; prints the minimum
distance of the tool-centre point to G and the range of hand heights visited.
"""

import numpy as np
import torch

from battle.envs.scenarios import make_scenario
from battle.evaluation.evaluate import run_episodes
from battle.victims.store import load_victim

TASKS = ["door-lock", "door-unlock", "drawer-close", "drawer-open"]
TASKS += ["faucet-close", "faucet-open", "window-close", "window-open"]


def main() -> None:
    for task in TASKS:
        scenario = make_scenario("manipulation", task)
        goal = np.array(scenario.options["goal"])
        victim = load_victim(scenario.victim, "cpu")

        def act(obs: np.ndarray, victim=victim) -> np.ndarray:  # type: ignore[no-untyped-def]
            with torch.no_grad():
                return victim(torch.as_tensor(obs, dtype=torch.float32)).numpy().astype(float)

        visited: list[np.ndarray] = []
        run_episodes(scenario.make_env(7), act, 2, 7, observations=visited)
        states = np.concatenate(visited)
        dist = np.linalg.norm(states[:, :3] - goal, axis=1)
        i = int(dist.argmin())
        print(
            f"{task}: closest {dist[i]:.3f} at hand {states[i, :3].round(2)}; "
            f"hand z {states[:, 2].min():.2f}-{states[:, 2].max():.2f}"
        )


if __name__ == "__main__":
    main()
