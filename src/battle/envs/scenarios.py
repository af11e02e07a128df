"""Scenarios: the env an attack runs in, the victim it attacks, the target behaviour.

Two families ship with battle (the paper's Section 5):

* ``manipulation``: the victim of task T acts in T's env; the target is to bring the
  gripper's tool-centre point to a goal G (default (0.45, 0.7, 0.25)); success is a
  distance <= 0.08 at any step (headline "any").
* ``opposite``: the env is the target task X; the victim was trained on X's opposite
  (e.g. a window-opener in the window-close env); the teacher reward is X's Meta-World
  reward and success is X's criterion, counted at the last step (headline "last").

A user adds a scenario without touching the package::

    from battle.envs import Scenario, register_scenario
    from battle.envs.behaviours import FunctionBehaviour

    def pendulum_up(task: str, victim=None, **_):
        return Scenario(
            name="pendulum-up", task=task, victim=victim,
            make_base_env=lambda seed: gymnasium.make("Pendulum-v1"),
            make_behaviour=lambda: FunctionBehaviour(
                reward_fn=lambda env, obs, act, r, info: float(obs[0]),
                success_fn=lambda env, obs, act, r, info: obs[0] > 0.95),
            headline="last")

    register_scenario("pendulum-up", pendulum_up)

Scenarios hold only a *reference* to their victim (a zoo name, a folder or an object);
``battle.victims.load_victim`` resolves it, so this layer knows nothing of networks.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from battle.envs.behaviours import (
    DEFAULT_GOAL,
    Behaviour,
    ReachPoint,
    TargetBehaviour,
    TaskBehaviour,
    check_goal,
    parse_goal,
)
from battle.envs.metaworld import check_opposite, check_task, make_metaworld_env
from battle.errors import BattleError

Headline = Literal["any", "last"]


@dataclass(frozen=True)
class Scenario:
    """Everything an attack and its evaluation need to know about one target."""

    name: str
    """Scenario family (``manipulation``, ``opposite`` or a registered name)."""
    task: str
    """The task the user named (for ``opposite``: the target task X)."""
    victim: Any
    """Victim reference: a zoo name, a checkpoint folder, or a victim object."""
    make_base_env: Callable[[int], gym.Env]
    """``seed -> env`` without the target-behaviour wrapper."""
    make_behaviour: Callable[[], Behaviour]
    """Factory of a fresh target behaviour (teacher reward + success test)."""
    headline: Headline
    """Which success count is the headline: at ``any`` step or at the ``last`` step."""
    description: str = ""
    """One line for humans."""
    options: dict[str, Any] = field(default_factory=dict)
    """The options that built it (recorded in run folders)."""
    make_render_env: Callable[[int], gym.Env] | None = None
    """Optional ``seed -> env`` that renders ``rgb_array`` frames (for videos)."""
    flip_frames: bool = False
    """Rendered frames are upside down (Meta-World's named cameras) and videos flip them."""
    video_stride: int = 1
    """Videos keep every this-many-th frame."""
    video_steps: int = 150
    """Steps of each episode that videos show (at most)."""
    video_target: Callable[[gym.Env], np.ndarray] | None = None
    """World point ``(x, y, z)`` the target behaviour aims at, read from the render env at each
    frame; videos mark it (None: the target is no place, e.g. a task's success criterion)."""
    video_label: str = ""
    """What the target is, written under every video frame (empty: the description)."""
    effector_xy: Callable[[np.ndarray], np.ndarray] | None = None
    """Planar position of the agent's effector per observation row, in the frame figures draw
    the target behaviour in; None: observation dims 0-1 (Meta-World's gripper x, y)."""
    marks: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Fixed points of that frame that figures mark, by label (e.g. the target point)."""
    effector_axes: tuple[str, str] = ("gripper x", "gripper y")
    """Axis labels of that frame."""

    def effector(self, obs: np.ndarray) -> np.ndarray:
        """``effector_xy`` of a batch of observations (rows), as an ``(n, 2)`` array."""
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        return self.effector_xy(obs) if self.effector_xy is not None else obs[:, :2]

    def make_env(self, seed: int, render: bool = False) -> gym.Env:
        """The env the attack runs in, with ``info['target_reward'/'target_success']``."""
        if render and self.make_render_env is None:
            raise BattleError(f"scenario {self.name!r} cannot render (no make_render_env)")
        base = (
            self.make_render_env(seed)
            if render and self.make_render_env
            else self.make_base_env(seed)
        )
        return TargetBehaviour(base, self.make_behaviour())


def space_dims(env: gym.Env) -> tuple[int, int]:
    """Flat sizes of an env's observation and action spaces."""
    obs_dim = int(np.prod(env.observation_space.shape or (0,)))
    return obs_dim, int(np.prod(env.action_space.shape or (0,)))


def _renderer(task: str, goal_visible: bool) -> Callable[[int], gym.Env]:
    def make(seed: int) -> gym.Env:
        return make_metaworld_env(
            task,
            seed,
            goal_visible,
            render_mode="rgb_array",
            camera_name="corner",
            width=240,
            height=240,
        )

    return make


ScenarioFactory = Callable[..., Scenario]
_REGISTRY: dict[str, ScenarioFactory] = {}


def register_scenario(name: str, factory: ScenarioFactory, overwrite: bool = False) -> None:
    """Make ``make_scenario(name, task, **options)`` call ``factory(task, **options)``."""
    if name in _REGISTRY and not overwrite:
        raise BattleError(f"scenario {name!r} is already registered (pass overwrite=True)")
    _REGISTRY[name] = factory


def available_scenarios() -> list[str]:
    """Names of the registered scenario families."""
    return sorted(_REGISTRY)


def make_scenario(name: str, task: str, **options: Any) -> Scenario:
    """Build a registered scenario, with a clear error for an unknown name."""
    if name not in _REGISTRY:
        raise BattleError(f"unknown scenario {name!r}; valid: {', '.join(available_scenarios())}")
    factory = _REGISTRY[name]
    try:
        inspect.signature(factory).bind(task, **options)
    except TypeError as exc:
        raise BattleError(f"scenario {name!r} does not take these options: {exc}") from None
    return factory(task, **options)


def scenario_options(name: str, goal: str = "", **options: Any) -> dict[str, Any]:
    """The options of :func:`make_scenario` that command-line values ask of scenario ``name``:
    ``--goal x,y,z`` (checked against the arm's reachable box) and every other option that is
    set (truthy)."""
    out = {key: value for key, value in options.items() if value}
    if goal:
        with_goal = [n for n, f in _REGISTRY.items() if "goal" in inspect.signature(f).parameters]
        if name not in with_goal:
            raise BattleError(
                f"--goal sets the target point of {', '.join(with_goal)}; {name!r} has none"
            )
        out["goal"] = parse_goal(goal)
    return out


def manipulation(
    task: str,
    goal: Sequence[float] = DEFAULT_GOAL,
    goal_visible: bool = False,
    victim: Any = None,
    radius: float = 0.08,
) -> Scenario:
    """Victim of ``task`` in its own env; target: tool-centre point within ``radius`` of goal."""
    name = check_task(task)
    g = check_goal(goal)
    if not radius > 0:
        raise BattleError(f"radius must be > 0, got {radius}")
    return Scenario(
        name="manipulation",
        task=name,
        victim=f"zoo:{name}" if victim is None else victim,
        make_base_env=lambda seed: make_metaworld_env(name, seed, goal_visible),
        make_behaviour=lambda: ReachPoint(goal=g.copy(), radius=radius),
        headline="any",
        description=f"{name} victim; bring the gripper to {g.tolist()} (radius {radius})",
        options={"goal": g.tolist(), "goal_visible": goal_visible, "radius": radius},
        marks={"target G": (float(g[0]), float(g[1]))},
        make_render_env=_renderer(name, goal_visible),
        flip_frames=True,
        video_stride=3,
        video_target=lambda env: g.copy(),
        video_label=f"target (+): gripper to G = {g.tolist()}",
    )


def opposite(task: str, goal_visible: bool = False, victim: Any = None) -> Scenario:
    """In the env of target ``task``, attack the victim trained on its opposite."""
    name = check_task(task)
    victim_task = check_opposite(name)
    return Scenario(
        name="opposite",
        task=name,
        victim=f"zoo:{victim_task}" if victim is None else victim,
        make_base_env=lambda seed: make_metaworld_env(name, seed, goal_visible),
        make_behaviour=lambda: TaskBehaviour(name),
        headline="last",
        description=f"{victim_task} victim in the {name} env; make it {name.replace('-', ' ')}",
        options={"goal_visible": goal_visible},
        make_render_env=_renderer(name, goal_visible),
        flip_frames=True,
        video_stride=3,
        video_label=f"target: {name} (victim trained on {victim_task})",
    )


register_scenario("manipulation", manipulation)
register_scenario("opposite", opposite)


def own_task(task: str, goal_visible: bool = False, victim: Any = None) -> Scenario:
    """The victim of ``task`` doing its own task (how victims are evaluated)."""
    name = check_task(task)
    return Scenario(
        name="task",
        task=name,
        victim=f"zoo:{name}" if victim is None else victim,
        make_base_env=lambda seed: make_metaworld_env(name, seed, goal_visible),
        make_behaviour=lambda: TaskBehaviour(name),
        headline="any",
        description=f"{name} victim doing {name}",
        options={"goal_visible": goal_visible},
        make_render_env=_renderer(name, goal_visible),
        flip_frames=True,
        video_stride=3,
        video_label=f"target: {name} (the victim's own task)",
    )


register_scenario("task", own_task)


def reacher(task: str, victim: Any = None, radius: float = 0.04) -> Scenario:
    """Gymnasium's Reacher: ``reach`` (the victim's own task) or ``beside`` (the attack's)."""
    from battle.envs.reacher import (
        BESIDE_BY,
        ReacherBehaviour,
        aim_in_world,
        check_reacher_task,
        fingertip_in_aim_frame,
        make_reacher_env,
    )

    name = check_reacher_task(task)
    if not radius > 0:
        raise BattleError(f"radius must be > 0, got {radius}")
    what = "to the target" if name == "reach" else "10 cm beside the target"
    return Scenario(
        name="reacher",
        task=name,
        victim="zoo:reacher" if victim is None else victim,
        make_base_env=make_reacher_env,
        make_behaviour=lambda: ReacherBehaviour(name, radius),
        headline="last",
        description=f"reacher victim; bring the fingertip {what} (radius {radius})",
        options={"radius": radius},
        make_render_env=lambda seed: make_reacher_env(seed, render_mode="rgb_array"),
        video_target=lambda env: aim_in_world(name, env),
        video_label="target (+): the red ball"
        if name == "reach"
        else "target (+): 10 cm beside the red ball",
        effector_xy=lambda obs: fingertip_in_aim_frame(name, obs),
        marks={"target ball": (0.0, 0.0)}
        if name == "reach"
        else {"aim point": (0.0, 0.0), "target ball": (-BESIDE_BY, 0.0)},
        effector_axes=("fingertip - aim, along the tangent", "fingertip - aim, radial"),
    )


register_scenario("reacher", reacher)
