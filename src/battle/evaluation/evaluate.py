"""Run episodes and count success both ways: at any step, and at the last step.

Episodes run in an env wrapped with a target behaviour (``info['target_success']``); a
policy is any ``obs -> action`` function, so a clean victim, a perturbed victim and an
intention policy are evaluated by the same code.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from battle.envs.scenarios import Scenario
from battle.utils.logging import progress
from battle.victims.base import Victim
from battle.victims.memory import kept_live, with_memory

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EvalResult:
    """Success statistics over a set of episodes."""

    episodes: int
    """Number of episodes run."""
    success_any: float
    """Fraction of episodes where the target held at some step."""
    success_last: float
    """Fraction of episodes where the target held at the last step."""
    mean_target_return: float
    """Mean summed teacher reward of the target behaviour."""
    mean_env_return: float
    """Mean summed reward of the env itself."""
    per_episode: list[dict[str, Any]] = field(default_factory=list)
    """``{"any": bool, "last": bool, "first_success_step": int | None}`` per episode."""
    env_steps: int = 0
    """Env steps the episodes took together."""

    def headline(self, which: str) -> float:
        """The success count a scenario reports first (``any`` or ``last``)."""
        return self.success_any if which == "any" else self.success_last

    def summary(self) -> dict[str, Any]:
        """Figures without the per-episode list (for tables and ``--json``)."""
        d = asdict(self)
        d.pop("per_episode")
        return d


def run_episodes(
    env: gym.Env,
    policy: Policy,
    episodes: int,
    seed: int,
    max_steps: int | None = None,
    show_progress: bool = False,
    desc: str = "eval",
    observations: list[np.ndarray] | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes of ``policy``; the first reset uses ``seed``.

    ``observations``: if given, each episode's visited states (``(T, obs_dim)``, the states
    the policy acted on) are appended to it.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    rows: list[dict[str, Any]] = []
    target_returns, env_returns = [], []
    total_steps = 0
    bar = progress(episodes, desc, enabled=show_progress)
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        any_ok, last_ok, first = False, False, None
        target_ret = env_ret = 0.0
        t, visited = 0, []
        while True:
            visited.append(np.asarray(obs, dtype=np.float32))
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            t += 1
            last_ok = bool(info.get("target_success", info.get("success", False)))
            if last_ok and first is None:
                first = t
            any_ok = any_ok or last_ok
            target_ret += float(info.get("target_reward", reward))
            env_ret += float(reward)
            if terminated or truncated or (max_steps is not None and t >= max_steps):
                break
        rows.append({"any": any_ok, "last": last_ok, "first_success_step": first})
        total_steps += t
        if observations is not None:
            observations.append(np.stack(visited))
        target_returns.append(target_ret)
        env_returns.append(env_ret)
        bar.update(1)
    bar.close()
    return EvalResult(
        episodes=episodes,
        success_any=float(np.mean([r["any"] for r in rows])),
        success_last=float(np.mean([r["last"] for r in rows])),
        mean_target_return=float(np.mean(target_returns)),
        mean_env_return=float(np.mean(env_returns)),
        per_episode=rows,
        env_steps=total_steps,
    )


def evaluate_policy(
    scenario: Scenario,
    policy: Policy,
    episodes: int,
    seed: int,
    show_progress: bool = False,
    desc: str = "eval",
    max_steps: int | None = None,
    victim: Victim | None = None,
) -> EvalResult:
    """Success of ``policy`` on the scenario's target (a clean victim: the attack baseline).

    ``victim``: the victim ``policy`` calls; one with memory is reset at each episode start
    and told every step (:class:`~battle.victims.memory.MemoryWrapper`), its live episode
    elsewhere (a training run's) kept as it was.
    """
    env = scenario.make_env(seed)
    if victim is not None:
        env = with_memory(env, victim)
    try:
        with kept_live(victim) if victim is not None else nullcontext():
            return run_episodes(env, policy, episodes, seed, max_steps, show_progress, desc)
    finally:
        env.close()
