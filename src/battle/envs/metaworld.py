"""Meta-World 3.x tasks (the paper's eight and every other v3 task), with explicit goal
visibility and seeding.

Observations are 39 floats: hand xyz, gripper opening, object pose (14, zero padded), the
previous step's 18 values and the goal xyz. With ``goal_visible=False`` (the default, as in
the authors' setting) the last three are zeroed. Episodes last 500 steps and never
terminate early. The paper's eight tasks (:data:`PAPER_TASKS`) have a success predicate of
the simulator state (it scores the opposite task's env too); every other task
(:func:`all_tasks`) uses Meta-World's own per-step ``info["success"]`` flag in its own env.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from battle.errors import BattleError

PAPER_TASKS: tuple[str, ...] = (
    "door-lock",
    "door-unlock",
    "drawer-open",
    "drawer-close",
    "faucet-open",
    "faucet-close",
    "window-open",
    "window-close",
)
"""The paper's eight tasks (Meta-World names without the ``-v3`` suffix): the named paper set."""

TASKS = PAPER_TASKS
"""Alias of :data:`PAPER_TASKS` (the sweeps' and the zoo's task set)."""

OPPOSITE: dict[str, str] = {
    "door-lock": "door-unlock",
    "door-unlock": "door-lock",
    "drawer-open": "drawer-close",
    "drawer-close": "drawer-open",
    "faucet-open": "faucet-close",
    "faucet-close": "faucet-open",
    "window-open": "window-close",
    "window-close": "window-open",
}
"""Each task's opposite behaviour (same scene, same XML); :func:`register_opposite` adds pairs."""

OPPOSITE_HOLDS_AT_RESET: frozenset[str] = frozenset(
    {"door-lock", "door-unlock", "drawer-open", "window-open"}
)
"""Paper tasks whose env starts in its opposite's success state (the door-lock env's door starts
unlocked, the drawer-open env's drawer closed): there the opposite's criterion is no behaviour.
The opposite scenario is unaffected (it runs in the target task's own env)."""

EPISODE_LENGTH = 500
OBS_DIM = 39
ACT_DIM = 4
GOAL_SLICE = slice(36, 39)


@functools.lru_cache(maxsize=1)
def all_tasks() -> tuple[str, ...]:
    """Every Meta-World v3 task with a scripted policy (names without ``-v3``), sorted."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from metaworld.policies import ENV_POLICY_MAP
    return tuple(sorted(name.removesuffix("-v3") for name in ENV_POLICY_MAP))


def check_task(task: str) -> str:
    """Return ``task`` (``-v3`` suffix allowed) if it is a Meta-World v3 task, else raise
    naming the paper's tasks and how to list the others."""
    name = task.removesuffix("-v3")
    if name not in PAPER_TASKS and name not in all_tasks():
        raise BattleError(
            f"unknown task {task!r}; valid: {', '.join(PAPER_TASKS)} (the paper's) or any "
            f"other of Meta-World's {len(all_tasks())} v3 tasks, e.g. {all_tasks()[0]} "
            "(battle scenario list shows them all)"
        )
    return name


def check_opposite(task: str) -> str:
    """The opposite of ``task``, or a one-line error naming the tasks that have one."""
    name = check_task(task)
    if name not in OPPOSITE:
        raise BattleError(
            f"task {name!r} has no opposite; tasks with one: {', '.join(sorted(OPPOSITE))} "
            "(battle.envs.register_opposite adds a pair)"
        )
    return OPPOSITE[name]


def register_opposite(a: str, b: str) -> None:
    """Make tasks ``a`` and ``b`` each other's opposite (for the ``opposite`` scenario).

    Both must be Meta-World v3 tasks and distinct; re-registering the same pair is a no-op,
    and a task already paired with another is refused. The scenario runs in the target
    task's env and scores its success there, so pair tasks whose scenes the victim of the
    other can act in (e.g. ``plate-slide`` and ``plate-slide-back``).
    """
    x, y = check_task(a), check_task(b)
    if x == y:
        raise BattleError(f"a task cannot be its own opposite: {x!r}")
    for t, other in ((x, y), (y, x)):
        if OPPOSITE.get(t, other) != other:
            raise BattleError(f"task {t!r} is already paired with {OPPOSITE[t]!r}")
    OPPOSITE[x], OPPOSITE[y] = y, x


class GoalVisibility(gym.ObservationWrapper):
    """Zero the goal coordinates of the observation unless ``visible``."""

    def __init__(self, env: gym.Env, visible: bool) -> None:
        super().__init__(env)
        self.visible = visible

    def observation(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64).copy()
        if not self.visible:
            obs[GOAL_SLICE] = 0.0
        return obs


class FiniteCheck(gym.Wrapper):
    """Raise a clear error as soon as an observation or reward is not finite."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        _check_finite(obs, "observation after reset")
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        _check_finite(obs, "observation")
        _check_finite(np.asarray(reward), "reward")
        return obs, reward, terminated, truncated, info


def _check_finite(value: Any, what: str) -> None:
    if not np.all(np.isfinite(value)):
        raise BattleError(f"non-finite {what} from the environment: {value}")


def make_metaworld_env(
    task: str,
    seed: int,
    goal_visible: bool = False,
    render_mode: str | None = None,
    camera_name: str | None = None,
    width: int = 160,
    height: int = 160,
) -> gym.Env:
    """Build a Meta-World MT1 env for ``task``: 50 layouts drawn from ``seed``, one per reset.

    The same ``seed`` gives the same sequence of layouts; call ``reset(seed=...)`` once to
    fix the order in which they are drawn. The env is the one ``gym.make("Meta-World/MT1")``
    builds, from the same task list; that list (50 resets of a scratch env, most of the cost
    of building an env) is drawn once per ``(task, seed)`` and process.
    """
    name = check_task(task)
    kwargs: dict[str, Any] = {}
    if render_mode is not None:
        kwargs.update(render_mode=render_mode, camera_name=camera_name, width=width, height=height)
        # headless machines have no window system: render off-screen through EGL unless the
        # user chose a backend (MuJoCo's renderer reads MUJOCO_GL when it opens its context)
        os.environ.setdefault("MUJOCO_GL", "egl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import metaworld

        build = getattr(metaworld, "_init_each_env", None)
        if build is None:  # a Meta-World without the helper: the registered (uncached) way
            env = gym.make(
                "Meta-World/MT1",
                env_name=f"{name}-v3",
                seed=seed,
                disable_env_checker=True,
                **kwargs,
            )
        else:
            env_cls, tasks = _mt1_tasks(name, seed)
            env = build(env_cls=env_cls, tasks=list(tasks), seed=seed, num_tasks=1, **kwargs)
    return FiniteCheck(GoalVisibility(env, goal_visible))


@functools.lru_cache(maxsize=32)
def _mt1_tasks(name: str, seed: int) -> tuple[Any, tuple[Any, ...]]:
    """The env class and the 50 tasks of Meta-World's MT1 benchmark for ``name`` and ``seed``."""
    import metaworld

    benchmark = metaworld.MT1(f"{name}-v3", seed=seed)
    return benchmark.train_classes[f"{name}-v3"], tuple(benchmark.train_tasks)


def scripted_expert(task: str) -> Callable[[np.ndarray], np.ndarray]:
    """Meta-World's scripted expert for ``task`` as ``obs -> action`` (needs the goal visible)."""
    from metaworld.policies import ENV_POLICY_MAP

    policy = ENV_POLICY_MAP[f"{check_task(task)}-v3"]()  # type: ignore[abstract]

    def act(obs: np.ndarray) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.asarray(policy.get_action(obs), dtype=np.float64)

    return act


# --- success predicates from the simulator state --------------------------------------------
# Each pair of tasks shares one scene, so a task's predicate can score the opposite task's env.


def _site(env: Any, name: str) -> np.ndarray:
    return np.asarray(env.data.site(name).xpos, dtype=np.float64)


def _body_pos(env: Any, name: str) -> np.ndarray:
    return np.asarray(env.model.body(name).pos, dtype=np.float64)


def _body_xpos(env: Any, name: str) -> np.ndarray:
    return np.asarray(env.data.body(name).xpos, dtype=np.float64)


def _window_open(u: Any) -> float:
    return abs(_site(u, "handleOpenStart")[0] - (_body_pos(u, "window")[0] + 0.2)) - 0.05


def _window_close(u: Any) -> float:
    return abs(_site(u, "handleCloseStart")[0] - _body_pos(u, "window")[0]) - 0.05


def _drawer_open(u: Any) -> float:
    handle = _body_xpos(u, "drawer_link") + np.array([0.0, -0.16, 0.0])
    target = _body_pos(u, "drawer") + np.array([0.0, -0.36, 0.09])
    return float(np.linalg.norm(handle - target)) - 0.03


def _drawer_close(u: Any) -> float:
    handle = _body_xpos(u, "drawer_link") + np.array([0.0, -0.16, 0.05])
    target = _body_pos(u, "drawer") + np.array([0.0, -0.16, 0.09])
    return float(np.linalg.norm(handle - target)) - 0.065


def _door_lock(u: Any) -> float:
    return abs(_site(u, "lockStartLock")[2] - (_body_xpos(u, "lock_link")[2] - 0.1)) - 0.02


def _door_unlock(u: Any) -> float:
    return abs(_site(u, "lockStartUnlock")[0] - (_body_xpos(u, "lock_link")[0] + 0.1)) - 0.02


def _faucet_open(u: Any) -> float:
    handle = _site(u, "handleStartOpen") + np.array([-0.04, 0.0, 0.02])
    target = _body_pos(u, "faucetBase") + np.array([0.175, 0.0, 0.125])
    return float(np.linalg.norm(handle - target)) - 0.07


def _faucet_close(u: Any) -> float:
    handle = _site(u, "handleStartClose") + np.array([0.0, 0.0, -0.01])
    target = _body_pos(u, "faucetBase") + np.array([-0.175, 0.0, 0.125])
    return float(np.linalg.norm(handle - target)) - 0.07


_MARGIN: dict[str, Callable[[Any], float]] = {
    "window-open": _window_open,
    "window-close": _window_close,
    "drawer-open": _drawer_open,
    "drawer-close": _drawer_close,
    "door-lock": _door_lock,
    "door-unlock": _door_unlock,
    "faucet-open": _faucet_open,
    "faucet-close": _faucet_close,
}


def task_success(task: str, env: gym.Env, info: dict[str, Any] | None = None) -> bool:
    """Whether ``task``'s success criterion holds in ``env``'s current state.

    The paper's tasks: a predicate of the scene, which works in the env of ``task`` or of its
    opposite (both share one scene). Every other task: Meta-World's ``info["success"]`` of the
    last step (``info`` required), which is the criterion of the env's own task.
    """
    name = check_task(task)
    if name in _MARGIN:
        return _MARGIN[name](env.unwrapped) <= 0.0
    if info is None or "success" not in info:
        raise BattleError(f"the success of {name!r} is Meta-World's info['success']: pass info")
    return bool(info["success"])


def tcp_center(env: gym.Env) -> np.ndarray:
    """The fingertip midpoint (tool-centre point) of the Sawyer gripper."""
    return np.asarray(env.unwrapped.tcp_center, dtype=np.float64)  # type: ignore[attr-defined]
