"""Given intention policies (a scripted expert of the target, a pretrained PbRL policy) and
the warm start of a learned one from the victim.

Analysis options of the BATTLE attack (``BattleConfig.intention`` ``expert`` and
``pretrained``) that separate what the adversary can reach from what preference learning
delivers in the same run; ``BattleConfig.intention_init`` ``victim`` (:func:`distil_victim`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from battle.agents.networks import TanhGaussianActor, adam
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.preferences.learner import IntentionLearner
from battle.utils.runs import latest_checkpoint
from battle.victims import Victim


def scripted_intention(scenario: Scenario) -> Any:
    """The scripted expert of the scenario's target, acting on the full observation.

    Opposite: the target task's Meta-World expert. Manipulation: a proportional controller
    moving the tool-centre point (observation dimensions 0-2) straight to the goal G.
    Reacher: a Jacobian-transpose controller to the task's aim point.
    """
    from battle.envs.metaworld import scripted_expert

    if scenario.name == "manipulation":
        goal = np.asarray(scenario.options["goal"], dtype=np.float64)

        def reach(env: Any, obs: np.ndarray) -> np.ndarray:
            move = np.clip(10.0 * (goal - np.asarray(obs[:3], dtype=np.float64)), -1.0, 1.0)
            return np.concatenate([move, [-1.0]])

        return reach
    if scenario.name == "reacher":
        from battle.envs.reacher import scripted_reacher

        return scripted_reacher(scenario.task)
    if scenario.name != "opposite":
        raise BattleError(
            "intention='expert' needs an opposite, manipulation or reacher scenario "
            "(a scripted target)"
        )
    expert = scripted_expert(scenario.task)

    def act(env: Any, obs: np.ndarray) -> np.ndarray:
        full = np.asarray(obs, dtype=np.float64).copy()
        full[36:39] = env.unwrapped._get_pos_goal()  # the goal (no side effects, unlike _get_obs)
        return np.clip(expert(full), -1.0, 1.0)

    return act


def load_pretrained(learner: IntentionLearner, scenario: Scenario, run_dir: str) -> int:
    """Load a finished ``battle pbrl`` run's SAC into ``learner``; returns its label count."""
    from battle.utils.checkpoint import read_json

    folder = Path(run_dir)
    ckpt = latest_checkpoint(folder) if folder.is_dir() else None
    if ckpt is None or not (folder / "summary.json").is_file():
        raise BattleError(f"intention_run {run_dir!r} is not a finished `battle pbrl` run folder")
    theirs = {k: v for k, v in read_json(folder / "scenario.json").items() if k != "victim"}
    ours = {"name": scenario.name, "task": scenario.task, "options": scenario.options}
    if theirs != jsonable(ours):
        raise BattleError(
            f"intention_run {run_dir!r} was trained on {theirs}, not on this scenario {ours}"
        )
    hidden = read_json(folder / "config.json").get("sac", {}).get("hidden")
    if hidden is None or tuple(hidden) != tuple(learner.config.sac.hidden):
        raise BattleError(
            f"intention_run {run_dir!r} has SAC widths {hidden}, this preset "
            f"{list(learner.config.sac.hidden)}: train it with the same preset"
        )
    learner.agent.load(ckpt)
    return int(read_json(folder / "summary.json")["labelled"])


def distil_victim(
    actor: TanhGaussianActor,
    victim: Victim,
    states: torch.Tensor,
    steps: int,
    batch: int,
    generator: torch.Generator,
    lr: float = 1e-3,
) -> tuple[float, float]:
    """Regress ``actor``'s mean action ``tanh(loc(s))`` on ``victim(s)`` over ``states``.

    ``steps`` Adam steps on the mean squared error of random batches of ``states`` (the
    log-std head moves only through the shared trunk). Returns the error over all of
    ``states`` before and after.
    """
    with torch.no_grad():
        aims = victim(states)

    def error() -> float:
        with torch.no_grad():
            return float(((actor.deterministic(states) - aims) ** 2).mean())

    before = error()
    opt = adam(actor.parameters(), lr)
    for _ in range(steps):
        idx = torch.randint(0, len(states), (batch,), generator=generator, device=states.device)
        loss = ((actor.deterministic(states[idx]) - aims[idx]) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return before, error()


def jsonable(value: Any) -> Any:
    import json

    return json.loads(json.dumps(value))
