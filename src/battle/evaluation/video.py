"""Videos of episodes (imageio). Meta-World's named cameras render upside down: flipped here."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from battle.errors import BattleError


def record_episodes(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    path: Path,
    episodes: int,
    seed: int,
    max_steps: int = 150,
    every: int = 3,
    fps: int = 20,
    flip: bool = False,
) -> dict[str, float]:
    """Write ``episodes`` episodes (every ``every``-th frame, at most ``max_steps`` steps each)."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise BattleError("videos need imageio: pip install 'battle[plots]'") from None
    frames: list[Any] = []
    successes = 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        ok = False
        for t in range(max_steps):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            ok = ok or bool(info.get("target_success", False))
            if t % every == 0:
                frame = np.asarray(env.render())
                frames.append(frame[::-1] if flip else frame)
            if terminated or truncated:
                break
        successes += ok
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(str(path), list(frames), duration=1000 / fps, loop=0)
    env.close()
    return {
        "episodes": float(episodes),
        "success_any": successes / episodes,
        "frames": float(len(frames)),
    }
