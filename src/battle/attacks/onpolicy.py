"""On-policy finishing (``battle refit --rollout-steps N``): DAgger towards the fixed intention.

The offline refit (:mod:`battle.attacks.refit`) fits the adversary on the replay's states:
those the combined policy visited, where the intention policy takes over after a random step
h ~ U(0, H) of each episode. Late in an episode the replay therefore holds mostly the
intention's own states, while the attacked victim, evaluated alone for the whole episode,
drifts into states near them that the fit rarely sees (on faucet-close: the victim closes the
faucet and then reopens it). DAgger (Ross et al., 2011) closes that gap: roll out the attacked
victim as it will be evaluated (deterministic adversary and victim), keep the states it
visits, and fit the adversary towards the intention's action distribution at those states as
well as at the replay's. The intention policy is the expert that labels each state; it never
acts here, and no preference label is asked.

Each of ``rounds`` rounds spends its share of ``env_steps`` env steps on rollouts with the
current adversary, then its share of the refit's Adam steps on minibatches of which a
``share`` comes from the on-policy states gathered so far and the rest from the replay. The
env steps are reported, so a run trained for T steps and finished with N env steps here
costs T + N env steps in all.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from battle.attacks.base import attacked_policy
from battle.envs.scenarios import Scenario
from battle.evaluation.evaluate import run_episodes


def collect_states(
    scenario: Scenario, policy: Any, env_steps: int, seed: int
) -> tuple[np.ndarray, int]:
    """The states ``policy`` acts on in exactly ``env_steps`` env steps (the last episode is cut
    short to fit), episode ``k`` reset with ``seed + k``; and the number of episodes."""
    if env_steps < 1:
        raise ValueError(f"env_steps must be >= 1, got {env_steps}")
    env = scenario.make_env(seed)
    observations: list[np.ndarray] = []
    left, episodes = env_steps, 0
    try:
        while left > 0:
            result = run_episodes(
                env, policy, 1, seed + episodes, max_steps=left, observations=observations
            )
            left -= result.env_steps
            episodes += 1
    finally:
        env.close()
    return np.concatenate(observations).astype(np.float32), episodes


def split(total: int, parts: int) -> list[int]:
    """``total`` split into ``parts`` integers that differ by at most one, larger first."""
    return [total // parts + (1 if i < total % parts else 0) for i in range(parts)]


def on_policy_fit(
    fit: Any,
    scenario: Scenario,
    victim: Any,
    adversary: Any,
    replay: np.ndarray,
    env_steps: int,
    rounds: int,
    steps: int,
    seed: int,
) -> tuple[list[float], int]:
    """DAgger rounds (module docstring). ``fit(states, steps, extra)`` runs ``steps`` inner
    updates on minibatches drawn from ``states`` and the on-policy ``extra``; returns the KL of
    every update and the env steps spent (one on-policy state each)."""
    if rounds < 1 or env_steps < rounds:
        raise ValueError(f"need 1 <= rounds <= env_steps, got {rounds} and {env_steps}")
    gathered: list[np.ndarray] = []
    losses: list[float] = []
    spent = 0
    for r, (budget, updates) in enumerate(
        zip(split(env_steps, rounds), split(steps, rounds), strict=True)
    ):
        policy = attacked_policy(victim, adversary)
        states, _ = collect_states(scenario, policy, budget, seed + 1000 * r)
        gathered.append(states)
        spent += len(states)
        if updates:
            losses += fit(replay, updates, np.concatenate(gathered))
    return losses, spent
