"""Recent episodes and the random segments cut from them (PEBBLE's query pool).

A *segment* is ``length`` consecutive steps ``(s_t, a_t, r_t)`` of one episode, where ``r`` is
the scripted teacher's reward (kept only so a scripted teacher can label; the reward model
never sees it). Segments are named by ``"<episode>:<start>"``: the episode's running number
since the store was created and the first step's index within the episode.

Cutting is batched: the stored episodes are flattened once and every segment is one row of a
``(n, length)`` index array, so no Python code runs per segment or per pair.

Simulator states (optional): with a ``state_source`` set, :meth:`EpisodeStore.add` also keeps
the simulator state of each step (whatever the source returns for the step's observation, e.g.
MuJoCo's qpos/qvel), saved and restored with the episodes, so a person's teacher can render
just the queried segments (:meth:`EpisodeStore.segment_states`). Without one nothing changes.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file

from battle.errors import BattleError
from battle.utils.checkpoint import save_arrays


class Segments(NamedTuple):
    """``n`` segments of ``k`` steps each."""

    obs: np.ndarray
    """(n, k, obs_dim) float32 states."""
    act: np.ndarray
    """(n, k, act_dim) float32 actions."""
    rew: np.ndarray
    """(n, k) float64 teacher rewards."""
    ids: np.ndarray
    """(n, 2) int64 ``(episode number, start step)``."""

    def take(self, index: np.ndarray) -> Segments:
        """The segments at ``index`` (any numpy index)."""
        return Segments(self.obs[index], self.act[index], self.rew[index], self.ids[index])


@dataclass(frozen=True)
class SegmentPairs:
    """``n`` queries ``(σ⁰, σ¹)``; a label is the probability that σ¹ is preferred."""

    first: Segments
    """σ⁰ of every pair."""
    second: Segments
    """σ¹ of every pair."""

    def __len__(self) -> int:
        return int(self.first.ids.shape[0])

    def take(self, index: np.ndarray) -> SegmentPairs:
        """The pairs at ``index``."""
        return SegmentPairs(self.first.take(index), self.second.take(index))

    def id_strings(self) -> tuple[list[str], list[str]]:
        """Segment names ``"episode:start"`` of σ⁰ and σ¹."""
        return segment_names(self.first.ids), segment_names(self.second.ids)


def segment_names(ids: np.ndarray) -> list[str]:
    """``"episode:start"`` for each row of an ``(n, 2)`` id array."""
    return [f"{int(e)}:{int(s)}" for e, s in ids]


def parse_segment_name(name: object) -> tuple[int, int]:
    """``"12:340" -> (12, 340)``; raises ``ValueError`` for anything else."""
    if not isinstance(name, str):
        raise ValueError(f"segment id must be a string 'episode:start', got {name!r}")
    parts = name.split(":")
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise ValueError(f"segment id must look like 'episode:start', got {name!r}")
    return int(parts[0]), int(parts[1])


class EpisodeStore:
    """FIFO of the last ``max_episodes`` completed episodes (PEBBLE keeps 100).

    ``add`` is called once per environment step; ``done`` closes the episode (termination,
    truncation or a shortened episode alike). Only completed episodes are cut from.
    """

    def __init__(self, obs_dim: int, act_dim: int, max_episodes: int = 100) -> None:
        if max_episodes < 1:
            raise BattleError(f"max_episodes must be >= 1, got {max_episodes}")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.episodes: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=max_episodes
        )
        self.completed = 0
        """Episodes completed since creation (the next episode's number)."""
        self._obs: list[np.ndarray] = []
        self._act: list[np.ndarray] = []
        self._rew: list[float] = []
        self._flat: tuple[np.ndarray, ...] | None = None
        self.state_source: Callable[[np.ndarray], np.ndarray | None] | None = None
        """``obs -> simulator state`` of the step that observed ``obs`` (None: keep none)."""
        self.states: dict[int, np.ndarray] = {}
        """Per stored episode number, its ``(T, state_dim)`` simulator states (if recorded)."""
        self._state: list[np.ndarray | None] = []

    def add(self, obs: np.ndarray, act: np.ndarray, reward: float, done: bool) -> None:
        """Append one step to the running episode; ``done`` stores the episode."""
        self._obs.append(np.asarray(obs, dtype=np.float32).reshape(self.obs_dim))
        self._act.append(np.asarray(act, dtype=np.float32).reshape(self.act_dim))
        self._rew.append(float(reward))
        if self.state_source is not None:
            state = self.state_source(obs)
            self._state.append(None if state is None else np.asarray(state, np.float64).ravel())
        if done:
            self.episodes.append(
                (
                    self.completed,
                    np.stack(self._obs),
                    np.stack(self._act),
                    np.asarray(self._rew, dtype=np.float64),
                )
            )
            self._keep_states(len(self._rew))
            self.completed += 1
            self._obs, self._act, self._rew = [], [], []
            self._flat = None

    def _keep_states(self, steps: int) -> None:
        """File the running episode's states (only when every step has one of one size)."""
        states, self._state = self._state, []
        kept = {ep[0] for ep in self.episodes}
        self.states = {n: s for n, s in self.states.items() if n in kept}
        if len(states) == steps and all(s is not None for s in states):
            if len({s.shape for s in states if s is not None}) == 1:
                self.states[self.completed] = np.stack([s for s in states if s is not None])

    def segment_states(self, ids: np.ndarray, length: int) -> np.ndarray | None:
        """``(n, length, state_dim)`` simulator states of the segments ``ids`` (rows
        ``(episode, start)``), or None when any of them was not recorded."""
        rows = []
        for number, start in np.asarray(ids, dtype=np.int64).reshape(-1, 2):
            states = self.states.get(int(number))
            if states is None or start + length > len(states):
                return None
            rows.append(states[start : start + length])
        if not rows or len({r.shape[1] for r in rows}) != 1:
            return None
        return np.stack(rows)

    def __len__(self) -> int:
        return len(self.episodes)

    def returns(self) -> np.ndarray:
        """Summed teacher reward of each stored episode, oldest first."""
        return np.asarray([ep[3].sum() for ep in self.episodes], dtype=np.float64)

    def lengths(self) -> np.ndarray:
        """Length of each stored episode, oldest first."""
        return np.asarray([len(ep[3]) for ep in self.episodes], dtype=np.int64)

    def _flatten(self) -> tuple[np.ndarray, ...]:
        if self._flat is None:
            lengths = self.lengths()
            offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            numbers = np.asarray([ep[0] for ep in self.episodes], dtype=np.int64)
            self._flat = (
                np.concatenate([ep[1] for ep in self.episodes]),
                np.concatenate([ep[2] for ep in self.episodes]),
                np.concatenate([ep[3] for ep in self.episodes]),
                offsets,
                lengths,
                numbers,
            )
        return self._flat

    def can_cut(self, length: int) -> bool:
        """Whether some stored episode has at least ``length`` steps."""
        return any(len(ep[3]) >= length for ep in self.episodes)

    def save(self, path: Path) -> None:
        """Write the stored episodes (not the running one) as safetensors."""
        if not self.episodes:
            arrays = {"numbers": np.zeros(0, np.int64), "lengths": np.zeros(0, np.int64)}
        else:
            obs, act, rew, _, lengths, numbers = self._flatten()
            arrays = {"obs": obs, "act": act, "rew": rew, "lengths": lengths, "numbers": numbers}
            states = [self.states.get(int(n)) for n in numbers]
            if (
                all(s is not None for s in states)
                and len({s.shape[1] for s in states if s is not None}) == 1
            ):
                arrays["states"] = np.concatenate([s for s in states if s is not None])
        save_arrays(path, {k: np.ascontiguousarray(v) for k, v in arrays.items()})

    def load(self, path: Path) -> None:
        """Replace the stored episodes with those :meth:`save` wrote."""
        try:
            data = load_file(str(path))
        except (OSError, ValueError, SafetensorError) as exc:
            raise BattleError(f"cannot read episode store {path}: {exc}") from None
        self.episodes.clear()
        self.states = {}
        self._flat = None
        if data["lengths"].size == 0:
            return
        bounds = np.cumsum(data["lengths"])[:-1]
        parts = [np.split(data[key], bounds) for key in ("obs", "act", "rew")]
        for number, obs, act, rew in zip(data["numbers"], *parts, strict=True):
            if obs.shape[1:] != (self.obs_dim,) or act.shape[1:] != (self.act_dim,):
                raise BattleError(f"episode store {path} does not fit this env's shapes")
            self.episodes.append((int(number), obs, act, rew))
        if "states" in data:
            for number, states in zip(
                data["numbers"], np.split(data["states"], bounds), strict=True
            ):
                self.states[int(number)] = states
        self.completed = max(self.completed, int(data["numbers"].max()) + 1)

    def cut(self, n: int, length: int, rng: np.random.Generator) -> Segments:
        """``n`` segments, each from a uniformly drawn episode at a uniformly drawn start."""
        if length < 1:
            raise BattleError(f"segment length must be >= 1, got {length}")
        if not self.episodes:
            raise BattleError("no completed episode to cut segments from yet")
        obs, act, rew, offsets, lengths, numbers = self._flatten()
        eligible = np.flatnonzero(lengths >= length)
        if eligible.size == 0:
            raise BattleError(
                f"no stored episode has >= {length} steps (longest {int(lengths.max())}); "
                "shorten the segment or lengthen the episodes"
            )
        ep = eligible[rng.integers(0, eligible.size, size=n)]
        start = rng.integers(0, lengths[ep] - length + 1)
        index = (offsets[ep] + start)[:, None] + np.arange(length)[None, :]
        ids = np.stack([numbers[ep], start], axis=1).astype(np.int64)
        return Segments(obs[index], act[index], rew[index], ids)

    def cut_pairs(
        self, n: int, length: int, rng: np.random.Generator, max_tries: int = 10
    ) -> SegmentPairs:
        """Up to ``n`` distinct pairs of distinct segments (fewer only if the pool is tiny).

        Pairs are drawn in batches; a pair equal to an earlier one (in either order) or made
        of one segment twice is dropped and replaced, for at most ``max_tries`` batches.
        """
        kept: SegmentPairs | None = None
        for _ in range(max_tries):
            missing = n if kept is None else n - len(kept)
            if missing <= 0:
                break
            draw = SegmentPairs(self.cut(missing, length, rng), self.cut(missing, length, rng))
            kept = draw if kept is None else _concat_pairs(kept, draw)
            kept = kept.take(_unique_pair_rows(kept))
        assert kept is not None
        return kept.take(np.arange(min(n, len(kept))))


def _pair_keys(pairs: SegmentPairs) -> np.ndarray:
    a, b = pairs.first.ids, pairs.second.ids
    swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
    lo = np.where(swap[:, None], b, a)
    hi = np.where(swap[:, None], a, b)
    return np.concatenate([lo, hi], axis=1)


def _unique_pair_rows(pairs: SegmentPairs) -> np.ndarray:
    """Indices of the first occurrence of each unordered pair, without self-pairs, in order."""
    keys = _pair_keys(pairs)
    _, first = np.unique(keys, axis=0, return_index=True)
    first = np.sort(first)
    distinct = np.any(keys[first, :2] != keys[first, 2:], axis=1)
    return first[distinct]


def _concat_pairs(a: SegmentPairs, b: SegmentPairs) -> SegmentPairs:
    def cat(x: Segments, y: Segments) -> Segments:
        return Segments(*(np.concatenate([u, v]) for u, v in zip(x, y, strict=True)))

    return SegmentPairs(cat(a.first, b.first), cat(a.second, b.second))


def concat_pairs(parts: list[SegmentPairs]) -> SegmentPairs:
    """Concatenate several pair batches."""
    if not parts:
        raise ValueError("nothing to concatenate")
    out = parts[0]
    for part in parts[1:]:
        out = _concat_pairs(out, part)
    return out
