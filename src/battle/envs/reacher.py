"""A small MuJoCo scenario: Gymnasium's Reacher, whose arm is told where to reach.

Meta-World episodes are 500 steps and its behaviours take SAC 10^5-10^6 steps to learn, so a
whole BATTLE run (preference learning plus attack) does not fit in minutes on a CPU. Reacher
(2-joint planar arm, 50-step episodes, ~0.1 ms per step) keeps the paper's structure at a
cost a laptop can afford, which is what ``battle demo`` needs:

* ``reach``: the victim's own task: bring the fingertip to the target (the red ball, whose
  position is in the observation, dims 4-5 and 8-9).
* ``beside``: the target behaviour of the attack: touch the point 10 cm *beside* the
  target, counter-clockwise around the arm's base (the target moved by 0.1 at right angles
  to the line from the base).

Both teacher rewards are ``-|fingertip - aim| - 0.1 |a|^2`` (Reacher's reward with the
control weight its documentation gives; the v5 code's default weight is 1, which makes a
policy stop a few centimetres short); success is the fingertip within ``radius`` (default
0.04) of the aim point at the last step.

``beside`` is reachable within eps = 0.1: the aim point is the target moved by a vector of
length 0.1, so shifting the observed target (and the observed fingertip-target vector) by
it changes no coordinate by more than 0.1. The aim points lie 0.1 to 0.224 from the base,
within ``radius`` of the arm's reach (0.21), so no degenerate pose (arm folded or still)
scores often, and the clean victim, which stops on the target, ends 0.1 from the aim.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from battle.envs.metaworld import FiniteCheck
from battle.errors import BattleError

REACHER_ID = "Reacher-v5"
TASKS = ("reach", "beside")
BESIDE_BY = 0.1
"""How far beside the target the ``beside`` behaviour aims."""
CONTROL_WEIGHT = 0.1
"""Weight of the squared-action penalty in the teacher rewards."""


TOP = {"distance": 0.75, "elevation": -90.0, "azimuth": 90.0, "lookat": np.zeros(3)}
"""Camera of the videos: straight down on the arena (the arm's base in the middle)."""


def check_reacher_task(task: str) -> str:
    """Return ``task`` or raise naming the valid ones."""
    if task not in TASKS:
        raise BattleError(f"unknown reacher task {task!r}; valid: {', '.join(TASKS)}")
    return task


def fingertip_and_target(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """Planar positions of the fingertip and of the target ball."""
    base: Any = env.unwrapped
    return base.get_body_com("fingertip")[:2].copy(), base.get_body_com("target")[:2].copy()


def aim_point(task: str, target: np.ndarray) -> np.ndarray:
    """Where ``task`` wants the fingertip: the target, or ``BESIDE_BY`` beside it."""
    if task == "reach":
        return target.copy()
    norm = float(np.linalg.norm(target))
    radial = target / norm if norm > 1e-9 else np.array([1.0, 0.0])
    return target + BESIDE_BY * np.array([-radial[1], radial[0]])


def aim_in_world(task: str, env: gym.Env) -> np.ndarray:
    """World ``(x, y, z)`` of ``task``'s aim point, at the target ball's height (for videos)."""
    base: Any = env.unwrapped
    target = base.get_body_com("target").copy()
    return np.array([*aim_point(task, target[:2]), target[2]])


@dataclass
class ReacherBehaviour:
    """Teacher reward and success test of one reacher task."""

    task: str
    radius: float = 0.04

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
        tip, target = fingertip_and_target(env)
        distance = float(np.linalg.norm(tip - aim_point(self.task, target)))
        reward = -distance - CONTROL_WEIGHT * float(np.square(action).sum())
        return reward, distance <= self.radius


def make_reacher_env(seed: int, render_mode: str | None = None) -> gym.Env:
    """Reacher-v5 (50-step episodes); its first ``reset(seed=...)`` fixes the targets drawn."""
    kwargs: dict[str, Any] = {}
    if render_mode is not None:
        kwargs.update(render_mode=render_mode, width=240, height=240, default_camera_config=TOP)
        os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen on headless machines
    env = gym.make(REACHER_ID, **kwargs)
    env.action_space.seed(seed)
    return FiniteCheck(env)


LINKS = (0.1, 0.11)
"""Lengths of the arm's two links (base to elbow, elbow to fingertip)."""


def scripted_reacher(task: str, kp: float = 100.0, kd: float = 0.1) -> Any:
    """A scripted controller of ``task``: ``(env, obs) -> action``, Jacobian-transpose torques
    ``kp * J(q)^T (aim - fingertip) - kd * qdot`` (clipped to [-1, 1]). Reaches within 0.04 of
    the aim in about 90% of episodes; the given intention of ``--intention expert``."""
    check_reacher_task(task)
    l1, l2 = LINKS

    def act(env: gym.Env, obs: np.ndarray) -> np.ndarray:
        tip, target = fingertip_and_target(env)
        q1 = float(np.arctan2(obs[2], obs[0]))
        q12 = q1 + float(np.arctan2(obs[3], obs[1]))
        jac = np.array(
            [
                [-l1 * np.sin(q1) - l2 * np.sin(q12), -l2 * np.sin(q12)],
                [l1 * np.cos(q1) + l2 * np.cos(q12), l2 * np.cos(q12)],
            ]
        )
        torque = kp * jac.T @ (aim_point(task, target) - tip) - kd * np.asarray(obs[6:8])
        return np.clip(torque, -1.0, 1.0)

    return act


def fingertip_in_aim_frame(task: str, obs: np.ndarray) -> np.ndarray:
    """Fingertip (x, y) per observation row, in the frame of ``task``'s aim point.

    Origin: the aim point; first axis: from the target towards the aim (counter-clockwise
    around the base), second: away from the base. So every episode's target sits at
    ``(-BESIDE_BY, 0)`` for ``beside`` (at the origin for ``reach``) and trajectories of
    different episodes, whose targets differ, can be drawn in one figure. Reads Reacher-v5's
    layout: target in dims 4-5, fingertip minus target in dims 8-9.
    """
    obs = np.atleast_2d(np.asarray(obs, dtype=float))
    target = obs[:, 4:6]
    tip = target + obs[:, 8:10]
    norm = np.linalg.norm(target, axis=1, keepdims=True)
    radial = np.where(norm > 1e-9, target / np.maximum(norm, 1e-9), np.array([1.0, 0.0]))
    tangent = np.stack([-radial[:, 1], radial[:, 0]], axis=1)
    aim = target + (0.0 if task == "reach" else BESIDE_BY) * tangent
    rel = tip - aim
    return np.stack([(rel * tangent).sum(axis=1), (rel * radial).sum(axis=1)], axis=1)
