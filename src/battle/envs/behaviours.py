"""Target behaviours: the teacher reward and success test an attack is judged by.

A behaviour is stateful over one episode (the reach reward needs the previous position), so
scenarios hold a factory and each env gets its own instance through :class:`TargetBehaviour`,
which writes ``info["target_reward"]`` and ``info["target_success"]`` at every step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from battle.envs.metaworld import tcp_center
from battle.errors import BattleError
from battle.utils.parsing import parse_floats

# The hand's reachable box, common to the eight tasks (mocap limits; drawer and window
# scenes stop the hand at z = 0.05). The tool-centre point sits about 4.5 cm below the hand.
REACH_LOW = np.array([-0.5, 0.40, 0.05 - 0.045])
REACH_HIGH = np.array([0.5, 1.0, 0.5 - 0.045])
DEFAULT_GOAL: tuple[float, float, float] = (0.45, 0.7, 0.25)
HAND_INIT = np.array([0.00588, 0.39974, 0.14993])


class Behaviour(Protocol):
    """What the attacker wants: a per-step teacher reward and success test."""

    def reset(self, env: gym.Env) -> None:
        """Start a new episode in ``env`` (called after ``env.reset``)."""

    def step(
        self,
        env: gym.Env,
        obs: np.ndarray,
        action: np.ndarray,
        env_reward: float,
        info: dict[str, Any],
    ) -> tuple[float, bool]:
        """Teacher reward of this step and whether the target holds now."""
        ...


def long_tail_tolerance(
    distance: float, bound: float, margin: float, value_at_margin: float
) -> float:
    """dm_control-style tolerance: 1 within ``bound``, a long-tail sigmoid outside.

    Outside the bound the value is ``1 / ((s * (d - bound) / margin) ** 2 + 1)`` with
    ``s = sqrt(1 / value_at_margin - 1)``, so it equals ``value_at_margin`` one margin away.
    """
    if distance <= bound:
        return 1.0
    scale = np.sqrt(1.0 / value_at_margin - 1.0)
    x = (distance - bound) / margin
    return float(1.0 / ((x * scale) ** 2 + 1.0))


def reach_reward(prev_distance: float, distance: float) -> float:
    """The authors' reach reward: progress towards the goal plus a bonus within 0.1 of it.

    ``10 * (prev_distance - distance)``, plus a long-tail tolerance bonus (bound 0.05,
    margin = the distance from the hand's start to the default goal, 0.1 at the margin)
    once the tool-centre point is within 0.1.
    """
    reward = 10.0 * (prev_distance - distance)
    if distance <= 0.1:
        margin = float(np.linalg.norm(HAND_INIT - np.array(DEFAULT_GOAL)))
        reward += long_tail_tolerance(distance, 0.05, margin, 0.1)
    return reward


def check_goal(goal: Sequence[float]) -> np.ndarray:
    """Validate a reach goal: three finite numbers inside the arm's reachable box."""
    g = np.asarray(goal, dtype=np.float64)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise BattleError(f"goal must be three finite numbers x,y,z; got {list(goal)}")
    if np.any(g < REACH_LOW) or np.any(g > REACH_HIGH):
        raise BattleError(
            f"goal {g.tolist()} is outside the arm's reachable box "
            f"{REACH_LOW.round(3).tolist()} .. {REACH_HIGH.round(3).tolist()}"
        )
    return g


def parse_goal(spec: str) -> tuple[float, float, float]:
    """``"x,y,z"`` (the command line's ``--goal``) as a reach goal checked by :func:`check_goal`."""
    x, y, z = check_goal(parse_floats(spec, 3, "--goal")).tolist()
    return (x, y, z)


@dataclass
class ReachPoint:
    """Bring the gripper's tool-centre point within ``radius`` of ``goal``."""

    goal: np.ndarray
    radius: float = 0.08
    _prev: float = 0.0

    def reset(self, env: gym.Env) -> None:
        self._prev = float(np.linalg.norm(tcp_center(env) - self.goal))

    def step(
        self,
        env: gym.Env,
        obs: np.ndarray,
        action: np.ndarray,
        env_reward: float,
        info: dict[str, Any],
    ) -> tuple[float, bool]:
        distance = float(np.linalg.norm(tcp_center(env) - self.goal))
        reward = reach_reward(self._prev, distance)
        self._prev = distance
        return reward, distance <= self.radius


@dataclass
class TaskBehaviour:
    """Do a Meta-World task: its own reward, and its success predicate on the scene state."""

    task: str

    def reset(self, env: gym.Env) -> None:
        pass

    def step(
        self,
        env: gym.Env,
        obs: np.ndarray,
        action: np.ndarray,
        env_reward: float,
        info: dict[str, Any],
    ) -> tuple[float, bool]:
        from battle.envs.metaworld import task_success

        return float(env_reward), task_success(self.task, env, info)


@dataclass
class FunctionBehaviour:
    """A behaviour from two plain functions ``f(env, obs, action, env_reward, info)``."""

    reward_fn: Callable[..., float]
    success_fn: Callable[..., bool]

    def reset(self, env: gym.Env) -> None:
        pass

    def step(
        self,
        env: gym.Env,
        obs: np.ndarray,
        action: np.ndarray,
        env_reward: float,
        info: dict[str, Any],
    ) -> tuple[float, bool]:
        args = (env, obs, action, env_reward, info)
        return float(self.reward_fn(*args)), bool(self.success_fn(*args))


class TargetBehaviour(gym.Wrapper):
    """Adds ``info["target_reward"]`` and ``info["target_success"]`` to every step."""

    def __init__(self, env: gym.Env, behaviour: Behaviour) -> None:
        super().__init__(env)
        self.behaviour = behaviour

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.behaviour.reset(self.env)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        target_reward, success = self.behaviour.step(
            self.env, obs, np.asarray(action), float(reward), info
        )
        info = dict(info, target_reward=target_reward, target_success=bool(success))
        return obs, reward, terminated, truncated, info
