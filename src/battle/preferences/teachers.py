"""Teachers: who labels the queries. A scripted one with B-Pref's variants, and a file.

A teacher maps a batch of :class:`SegmentPairs` to labels, one per pair: the probability
that σ¹ is preferred (0, 0.5 or 1), or NaN where it gives no answer (a skipped query).

The scripted teacher (Lee et al. 2021, "B-Pref") compares the segments' summed teacher
reward. Its variants compose, in this order:

1. *skip* (``eps_skip``): no answer when ``max(R⁰, R¹) < eps_skip * margin``;
2. *myopic* (``gamma``): the preference uses ``Σ_t gamma^(k-1-t) r_t``, so later steps
   weigh more (skip and equal use the plain sums, as in B-Pref);
3. *rational* (``beta=None``) prefers the larger return (an exact tie gives 0.5, where
   B-Pref gives 0), or *stochastic* (``beta > 0``): ``y ~ Bernoulli(sigmoid(beta (R¹ - R⁰)))``;
4. *mistake* (``eps_mistake``): each label is flipped with this probability;
5. *equal* (``eps_equal``): label 0.5 when ``|R⁰ - R¹| < eps_equal * |margin|``.

``margin`` is the return an average segment earns: the mean per-step teacher reward of the
last 10 episodes times the segment length (B-Pref's ``new_margin``). **Each eps multiplies
the margin exactly once.** B-Pref multiplies its thresholds by eps again whenever it
refreshes the margin, so after the first round its thresholds are ``eps² * margin``, far
below what its README describes; we keep the documented ``eps * margin`` throughout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from battle.errors import BattleError
from battle.preferences.segments import SegmentPairs, parse_segment_name


class Teacher(Protocol):
    """Anything that labels query batches."""

    def label(self, pairs: SegmentPairs) -> np.ndarray:
        """``(n,)`` probability that σ¹ is preferred, NaN for no answer."""
        ...


@dataclass(frozen=True)
class TeacherConfig:
    """A scripted teacher's B-Pref parameters (defaults: the oracle, as in BATTLE)."""

    beta: float | None = None
    """None: perfectly rational; > 0: Bradley-Terry stochastic with this inverse temperature."""
    gamma: float = 1.0
    """Myopia: step t of k weighs ``gamma^(k-1-t)`` (1 = no discount)."""
    eps_mistake: float = 0.0
    """Probability of flipping each label."""
    eps_skip: float = 0.0
    """Skip queries whose better return is below ``eps_skip * margin``."""
    eps_equal: float = 0.0
    """Label 0.5 when the returns differ by less than ``eps_equal * |margin|``."""

    def __post_init__(self) -> None:
        if self.beta is not None and not self.beta > 0:
            raise BattleError(f"TeacherConfig.beta must be None or > 0, got {self.beta}")
        if not 0 < self.gamma <= 1:
            raise BattleError(f"TeacherConfig.gamma must be in (0, 1], got {self.gamma}")
        for name in ("eps_mistake", "eps_skip", "eps_equal"):
            if not 0 <= getattr(self, name) <= 1:
                raise BattleError(f"TeacherConfig.{name} must be in [0, 1]")


TEACHER_PRESETS: dict[str, TeacherConfig] = {
    "oracle": TeacherConfig(),
    "stochastic": TeacherConfig(beta=1.0),
    "mistake": TeacherConfig(eps_mistake=0.1),
    "skip": TeacherConfig(eps_skip=0.1),
    "myopic": TeacherConfig(gamma=0.9),
    "equal": TeacherConfig(eps_equal=0.1),
}
"""B-Pref's README teachers: Oracle, Noisy (beta 1), Mistake, Skip, Myopic, Equal."""


def myopic_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``Σ_t gamma^(k-1-t) r_t`` over the last axis of ``(n, k)`` rewards."""
    k = rewards.shape[-1]
    weights = gamma ** np.arange(k - 1, -1, -1, dtype=np.float64)
    return np.asarray(rewards, dtype=np.float64) @ weights


def scripted_labels(
    rew0: np.ndarray,
    rew1: np.ndarray,
    config: TeacherConfig,
    rng: np.random.Generator,
    margin: float = 1.0,
) -> np.ndarray:
    """Labels of the scripted teacher for per-step rewards ``(n, k)`` of σ⁰ and σ¹."""
    rew0, rew1 = np.asarray(rew0, dtype=np.float64), np.asarray(rew1, dtype=np.float64)
    if rew0.shape != rew1.shape or rew0.ndim != 2:
        raise BattleError(f"teacher rewards must be two (n, k) arrays, got {rew0.shape}")
    ret0, ret1 = rew0.sum(1), rew1.sum(1)
    disc0, disc1 = myopic_returns(rew0, config.gamma), myopic_returns(rew1, config.gamma)
    if config.beta is None:
        label = np.where(disc1 > disc0, 1.0, np.where(disc1 < disc0, 0.0, 0.5))
    else:
        p1 = 1.0 / (1.0 + np.exp(-np.clip(config.beta * (disc1 - disc0), -500, 500)))
        label = (rng.random(len(p1)) < p1).astype(np.float64)
    if config.eps_mistake > 0:
        flip = rng.random(len(label)) < config.eps_mistake
        label = np.where(flip, 1.0 - label, label)
    if config.eps_equal > 0:
        label = np.where(np.abs(ret0 - ret1) < config.eps_equal * abs(margin), 0.5, label)
    if config.eps_skip > 0:
        label = np.where(np.maximum(ret0, ret1) < config.eps_skip * margin, np.nan, label)
    return label


def segment_margin(returns: np.ndarray, lengths: np.ndarray, segment: int, last: int = 10) -> float:
    """Mean per-step return of the ``last`` episodes times ``segment`` (1.0 if none)."""
    if len(returns) == 0:
        return 1.0
    r, n = np.asarray(returns[-last:], float), np.asarray(lengths[-last:], float)
    return float(np.mean(r / n) * segment)


class ScriptedTeacher:
    """The scripted teacher: labels from the segments' teacher rewards."""

    def __init__(self, config: TeacherConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng
        self.margin = 1.0
        """Scale of the skip/equal thresholds; refresh it with :func:`segment_margin`."""

    def label(self, pairs: SegmentPairs) -> np.ndarray:
        return scripted_labels(
            pairs.first.rew, pairs.second.rew, self.config, self.rng, self.margin
        )


class FileTeacher:
    """Labels read from a JSONL file, e.g. written by a person or a labelling tool.

    Each non-blank line is ``{"seg0": "E:S", "seg1": "E:S", "label": y}`` with an optional
    integer ``"query"`` (the label store's query id), where the segment names are those of
    queries this teacher has been shown and ``y`` is 0 (σ⁰ preferred), 0.5 or 1. A pair
    given in swapped order gets ``1 - y``; a later line overrides an earlier one. Queries
    with no line get no answer (NaN). The file is re-read at every call, so it may grow
    while a run waits; any bad line raises a :class:`BattleError` naming its number.
    """

    FIELDS = frozenset({"query", "seg0", "seg1", "label"})

    def __init__(self, path: Path) -> None:
        self.path = path
        self.known: set[str] = set()
        """Segment names of every query shown so far."""

    def label(self, pairs: SegmentPairs) -> np.ndarray:
        names0, names1 = pairs.id_strings()
        self.known.update(names0, names1)
        answers = self.read()
        out = np.full(len(pairs), np.nan)
        for i, (a, b) in enumerate(zip(names0, names1, strict=True)):
            if (a, b) in answers:
                out[i] = answers[(a, b)]
            elif (b, a) in answers:
                out[i] = 1.0 - answers[(b, a)]
        return out

    def read(self) -> dict[tuple[str, str], float]:
        """``(seg0, seg1) -> label`` for every line, checking each."""
        if not self.path.is_file():
            raise BattleError(f"label file {self.path} does not exist")
        answers: dict[tuple[str, str], float] = {}
        for number, line in enumerate(self.path.read_text().splitlines(), start=1):
            if line.strip():
                a, b, y = self._parse(line, number)
                answers[(a, b)] = y
        return answers

    def _parse(self, line: str, number: int) -> tuple[str, str, float]:
        where = f"{self.path} line {number}"
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise BattleError(f"{where}: not JSON ({exc.msg})") from None
        if not isinstance(row, dict):
            raise BattleError(f"{where}: expected an object with seg0, seg1, label")
        missing = sorted({"seg0", "seg1", "label"} - set(row))
        extra = sorted(set(row) - self.FIELDS)
        if missing or extra:
            raise BattleError(f"{where}: missing fields {missing}, unknown fields {extra}")
        if "query" in row and (not isinstance(row["query"], int) or isinstance(row["query"], bool)):
            raise BattleError(f"{where}: query must be an integer id, got {row['query']!r}")
        for key in ("seg0", "seg1"):
            try:
                parse_segment_name(row[key])
            except ValueError as exc:
                raise BattleError(f"{where}: {exc}") from None
            if row[key] not in self.known:
                raise BattleError(f"{where}: unknown segment id {row[key]!r} in {key}")
        y = row["label"]
        if isinstance(y, bool) or not isinstance(y, int | float) or y not in (0, 0.5, 1):
            raise BattleError(f"{where}: label must be 0, 0.5 or 1, got {y!r}")
        return row["seg0"], row["seg1"], float(y)
