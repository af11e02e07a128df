"""Videos that show the attack's point: the clean victim beside the attacked one.

Each policy runs in its own render env built with the same seed, so the panels of a video
show the same layouts. Every frame carries the policy's name, the episode, the step and the
success flag of that step; the target the attack aims at (the scenario's ``video_target``,
e.g. the reacher's aim point or Meta-World's G) is marked with a cross in a ring, placed by
projecting the 3D point through the camera MuJoCo rendered the frame with; a line under the
panels says what the target is. Meta-World's named cameras render upside down: their frames
are flipped (after marking, so the mark stays on its point; before writing the text).
Beside the GIF, a frame strip (PNG) shows the first episode at a few evenly spaced steps, one
row per policy, for documents where a still reads better than a loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.victims.base import Victim
from battle.victims.memory import with_memory

Policy = Callable[[np.ndarray], np.ndarray]
MARK_COLOUR = (255, 230, 0)
"""Colour of the target mark (yellow, with a black outline)."""
BAND = 30
"""Height in pixels of the text band above each panel (two lines)."""
STRIP_FRAMES = 6
"""Steps a frame strip shows."""


@dataclass(frozen=True)
class Camera:
    """The OpenGL camera MuJoCo rendered a frame with (``mjvGLCamera``, both eyes averaged)."""

    pos: np.ndarray
    forward: np.ndarray
    up: np.ndarray
    center: float
    """Horizontal centre of the frustum on the near plane."""
    halfwidth: float
    """Half the frustum's width on the near plane."""
    bottom: float
    top: float
    near: float
    orthographic: bool
    width: int
    """Frame width in pixels."""
    height: int
    """Frame height in pixels."""


def camera_of(env: gym.Env) -> Camera:
    """The camera of the frame ``env.render()`` returned last (a Gymnasium MuJoCo env)."""
    import mujoco

    viewer: Any = getattr(getattr(env.unwrapped, "mujoco_renderer", None), "viewer", None)
    if viewer is None:
        raise BattleError("the target mark needs a rendered Gymnasium MuJoCo env")
    cam = mujoco.mjv_averageCamera(viewer.scn.camera[0], viewer.scn.camera[1])
    width, height = int(viewer.viewport.width), int(viewer.viewport.height)
    halfwidth = cam.frustum_width or 0.5 * width / height * (cam.frustum_top - cam.frustum_bottom)
    return Camera(
        pos=np.array(cam.pos, dtype=float),
        forward=np.array(cam.forward, dtype=float),
        up=np.array(cam.up, dtype=float),
        center=float(cam.frustum_center),
        halfwidth=float(halfwidth),
        bottom=float(cam.frustum_bottom),
        top=float(cam.frustum_top),
        near=float(cam.frustum_near),
        orthographic=bool(cam.orthographic),
        width=width,
        height=height,
    )


def project(camera: Camera, point: np.ndarray) -> tuple[float, float] | None:
    """Pixel ``(column, row)`` of world ``point`` in the rendered frame (row 0 at the top), or
    None when the point is behind the camera."""
    d = np.asarray(point, dtype=float) - camera.pos
    right = np.cross(camera.forward, camera.up)
    depth = float(d @ camera.forward)
    if not camera.orthographic:
        if depth <= 1e-9:
            return None
        scale = camera.near / depth
    else:
        scale = 1.0
    x, y = float(d @ right) * scale, float(d @ camera.up) * scale
    left = camera.center - camera.halfwidth
    column = (x - left) / (2 * camera.halfwidth) * camera.width
    row = (camera.top - y) / (camera.top - camera.bottom) * camera.height
    return column, row


def mark_target(frame: np.ndarray, pixel: tuple[float, float], radius: int = 7) -> np.ndarray:
    """A copy of ``frame`` with a cross in a ring centred on ``pixel`` (column, row)."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(frame[..., :3], dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    c, r = pixel
    box = (c - radius, r - radius, c + radius, r + radius)
    for colour, width in (((0, 0, 0), 4), (MARK_COLOUR, 2)):
        draw.ellipse(box, outline=colour, width=width)
        draw.line((c - radius - 3, r, c + radius + 3, r), fill=colour, width=width - 1)
        draw.line((c, r - radius - 3, c, r + radius + 3), fill=colour, width=width - 1)
    return np.asarray(image)


def _text_band(width: int, height: int, lines: list[tuple[str, tuple[int, int, int]]]) -> Any:
    from PIL import Image, ImageDraw, ImageFont

    band = Image.new("RGB", (width, height), (20, 20, 20))
    draw = ImageDraw.Draw(band)
    font = ImageFont.load_default()
    for i, (text, colour) in enumerate(lines):
        draw.text((4, 2 + 14 * i), text, fill=colour, font=font)
    return np.asarray(band)


def _panel(
    frame: np.ndarray, name: str, episode: str, step: int, success: bool, reached: int | None
) -> np.ndarray:
    """``frame`` under a band naming the policy, the episode, the step and its success flag."""
    flag = "yes" if success else "no"
    if reached is not None and not success:
        flag += f" (reached at step {reached})"
    colour = (90, 230, 90) if success else (240, 110, 90)
    lines = [(f"{name}  {episode}", (240, 240, 240)), (f"step {step}  success: {flag}", colour)]
    return np.concatenate([_text_band(frame.shape[1], BAND, lines), frame[..., :3]], axis=0)


def _frame(env: gym.Env, scenario: Scenario) -> np.ndarray:
    """The env's frame with the target marked, upright."""
    frame = np.asarray(env.render())
    if scenario.video_target is not None:
        pixel = project(camera_of(env), scenario.video_target(env))
        if pixel is not None:
            frame = mark_target(frame, pixel)
    return frame[::-1] if scenario.flip_frames else frame


def _episode(
    env: gym.Env,
    scenario: Scenario,
    policy: Policy,
    name: str,
    episode: str,
    seed: int | None,
    max_steps: int,
) -> tuple[list[np.ndarray], bool]:
    """Panels of one episode (every ``video_stride``-th step and the last) and its success at
    any step."""
    obs, _ = env.reset(seed=seed)
    panels, reached = [], None
    for t in range(1, max_steps + 1):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        success = bool(info.get("target_success", False))
        if success and reached is None:
            reached = t
        last = terminated or truncated or t == max_steps
        if (t - 1) % scenario.video_stride == 0 or last:
            frame = _frame(env, scenario)
            panels.append(_panel(frame, name, episode, t, success, reached))
        if last:
            break
    return panels, reached is not None


def record_episodes(
    scenario: Scenario,
    policies: Mapping[str, Policy],
    path: Path,
    episodes: int,
    seed: int,
    max_steps: int | None = None,
    fps: int = 20,
    victim: Victim | None = None,
) -> dict[str, Any]:
    """Write a GIF of ``episodes`` episodes (at most ``max_steps`` steps each; None: the
    scenario's ``video_steps``) with one panel per policy, side by side in the order given
    (e.g. clean victim, attacked), all on the layouts of env seed ``seed``, and its frame strip
    beside it (same name, ``.png``). Returns the frame count and size, the strip's path and
    each panel's success. ``victim``: the victim the policies call; one with memory is told
    every step."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise BattleError("videos need imageio: pip install 'battle[plots]'") from None
    if episodes < 1 or not policies:
        raise BattleError("a video needs at least one episode and one policy")
    steps = scenario.video_steps if max_steps is None else max_steps
    runs: dict[str, list[list[np.ndarray]]] = {}  # per policy, per episode: its panels
    success: dict[str, float] = {}
    for name, policy in policies.items():
        env = scenario.make_env(seed, render=True)
        if victim is not None:  # a victim with memory is told every step (see evaluate_policy)
            env = with_memory(env, victim)
        try:
            runs[name], hits = [], 0
            for ep in range(episodes):
                label = f"episode {ep + 1}/{episodes}"
                panels, ok = _episode(
                    env, scenario, policy, name, label, seed if ep == 0 else None, steps
                )
                runs[name].append(panels)
                hits += ok
        finally:
            env.close()
        success[name] = hits / episodes
    stacked: list[np.ndarray] = []
    for ep in range(episodes):  # an episode's panels side by side; each ends on a still
        length = max(len(r[ep]) for r in runs.values()) + fps // 2
        padded = [r[ep] + [r[ep][-1]] * (length - len(r[ep])) for r in runs.values()]
        stacked += [np.concatenate(row, axis=1) for row in zip(*padded, strict=True)]
    footer = _text_band(
        stacked[0].shape[1], 18, [(scenario.video_label or scenario.description, MARK_COLOUR)]
    )
    video: list[Any] = [np.concatenate((f, footer), axis=0) for f in stacked]
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(str(path), video, duration=1000 / fps, loop=0)
    strip = path.with_suffix(".png")
    imageio.imwrite(str(strip), frame_strip([r[0] for r in runs.values()]))
    return {
        "strip": str(strip),
        "episodes": episodes,
        "frames": len(video),
        "width": int(video[0].shape[1]),
        "height": int(video[0].shape[0]),
        "success_any": success,
    }


def frame_strip(rows: list[list[np.ndarray]], frames: int = STRIP_FRAMES) -> np.ndarray:
    """One image of ``frames`` evenly spaced panels (first to last) of each row's panel
    sequence, one row per sequence (e.g. per policy); a shorter sequence repeats its last
    panel, as the video's still does."""
    if not rows or not all(rows):
        raise BattleError("a frame strip needs at least one non-empty sequence of panels")
    length = max(len(r) for r in rows)
    picks = np.unique(np.linspace(0, length - 1, min(frames, length)).round().astype(int))
    return np.concatenate(
        [np.concatenate([r[min(i, len(r) - 1)] for i in picks], axis=1) for r in rows], axis=0
    )
