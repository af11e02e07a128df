"""PEBBLE (Lee et al. 2021) as a component other learners drive step by step.

:class:`Pebble` owns the preference machinery: the episode store the queries are cut from,
the teacher, the durable label store, the reward ensemble, the query schedule and the
state-entropy reward of unsupervised pre-training. A learner (the intention policy's SAC
in :mod:`battle.preferences.learner`, or an attacker) calls, per env step::

    pebble.observe(obs, act, teacher_reward, done)   # feed the query pool
    if pebble.maybe_query(step):                      # a round ran; r̂ changed
        pebble.relabel(buffer)
    r_hat = pebble.reward(obs, act)

Schedule: the first round runs at ``first_query_step`` (``random_steps + unsup_steps``
unless the driver says otherwise), then one every ``feedback_every`` steps while the label
budget ``max_feedback`` lasts; the last round shrinks to fit the budget exactly. The first
round (no labels yet) is uniform; later rounds use ``selection``. After each round the
reward ensemble retrains on every label so far, continuing from its current weights.
A round that falls due before any stored episode is as long as a segment is postponed
(``pending``) and runs at the first step one is. On resume the label store shows the queries
the checkpoint had seen; each round stored after it is replayed, in order, where the schedule
asks its next rounds (no teacher is asked twice and the schedule stays the uninterrupted one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from battle.agents.buffer import ReplayBuffer
from battle.preferences.entropy import RunningMeanStd, state_entropy_reward
from battle.preferences.labels import LabelStore
from battle.preferences.pebble_config import (
    INTENTION_SAC,
    PEBBLE_PRESETS,
    PebbleConfig,
    pebble_preset,
    with_steps,
)
from battle.preferences.reward_model import RewardEnsemble
from battle.preferences.segments import EpisodeStore
from battle.preferences.selection import Selection, select_pairs
from battle.preferences.teachers import ScriptedTeacher, Teacher, segment_margin
from battle.utils.checkpoint import read_json, write_json

__all__ = [  # the config and presets live in pebble_config; imported from here too
    "INTENTION_SAC",
    "PEBBLE_PRESETS",
    "Pebble",
    "PebbleConfig",
    "pebble_preset",
    "with_steps",
]


class Pebble:
    """The preference-learning half of PEBBLE, driven by a learner one step at a time."""

    STATE_FILE = "pebble_state.json"
    REWARD_FILE = "reward_model.safetensors"
    EPISODES_FILE = "episodes.safetensors"

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: PebbleConfig,
        run_dir: Path,
        device: torch.device,
        rng: np.random.Generator,
        teacher: Teacher | None = None,
        generator: torch.Generator | None = None,
        first_query_step: int | None = None,
    ) -> None:
        self.config, self.device, self.rng = config, device, rng
        self.episodes = EpisodeStore(obs_dim, act_dim, config.max_episodes)
        self.labels = LabelStore(
            run_dir, obs_dim, act_dim, config.segment, config.max_feedback, config.queries_per_round
        )
        self.reward_model = RewardEnsemble(obs_dim, act_dim, config.reward, device, generator)
        self.teacher: Teacher = teacher or ScriptedTeacher(config.teacher, rng)
        self.first_query_step = (
            config.first_query_step if first_query_step is None else first_query_step
        )
        # Segment names stay unique across resumes: number new episodes after stored ones.
        self.episodes.completed = self.labels.next_episode()
        self.labels.hide_after(0)  # stored rounds replay on schedule; load shows a checkpoint's
        attach = getattr(self.teacher, "attach", None)
        if callable(attach):  # a teacher that needs the run (the human one: states, budget)
            attach(self)
        self.trained_on = 0
        """Labelled queries the reward model was last trained on (0: untrained)."""
        self.entropy_stats = RunningMeanStd()
        self.pending = False
        """A due round found no episode long enough to cut from; it runs when one exists."""
        self.last_metrics: dict[str, float] = {}
        """Metrics of the last query round (``feedback/...``, ``reward/...``)."""

    # --- per step ---------------------------------------------------------------------------

    def observe(self, obs: np.ndarray, act: np.ndarray, teacher_reward: float, done: bool) -> None:
        """Record one env step for future queries; ``done`` ends the episode."""
        self.episodes.add(obs, act, teacher_reward, done)

    @property
    def has_reward(self) -> bool:
        """Whether the reward model has been trained on any label."""
        return self.trained_on > 0

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Learned reward (ensemble mean) of ``(..., obs_dim)``, ``(..., act_dim)`` arrays."""
        return self.reward_model.predict(obs, act)

    def relabel(self, buffer: ReplayBuffer) -> None:
        """Rewrite every stored reward of ``buffer`` with the learned reward."""
        self.reward_model.relabel(buffer)

    def intrinsic_reward(
        self, obs: torch.Tensor, states: np.ndarray | torch.Tensor
    ) -> torch.Tensor:
        """k-NN state-entropy reward of a batch ``obs`` against the buffer's ``states``."""
        pool = torch.as_tensor(states, dtype=obs.dtype, device=obs.device)
        return state_entropy_reward(obs, pool, self.entropy_stats, self.config.entropy_k)

    # --- query rounds -----------------------------------------------------------------------

    def query_due(self, step: int) -> bool:
        """Whether ``step`` is on the schedule and the label budget is not spent."""
        since = step - self.first_query_step
        on_schedule = since >= 0 and since % self.config.feedback_every == 0
        waiting = self.labels.hidden > 0 or self.labels.remaining > 0
        return (on_schedule or self.pending) and waiting

    def maybe_query(self, step: int) -> bool:
        """Run a query round if one is due; True when the reward model changed."""
        return self.query_round(step) if self.query_due(step) else False

    def query_round(self, step: int) -> bool:
        """Select, label, store, retrain now; True when the reward model changed.

        With stored rounds waiting (a resumed run), the next one stands in for this round."""
        if self.labels.hidden:
            return self.replay_round()
        cfg = self.config
        n = min(cfg.queries_per_round, self.labels.remaining)
        if n == 0:
            return False
        self.pending = not self.episodes.can_cut(cfg.segment)
        if self.pending:
            self.last_metrics = {"feedback/postponed": 1.0}
            return False
        if isinstance(self.teacher, ScriptedTeacher):
            self.teacher.margin = segment_margin(
                self.episodes.returns(), self.episodes.lengths(), cfg.segment
            )
        method: Selection = cfg.selection if self.has_reward else "uniform"
        pairs = select_pairs(
            self.episodes,
            n,
            cfg.segment,
            self.rng,
            method,
            self.reward_model.preference_probs,
            cfg.oversample,
        )
        labels = self.teacher.label(pairs)
        self.labels.append(pairs, labels, step)
        answered = int(np.sum(~np.isnan(labels)))
        self.last_metrics = {
            **self.label_counts(),
            "feedback/answered_this_round": float(answered),
            "feedback/ties_this_round": float(np.sum(labels == 0.5)),
        }
        if answered == 0:
            return False
        self.last_metrics.update(self.train_reward())
        return True

    def replay_round(self) -> bool:
        """Show the next stored round (asked after the checkpoint); retrain if it has labels."""
        before = self.labels.num_labelled
        replayed = self.labels.reveal_round()
        self.pending = False
        self.last_metrics = {**self.label_counts(), "feedback/replayed": float(replayed)}
        if self.labels.num_labelled == before:
            return False
        self.last_metrics.update(self.train_reward())
        return True

    def label_counts(self) -> dict[str, float]:
        """The store's round, asked and labelled counts, as ``feedback/...`` metrics."""
        return {
            "feedback/round": float(self.labels.rounds),
            "feedback/asked": float(len(self.labels)),
            "feedback/labelled": float(self.labels.num_labelled),
        }

    def train_reward(self) -> dict[str, float]:
        """Train the reward model on every stored label (one PEBBLE round)."""
        data = self.labels.labelled()
        metrics = self.reward_model.train(data, self.rng)
        self.trained_on = len(data.label)
        return {f"reward/{k}": v for k, v in metrics.items()}

    # --- checkpoints ------------------------------------------------------------------------

    def save(self, folder: Path) -> None:
        """Write the reward model and the small state (labels live in the label store)."""
        folder.mkdir(parents=True, exist_ok=True)
        self.reward_model.save(folder / self.REWARD_FILE)
        self.episodes.save(folder / self.EPISODES_FILE)
        state = {
            "trained_on": self.trained_on,
            "entropy_stats": self.entropy_stats.state_dict(),
            "episodes_completed": self.episodes.completed,
            "pending": self.pending,
            "asked": len(self.labels),
        }
        write_json(folder / self.STATE_FILE, state)

    def load(self, folder: Path) -> None:
        """Read what :meth:`save` wrote."""
        state = read_json(folder / self.STATE_FILE)
        self.reward_model.load(folder / self.REWARD_FILE)
        self.trained_on = int(state["trained_on"])
        self.entropy_stats.load_state_dict(state["entropy_stats"])
        self.pending = bool(state.get("pending", False))
        # older checkpoints did not record it: show every stored query (trained at once)
        self.labels.hide_after(min(int(state.get("asked", self.labels.stored)), self.labels.stored))
        if (folder / self.EPISODES_FILE).is_file():
            self.episodes.load(folder / self.EPISODES_FILE)
        self.episodes.completed = max(self.episodes.completed, int(state["episodes_completed"]))
