"""Clips of queried segments, rendered from their simulator states when the page needs them.

One clip is a *sprite strip*: a segment's frames stacked top to bottom in one JPEG
(``RUN/labeller/clips/q<id>-<side>.jpg``), which the page plays by drawing one frame after the
other, both sides on one clock. Frames come from the scenario's render env put in each
recorded state (:func:`~battle.labeller.teacher.set_sim_state`), at ``size`` pixels square,
every ``scenario.video_stride``-th step, without shadows or reflections, the target
marked and Meta-World's upside-down frames turned upright (as in
:mod:`battle.evaluation.video`). A clip is written once (to a temporary name, then renamed)
and served from the run folder afterwards.
"""

from __future__ import annotations

import io
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

from battle.envs.scenarios import Scenario, make_scenario
from battle.errors import BattleError
from battle.evaluation.video import _frame
from battle.labeller.queue import HumanQueue
from battle.labeller.teacher import set_sim_state

CLIP_DIR = Path("labeller") / "clips"
"""Where clips live, inside the run folder."""


def scenario_of(meta: dict[str, Any]) -> Scenario:
    """The scenario a run's queue names (what :meth:`HumanTeacher.attach` recorded)."""
    try:
        return make_scenario(meta["scenario"], meta["task"], **meta.get("options", {}))
    except KeyError:
        raise BattleError(
            "the label store names no scenario: no human-taught run wrote it"
        ) from None


def _plain_scene(env: Any) -> None:
    """No shadows, reflections or skybox: frames render about 6x faster in software OpenGL
    (``benchmarks/labeller/latency.md``) and show the same arm and objects."""
    import mujoco

    viewer = getattr(getattr(env.unwrapped, "mujoco_renderer", None), "viewer", None)
    if viewer is not None:
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            viewer.scn.flags[flag] = 0


class ClipRenderer:
    """Renders and caches the clips of a run's queued queries (one render env, one lock)."""

    def __init__(self, run_dir: Path, queue: HumanQueue, size: int = 160) -> None:
        self.folder = run_dir / CLIP_DIR
        self.queue, self.size = queue, size
        self._env: Any = None
        self._scenario: Scenario | None = None
        self._lock = threading.Lock()

    def path(self, query: int, side: int) -> Path:
        """The clip file of side ``side`` (0: σ⁰, 1: σ¹) of ``query`` (ints only: no path from
        a request reaches the file system)."""
        return self.folder / f"q{int(query)}-{int(side)}.jpg"

    def warm_up(self) -> None:
        """Build the render env now (seconds), before a person waits for a clip."""
        with self._lock:
            self._render_env()

    def ready(self, query: int) -> bool:
        return self.path(query, 0).is_file() and self.path(query, 1).is_file()

    def ensure(self, query: int) -> bool:
        """Render ``query``'s clips unless cached; False when it has no simulator states."""
        with self._lock:
            if self.ready(query):
                return True
            states = self.queue.states_of(query)
            if states is None:
                return False
            self.folder.mkdir(parents=True, exist_ok=True)
            for side, seg in enumerate(states):
                self._write(self.path(query, side), self._frames(seg))
            return True

    def _render_env(self) -> tuple[Any, Scenario]:
        if self._env is None:
            scenario = scenario_of(self.queue.meta())
            env = scenario.make_env(0, render=True)
            env.reset(seed=0)
            renderer = getattr(env.unwrapped, "mujoco_renderer", None)
            if renderer is not None and getattr(renderer, "viewer", None) is None:
                renderer.width = renderer.height = self.size
            env.render()
            _plain_scene(env)
            env.render()  # the first frame after a change of flags is slow: not the labeller's
            self._env, self._scenario = env, scenario
        assert self._scenario is not None
        return self._env, self._scenario

    def _frames(self, states: np.ndarray) -> list[np.ndarray]:
        env, scenario = self._render_env()
        stride = max(1, scenario.video_stride)
        frames = []
        for state in states[::stride]:
            set_sim_state(env, state)
            frames.append(np.ascontiguousarray(_frame(env, scenario)[..., :3], dtype=np.uint8))
        return frames

    def _write(self, path: Path, frames: list[np.ndarray]) -> None:
        from PIL import Image

        strip = Image.fromarray(np.concatenate(frames, axis=0))
        if strip.width != self.size:
            height = round(strip.height * self.size / strip.width)
            strip = strip.resize((self.size, height))
        buffer = io.BytesIO()
        strip.save(buffer, format="JPEG", quality=85)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(buffer.getvalue())
        os.replace(tmp, path)

    def frames_in(self, query: int) -> int:
        """Frames in ``query``'s clips (from the strip's height; both sides have as many)."""
        from PIL import Image

        with Image.open(self.path(query, 0)) as image:
            return max(1, image.height // image.width)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
