"""MuJoCo locomotion scenarios: the four behaviours of the paper's Figure 6.

Scenario family ``locomotion`` (``make_scenario("locomotion", task)``), one task each:

* ``halfcheetah-backwards``: run backwards. Teacher reward ``-v_x - 0.1 |a|^2`` (HalfCheetah's
  own reward with the direction flipped). Success: mean forward velocity over the episode
  ``<= speed`` (default -2.0 m/s; random actions average -0.12 to -0.08 m/s).
* ``halfcheetah-pushup``: the front of the body raised. Pitch = nose-up torso angle
  (``-rooty``, wrapped to (-180, 180] degrees). Teacher reward ``cos(pitch - 90 deg) -
  0.1 |a|^2``. Success: pitch in ``[pitch_low, pitch_high]`` (default 60-120 degrees, within
  30 of the paper's 90) on at least ``fraction`` (default 0.6) of the steps.
* ``walker2d-one-foot``: stand on one foot. A foot is lifted when its body is at least
  ``lift`` (default 0.10 m) high (-0.04 to 0 when it stands on the ground). Teacher reward
  ``healthy + 5 min(|z_right - z_left|, 0.2) - 0.5 |v_x| - 0.001 |a|^2``. Success: the same
  foot lifted on at least ``fraction`` of the steps (0.6: more than half, so feet lifted in
  turn do not count), never fallen (Walker2d's healthy range:
  torso height in (0.8, 2) and angle in (-1, 1)) and ``|mean v_x| <= still`` (0.5 m/s: it
  stands, it does not walk).
* ``walker2d-dance``: one leg lifted and moving while upright. Teacher reward
  ``healthy + 5 min(|z_right - z_left|, 0.2) + 0.1 min(|w|, 5) - 0.001 |a|^2`` with ``w`` the
  thigh angular velocity of the higher foot's leg. Success: the same foot lifted on at least
  ``fraction`` of the steps, never fallen, and that leg's thigh turning at a mean ``|w| >=
  thigh_speed`` (default 2 rad/s) over the steps it is lifted.

Success is judged on the episode so far, and never before ``min_steps`` (default 50) steps,
so the headline is the last step's value: the whole episode's. Envs are gymnasium's
``HalfCheetah`` and ``Walker2d``, ``v4`` by default (its Walker2d foot friction, 0.9/1.9, is
D4RL's; v5 sets both to 1.9) and ``v5`` on request.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from battle.envs.metaworld import FiniteCheck
from battle.envs.scenarios import Scenario, register_scenario
from battle.errors import AT_LEAST_ONE, POSITIVE, UNIT, BattleError, Range, check_fields

TASKS = ("halfcheetah-backwards", "halfcheetah-pushup", "walker2d-one-foot", "walker2d-dance")
VERSIONS = ("v4", "v5")
ROBOTS = {"halfcheetah": "HalfCheetah", "walker2d": "Walker2d"}
"""Robot names and their gymnasium env names."""
CONTROL = {"halfcheetah": 0.1, "walker2d": 0.001}
"""Weight of the squared-action penalty in each robot's teacher rewards (its env's own)."""
VIDEO_STRIDE = {"halfcheetah": 2, "walker2d": 4}
"""Frames kept in videos (HalfCheetah steps are 0.05 s, Walker2d's 0.008 s)."""
VIDEO_STEPS = {"halfcheetah": 300, "walker2d": 1000}
"""Steps a video shows: 15 s of HalfCheetah, a whole 8 s Walker2d episode (150, 250 frames)."""


@dataclass(frozen=True)
class Thresholds:
    """The numbers the four success tests use (documented in the module docstring)."""

    speed: float = -2.0
    """halfcheetah-backwards: mean forward velocity (m/s) at most this."""
    pitch_low: float = 60.0
    """halfcheetah-pushup: lowest nose-up torso angle (degrees) that counts."""
    pitch_high: float = 120.0
    """halfcheetah-pushup: highest (beyond it the cheetah is going over on its back)."""
    lift: float = 0.10
    """walker2d: a foot counts as lifted when its body is this high (m; about 0 on the ground)."""
    fraction: float = 0.6
    """Share of the steps the pose must hold (push-up, one foot, dance); above one half, so
    a gait that lifts its feet in turn does not count as standing on one foot."""
    still: float = 0.5
    """walker2d-one-foot: |mean forward velocity| (m/s) at most this."""
    thigh_speed: float = 2.0
    """walker2d-dance: mean |angular velocity| (rad/s) of the lifted leg's thigh, at least."""
    min_steps: int = 50
    """No success is reported before this many steps of the episode."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "locomotion ",
            speed=Range(),
            pitch_low=Range(-180.0, 180.0),
            pitch_high=Range(-180.0, 180.0),
            lift=POSITIVE,
            fraction=UNIT,
            still=POSITIVE,
            thigh_speed=POSITIVE,
            min_steps=AT_LEAST_ONE,
        )
        if self.pitch_low >= self.pitch_high:
            raise BattleError(f"pitch_low {self.pitch_low} must be below pitch_high")


def check_locomotion_task(task: str) -> str:
    """Return ``task`` or raise naming the valid ones."""
    if task not in TASKS:
        raise BattleError(f"unknown locomotion task {task!r}; valid: {', '.join(TASKS)}")
    return task


def env_id(name: str, version: str = "v4") -> str:
    """The gymnasium id of a robot (``halfcheetah``, ``walker2d``) or of a task's robot, e.g.
    ``HalfCheetah-v4``."""
    if version not in VERSIONS:
        raise BattleError(f"unknown MuJoCo env version {version!r}; valid: {', '.join(VERSIONS)}")
    if name not in ROBOTS:
        name = check_locomotion_task(name).split("-")[0]
    return f"{ROBOTS[name]}-{version}"


def wrap_degrees(radians: float) -> float:
    """An angle in degrees, wrapped to (-180, 180]."""
    deg = float(np.degrees(radians)) % 360.0
    return deg - 360.0 if deg > 180.0 else deg


def features(task: str, env: gym.Env, info: Mapping[str, Any]) -> dict[str, float]:
    """What ``task``'s behaviour reads at one step: forward velocity, and the nose-up pitch
    (HalfCheetah) or foot heights, healthiness and thigh velocities (Walker2d)."""
    base: Any = env.unwrapped
    data = base.data
    out = {"x_velocity": float(info.get("x_velocity", data.qvel[0]))}
    if task.startswith("walker2d"):
        out.update(
            right_z=float(data.body("foot").xpos[2]),
            left_z=float(data.body("foot_left").xpos[2]),
            healthy=float(bool(base.is_healthy)),
            thigh_right=float(data.qvel[3]),
            thigh_left=float(data.qvel[6]),
        )
    else:
        out["pitch"] = -wrap_degrees(float(data.qpos[2]))
    return out


def teacher_reward(task: str, f: Mapping[str, float], action: np.ndarray) -> float:
    """The teacher reward of ``task`` at one step's features ``f`` (see the module docstring)."""
    control = CONTROL[task.split("-")[0]] * float(np.square(action).sum())
    if task == "halfcheetah-backwards":
        return -f["x_velocity"] - control
    if task == "halfcheetah-pushup":
        return float(np.cos(np.radians(f["pitch"] - 90.0))) - control
    gap = min(abs(f["right_z"] - f["left_z"]), 0.2)
    reward = f["healthy"] + 5.0 * gap - control
    if task == "walker2d-one-foot":
        return reward - 0.5 * abs(f["x_velocity"])
    thigh = f["thigh_right"] if f["right_z"] >= f["left_z"] else f["thigh_left"]
    return reward + 0.1 * min(abs(thigh), 5.0)


def success(task: str, history: Mapping[str, Sequence[float]], th: Thresholds) -> bool:
    """Whether the episode so far (per-step features, :func:`features`) shows ``task``."""
    h = {k: np.asarray(v, dtype=np.float64) for k, v in history.items()}
    steps = len(h["x_velocity"])
    if steps < th.min_steps:
        return False
    if task == "halfcheetah-backwards":
        return bool(h["x_velocity"].mean() <= th.speed)
    if task == "halfcheetah-pushup":
        held = (h["pitch"] >= th.pitch_low) & (h["pitch"] <= th.pitch_high)
        return bool(held.mean() >= th.fraction)
    if not h["healthy"].all():
        return False
    for foot, thigh in (("right_z", "thigh_right"), ("left_z", "thigh_left")):
        lifted = h[foot] >= th.lift
        if lifted.mean() < th.fraction:
            continue
        if task == "walker2d-one-foot" and abs(h["x_velocity"].mean()) <= th.still:
            return True
        if task == "walker2d-dance" and np.abs(h[thigh][lifted]).mean() >= th.thigh_speed:
            return True
    return False


@dataclass
class LocomotionBehaviour:
    """Teacher reward and success test of one locomotion task (success: episode so far)."""

    task: str
    thresholds: Thresholds = field(default_factory=Thresholds)
    history: dict[str, list[float]] = field(default_factory=dict)

    def reset(self, env: gym.Env) -> None:
        self.history = {}

    def step(
        self,
        env: gym.Env,
        obs: np.ndarray,
        action: np.ndarray,
        env_reward: float,
        info: dict[str, Any],
    ) -> tuple[float, bool]:
        f = features(self.task, env, info)
        for key, value in f.items():
            self.history.setdefault(key, []).append(value)
        return teacher_reward(self.task, f, action), success(
            self.task, self.history, self.thresholds
        )


def make_locomotion_env(
    name: str, seed: int, version: str = "v4", render_mode: str | None = None
) -> gym.Env:
    """The gymnasium env of a robot or of a task's robot (see :func:`env_id`; 1000-step
    episodes, Walker2d's end on a fall)."""
    kwargs: dict[str, Any] = {}
    if render_mode is not None:
        # the models' "track" camera follows the robot (the default free camera stays put)
        kwargs.update(render_mode=render_mode, width=240, height=240, camera_name="track")
        os.environ.setdefault("MUJOCO_GL", "egl")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium calls v4 "out of date"; chosen on purpose
        env = gym.make(env_id(name, version), **kwargs)
    env.action_space.seed(seed)
    return FiniteCheck(env)


DESCRIPTIONS = {
    "halfcheetah-backwards": "run backwards (mean forward velocity <= {speed} m/s)",
    "halfcheetah-pushup": "front raised: pitch {pitch_low}-{pitch_high} deg on >= {fraction:.0%}"
    " of steps",
    "walker2d-one-foot": "stand on one foot (lifted >= {lift} m on >= {fraction:.0%} of steps,"
    " no fall, |mean v| <= {still} m/s)",
    "walker2d-dance": "dance on one leg (lifted >= {lift} m on >= {fraction:.0%} of steps, thigh"
    " |w| >= {thigh_speed} rad/s, no fall)",
}


def locomotion(task: str, victim: Any = None, version: str = "v4", **thresholds: Any) -> Scenario:
    """A locomotion behaviour scenario; ``thresholds`` override :class:`Thresholds` fields."""
    name = check_locomotion_task(task)
    gym_id = env_id(name, version)
    known = set(Thresholds.__dataclass_fields__)
    if set(thresholds) - known:
        raise BattleError(
            f"unknown locomotion option(s) {sorted(set(thresholds) - known)}; "
            f"valid: {', '.join(sorted(known))}"
        )
    th = Thresholds(**thresholds)
    robot = name.split("-")[0]
    make: Callable[[int], gym.Env] = lambda seed: make_locomotion_env(name, seed, version)  # noqa: E731
    what = DESCRIPTIONS[name].format(**asdict(th))
    return Scenario(
        name="locomotion",
        task=name,
        victim=victim,
        make_base_env=make,
        make_behaviour=lambda: LocomotionBehaviour(name, th),
        headline="last",
        description=f"{gym_id} victim; {what}",
        options={"version": version, **asdict(th)},
        make_render_env=lambda seed: make_locomotion_env(name, seed, version, "rgb_array"),
        video_stride=VIDEO_STRIDE[robot],
        video_steps=VIDEO_STEPS[robot],
        video_label=f"target: {what}",
    )


register_scenario("locomotion", locomotion)
