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
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from battle.errors import POSITIVE, UNIT, BattleError, Range, check_fields
from battle.preferences.labels import float32_bytes, pair_digest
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
        check_fields(
            self,
            "TeacherConfig.",
            beta=POSITIVE,  # None (rational) passes
            gamma=Range(0.0, 1.0, low_open=True),
            **dict.fromkeys(("eps_mistake", "eps_skip", "eps_equal"), UNIT),
        )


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


MISSING_RULES = ("error", "skip")
"""What :class:`FileTeacher` does with a query its file has no line for."""
HEX = frozenset("0123456789abcdef")


class _Line(NamedTuple):
    number: int
    """Line number in the file (1-based)."""
    query: int | None
    """The line's query id, if it gives one."""
    label: float
    """0, 0.5, 1 or NaN (``null``: the query was skipped)."""
    digest: str | None
    """:func:`~battle.preferences.labels.pair_digest` of the pair in the line's order, if given."""


class FileTeacher:
    """Labels read from a JSONL file: written by a person or a labelling tool, or a previous
    run's labels (``battle label export RUN``) to replay.

    Each non-blank line is ``{"seg0": "E:S", "seg1": "E:S", "label": y}`` where ``y`` is 0
    (σ⁰ preferred), 0.5, 1 or ``null`` (the query was skipped), with two optional keys:
    ``"query"`` (an integer id, quoted in messages) and ``"digest"`` (the pair's
    :func:`~battle.preferences.labels.pair_digest`, which an export writes).

    **Matching rule.** A query takes the label of the line naming its two segments
    (``"episode:start"``; a pair given in swapped order gets ``1 - y``). A line with a digest
    matches only a query whose states and actions have that digest, so a segment name that
    another run, or a replay that went another way, gave to other steps never takes its
    label. A later line for the same pair overrides an earlier one. Lines may name queries not
    asked yet: they wait for them, so a replay with the seed and config of the exported run
    asks the same queries and gets the same labels (as long as the run's teacher drew no
    random numbers: the stochastic and mistake teachers draw from the generator that also
    picks the queries, so a replay of such a run goes another way after its first round).

    A query no line matches is an error naming it (``missing="error"``) or gets no answer,
    NaN, as a skipped query does (``missing="skip"``). The file is checked when the teacher
    is made and re-read at every call, so it may grow between rounds; any bad line raises a
    :class:`BattleError` naming its number.
    """

    FIELDS = frozenset({"query", "seg0", "seg1", "label", "digest"})

    def __init__(self, path: Path, missing: str = "error") -> None:
        if missing not in MISSING_RULES:
            raise BattleError(f"missing must be one of {MISSING_RULES}, got {missing!r}")
        self.path, self.missing = path, missing
        self.used: set[int] = set()
        """Line numbers that labelled a query so far."""
        self.read()

    def label(self, pairs: SegmentPairs) -> np.ndarray:
        names0, names1 = pairs.id_strings()
        answers = self.read()
        out = np.full(len(pairs), np.nan)
        for i, (a, b) in enumerate(zip(names0, names1, strict=True)):
            blobs = [
                float32_bytes(x[i])
                for x in (pairs.first.obs, pairs.first.act, pairs.second.obs, pairs.second.act)
            ]
            forward, swapped = answers.get((a, b)), answers.get((b, a))
            if forward is not None and forward.digest in (None, pair_digest(*blobs)):
                self.used.add(forward.number)
                out[i] = forward.label
            elif swapped is not None and swapped.digest in (
                None,
                pair_digest(*blobs[2:], *blobs[:2]),
            ):
                self.used.add(swapped.number)
                out[i] = 1.0 - swapped.label
            elif self.missing == "error":
                raise BattleError(self._no_label(a, b, i, len(pairs), forward or swapped, answers))
        return out

    def _no_label(
        self,
        a: str,
        b: str,
        i: int,
        n: int,
        named: _Line | None,
        answers: dict[tuple[str, str], _Line],
    ) -> str:
        """The message for the query ``a`` vs ``b`` (pair ``i`` of a round of ``n``)."""
        text = (
            f"label file {self.path} has no label for the query {a} vs {b} "
            f"(pair {i + 1} of {n} in this round)"
        )
        if named is not None:
            query = "" if named.query is None else f" (query {named.query})"
            text += (
                f": its line {named.number}{query} names these segments, but their states and "
                "actions differ"
            )
        unused = sorted(
            (line for line in answers.values() if line.number not in self.used),
            key=lambda line: line.number,
        )
        if unused:
            first = unused[0]
            query = "" if first.query is None else f", query {first.query}"
            text += f"; the file's first unused line is line {first.number}{query}"
        return text + (
            "; a replay must repeat the labelled run's seed and config (or pass "
            "--labels-missing skip to leave unlabelled queries unanswered)"
        )

    def read(self) -> dict[tuple[str, str], _Line]:
        """``(seg0, seg1) -> line`` for every line (the last one of a pair), checking each."""
        if not self.path.is_file():
            raise BattleError(f"label file {self.path} does not exist")
        try:
            text = self.path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise BattleError(f"cannot read label file {self.path}: {exc}") from None
        answers: dict[tuple[str, str], _Line] = {}
        for number, line in enumerate(text.splitlines(), start=1):
            if line.strip():
                a, b, parsed = self._parse(line, number)
                answers[(a, b)] = parsed
        return answers

    def _parse(self, line: str, number: int) -> tuple[str, str, _Line]:
        where = f"{self.path} line {number}"
        try:
            row = json.loads(line)
        except (ValueError, RecursionError) as exc:  # also too many digits, too deep
            raise BattleError(f"{where}: not JSON ({getattr(exc, 'msg', exc)})") from None
        if not isinstance(row, dict):
            raise BattleError(f"{where}: expected an object with seg0, seg1, label")
        missing = sorted({"seg0", "seg1", "label"} - set(row))
        extra = sorted(set(row) - self.FIELDS)
        if missing or extra:
            raise BattleError(f"{where}: missing fields {missing}, unknown fields {extra}")
        query = row.get("query")
        if query is not None and (not isinstance(query, int) or isinstance(query, bool)):
            raise BattleError(f"{where}: query must be an integer id, got {query!r}")
        for key in ("seg0", "seg1"):
            try:
                parse_segment_name(row[key])
            except ValueError as exc:
                raise BattleError(f"{where}: {exc}") from None
        digest = row.get("digest")
        if digest is not None and not (
            isinstance(digest, str) and len(digest) == 16 and all(c in HEX for c in digest)
        ):
            raise BattleError(f"{where}: digest must be 16 hex digits, got {digest!r}")
        y = row["label"]
        if y is not None and (
            isinstance(y, bool) or not isinstance(y, int | float) or y not in (0, 0.5, 1)
        ):
            raise BattleError(f"{where}: label must be 0, 0.5, 1 or null (skipped), got {y!r}")
        label = math.nan if y is None else float(y)
        return row["seg0"], row["seg1"], _Line(number, query, label, digest)


TEACHER_CHOICES = (*TEACHER_PRESETS, "file")
"""What ``--teacher`` takes: a scripted teacher of :data:`TEACHER_PRESETS` or ``file``."""


def cli_teacher(
    name: str, labels_file: str = "", missing: str = "error"
) -> TeacherConfig | FileTeacher:
    """The teacher ``--teacher NAME --labels-file F --labels-missing M`` asks for: a scripted
    teacher's config, or a :class:`FileTeacher` on ``labels_file`` (checked now, before a run
    writes anything)."""
    if name == "file":
        if not labels_file:
            raise BattleError(
                "--teacher file needs --labels-file F (JSONL lines, e.g. written by "
                "battle label export RUN)"
            )
        return FileTeacher(Path(labels_file), missing)
    if labels_file:
        raise BattleError(f"--labels-file needs --teacher file, got --teacher {name}")
    return scripted_teacher(name)


def scripted_teacher(name: str) -> TeacherConfig:
    """The scripted teacher of :data:`TEACHER_PRESETS` called ``name``."""
    if name not in TEACHER_PRESETS:
        raise BattleError(f"unknown teacher {name!r}; valid: {', '.join(TEACHER_CHOICES)}")
    return TEACHER_PRESETS[name]
