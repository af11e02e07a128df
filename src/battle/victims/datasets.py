"""Offline datasets in Minari's on-disk format: roll a policy out, load trajectories back.

:func:`collect_dataset` runs a policy (any ``obs -> action`` function: a battle victim's
``act``, a SAC agent's) in a gymnasium env and writes the episodes, with Minari's own storage
class, to a local folder laid out as a Minari dataset (``<folder>/data/metadata.json`` and
``<folder>/data/main_data.hdf5``; nothing is downloaded). ``minari.DataCollector`` is not
used: its step recording needs jax (``minari[create]``), a second array stack for one
``tree_map``. :func:`load_trajectories` reads such a folder (also one of Minari's own
datasets that a user has locally) and computes each step's return-to-go when loading, so
the stored data stay Minari's plain transitions.

Needs the ``dt`` extra (``pip install 'battle[dt]'``: minari and h5py).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from battle.errors import BattleError

Policy = Callable[[np.ndarray], np.ndarray]

D4RL_SCORES = {
    "HalfCheetah": (-280.178953, 12135.0),
    "Walker2d": (1.629008, 4592.3),
}
"""D4RL's (random, expert) reference returns per env family; recorded in the dataset's
metadata as ``ref_min_score``/``ref_max_score`` so Minari's normalised score is D4RL's."""

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")
"""Datasets every Minari episode holds (and :func:`load_trajectories` checks)."""


@dataclass(frozen=True)
class Trajectory:
    """One episode, with its returns-to-go."""

    observations: np.ndarray
    """``(T, obs_dim)`` float32 states the policy acted on (Minari's final state dropped)."""
    actions: np.ndarray
    """``(T, act_dim)`` float32 actions taken."""
    rewards: np.ndarray
    """``(T,)`` float32 rewards received."""
    returns_to_go: np.ndarray
    """``(T,)`` float32 ``sum_{k >= t} rewards[k]`` (undiscounted, as the Decision
    Transformer uses them)."""
    terminated: bool
    """The episode ended in a terminal state (e.g. the walker fell), not by a time limit."""

    def __len__(self) -> int:
        return len(self.rewards)


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """Undiscounted reward still to come from each step: ``rtg[t] = sum_{k>=t} r[k]``."""
    r = np.asarray(rewards, dtype=np.float64)
    return np.cumsum(r[::-1])[::-1].astype(np.float32)


def _minari() -> Any:
    try:
        import minari
        from minari.data_collector import EpisodeBuffer  # noqa: F401
        from minari.dataset.minari_storage import MinariStorage  # noqa: F401
    except ImportError:
        raise BattleError("datasets need minari and h5py: pip install 'battle[dt]'") from None
    return minari


def _rollout(
    env: gym.Env,
    policy: Policy,
    seed: int,
    noise: float,
    rng: np.random.Generator,
    max_steps: int | None,
    index: int,
) -> Any:
    """One episode as Minari's ``EpisodeBuffer`` (observations include the final state)."""
    from minari.data_collector import EpisodeBuffer

    space: Any = env.action_space
    obs, _ = env.reset(seed=seed)
    observations, actions = [obs], []
    rewards: list[float] = []
    terms: list[bool] = []
    truncs: list[bool] = []
    while True:
        action = np.asarray(policy(obs), dtype=np.float64)
        if noise > 0:
            action = action + rng.normal(0.0, noise, size=action.shape)
        action = np.clip(action, space.low, space.high).astype(space.dtype)
        obs, reward, terminated, truncated, _ = env.step(action)
        truncated = truncated or (max_steps is not None and len(rewards) + 1 >= max_steps)
        observations.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        terms.append(bool(terminated))
        truncs.append(bool(truncated) and not terminated)
        if terminated or truncated:
            break
    return EpisodeBuffer(
        id=index,
        seed=seed,
        observations=np.asarray(observations),
        actions=np.asarray(actions),
        rewards=np.asarray(rewards),
        terminations=np.asarray(terms),
        truncations=np.asarray(truncs),
    )


def collect_dataset(
    env: gym.Env,
    policy: Policy,
    folder: Path,
    episodes: int,
    seed: int = 0,
    action_noise: float = 0.0,
    max_steps: int | None = None,
    dataset_id: str = "battle-rollouts-v0",
    algorithm: str = "battle policy",
    description: str = "",
) -> Path:
    """Roll ``policy`` out for ``episodes`` episodes in ``env`` into a Minari dataset at
    ``folder`` (which must not exist yet); returns ``folder``.

    Episode ``i`` resets with seed ``seed + i``. ``action_noise``: std of Gaussian noise
    added to each action (then clipped to the action space), for more varied data than the
    policy's own. ``max_steps`` cuts episodes short (recorded as truncated). The env is not
    closed. Written with Minari's own storage class, so Minari reads the folder back.
    """
    _minari()
    from minari.dataset.minari_storage import MinariStorage

    folder = Path(folder)
    if folder.exists():
        raise BattleError(f"{folder} exists; choose a new folder for the dataset")
    if episodes < 1:
        raise BattleError(f"episodes must be >= 1, got {episodes}")
    if not action_noise >= 0:
        raise BattleError(f"action_noise must be >= 0, got {action_noise}")
    if not isinstance(env.action_space, gym.spaces.Box):
        raise BattleError(f"datasets need a Box action space, got {env.action_space}")
    rng = np.random.default_rng(seed)
    family = env.spec.id.split("-")[0] if env.spec is not None else ""
    scores = D4RL_SCORES.get(family)
    folder.parent.mkdir(parents=True, exist_ok=True)
    # absolute: Minari joins its data path with a file name built from it, so a relative
    # path would be doubled
    work = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent.absolute()))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            storage = MinariStorage.new(
                work / "data", env.observation_space, env.action_space, env.spec
            )
            for ep in range(episodes):
                buffer = _rollout(env, policy, seed + ep, action_noise, rng, max_steps, ep)
                storage.update_episodes([buffer])
            metadata: dict[str, Any] = {
                "dataset_id": dataset_id,
                "algorithm_name": algorithm,
                "author": {"battle"},
                "description": description or f"{episodes} episodes of {algorithm}",
                "minari_version": _minari().__version__,
            }
            if scores is not None:
                metadata.update(ref_min_score=scores[0], ref_max_score=scores[1])
            storage.update_metadata(metadata)
        os.replace(work, folder)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return folder


def _data_dir(folder: Path) -> Path:
    """The folder holding ``metadata.json``: ``folder/data`` (Minari's layout) or ``folder``."""
    for candidate in (folder / "data", folder):
        if (candidate / "metadata.json").is_file():
            return candidate
    raise BattleError(f"{folder} is not a Minari dataset (no data/metadata.json)")


def _check_hdf5(data: Path) -> None:
    """Name the first missing key of an HDF5 Minari dataset before Minari trips over it."""
    import h5py

    path = data / "main_data.hdf5"
    if not path.is_file():
        raise BattleError(f"{data} has no main_data.hdf5")
    try:
        with h5py.File(path, "r") as file:
            if not len(file):
                raise BattleError(f"{path} holds no episodes")
            for name, group in file.items():
                missing = [k for k in REQUIRED_KEYS if k not in group]
                if missing:
                    raise BattleError(f"{path}: {name} has no {', '.join(missing)}")
    except OSError as exc:
        raise BattleError(f"{path} is not a readable HDF5 file: {exc}") from None


def _trajectory(ep: Any, index: int, obs_dim: int, act_dim: int) -> Trajectory:
    obs = np.asarray(ep.observations, dtype=np.float32)
    act = np.asarray(ep.actions, dtype=np.float32)
    rew = np.asarray(ep.rewards, dtype=np.float32)
    steps = len(rew)
    where = f"episode {index}"
    if rew.ndim != 1 or steps < 1:
        raise BattleError(f"{where}: rewards have shape {rew.shape}, expected (T,) with T >= 1")
    if obs.shape != (steps + 1, obs_dim):
        raise BattleError(
            f"{where}: observations have shape {obs.shape}, expected {(steps + 1, obs_dim)}"
        )
    if act.shape != (steps, act_dim):
        raise BattleError(f"{where}: actions have shape {act.shape}, expected {(steps, act_dim)}")
    if not (np.isfinite(obs).all() and np.isfinite(act).all() and np.isfinite(rew).all()):
        raise BattleError(f"{where} holds non-finite values")
    return Trajectory(
        observations=obs[:-1],
        actions=act,
        rewards=rew,
        returns_to_go=returns_to_go(rew),
        terminated=bool(np.asarray(ep.terminations)[-1]),
    )


def load_trajectories(folder: Path) -> list[Trajectory]:
    """The episodes of a Minari dataset folder, each with its returns-to-go."""
    minari = _minari()
    folder = Path(folder)
    data = _data_dir(folder)
    try:
        metadata = minari.dataset.minari_storage.MinariStorage.read_raw_metadata(data)
        if metadata.get("data_format", "hdf5") == "hdf5":
            _check_hdf5(data)
        dataset = minari.MinariDataset(data)
        obs_space, act_space = dataset.observation_space, dataset.action_space
        if not (isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)):
            raise BattleError(f"{folder}: needs Box observation and action spaces")
        obs_dim = int(np.prod(obs_space.shape))
        act_dim = int(np.prod(act_space.shape))
        return [
            _trajectory(ep, i, obs_dim, act_dim) for i, ep in enumerate(dataset.iterate_episodes())
        ]
    except (KeyError, ValueError, AssertionError, OSError) as exc:
        raise BattleError(f"{folder} cannot be read as a Minari dataset: {exc}") from None


def dataset_env_id(folder: Path) -> str | None:
    """The gymnasium id of the env a dataset folder records (None: it records none)."""
    import json

    spec = (
        _minari()
        .dataset.minari_storage.MinariStorage.read_raw_metadata(_data_dir(Path(folder)))
        .get("env_spec")
    )
    if not isinstance(spec, str):
        return None
    try:
        env = json.loads(spec).get("id")
    except json.JSONDecodeError:
        return None
    return env if isinstance(env, str) else None


def state_stats(trajectories: list[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (plus 1e-6) of all states, the Decision Transformer's normalisation."""
    if not trajectories:
        raise BattleError("no trajectories")
    states = np.concatenate([t.observations for t in trajectories]).astype(np.float64)
    return states.mean(0).astype(np.float32), (states.std(0) + 1e-6).astype(np.float32)
