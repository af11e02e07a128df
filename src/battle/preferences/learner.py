"""The intention policy's learner: SAC on PEBBLE's learned reward, one env step at a time.

:class:`IntentionLearner` bundles a SAC agent, its replay buffer and a :class:`Pebble`. The
owner of the env loop (:func:`~battle.preferences.intention.train_intention`, or the BATTLE
attack, whose combined policy collects the data) calls per step::

    learner.observe(obs, act, teacher_reward, next_obs, terminated, done)
    metrics = learner.learn(step, log)

``learn`` runs PEBBLE's phases (``step`` counts env steps from 1):

1. ``step <= random_steps``: nothing (the caller acts at random);
2. ``random_steps < step < first_query_step``: one SAC update on the k-NN state-entropy
   reward (unsupervised pre-training);
3. ``step == first_query_step``: the first (uniform) query round and reward training,
   relabelling of the buffer, a critic reset (only if pre-training ran) and
   ``reset_updates`` SAC updates;
4. afterwards: a query round when due (then the whole buffer is relabelled) and one SAC
   update on r̂.

SAC updates wait until the buffer holds one SAC batch. New transitions are stored with the
current r̂ (0 before the first round; relabelled then).

The agent may act in a space of its own while r̂ scores the executed action (BATTLE's
ablation without an intention policy trains its adversary, whose action is a perturbation,
this way): build the learner with ``agent_act_dim`` and pass ``agent_action`` to ``observe``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from battle.agents.buffer import ReplayBuffer
from battle.agents.sac import SAC
from battle.preferences.pebble import Pebble
from battle.preferences.pebble_config import PebbleConfig
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import read_json, write_json
from battle.utils.logging import MetricsLog


class IntentionLearner:
    """SAC + replay buffer + PEBBLE: the intention policy learned from preferences."""

    STATE_FILE = "intention_state.json"
    REPLAY_FILE = "replay.safetensors"

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: PebbleConfig,
        run_dir: Path,
        device: torch.device,
        rng: np.random.Generator,
        generator: torch.Generator | None = None,
        teacher: Teacher | None = None,
        agent_act_dim: int | None = None,
    ) -> None:
        self.config, self.device, self.rng = config, device, rng
        self.agent = SAC(obs_dim, agent_act_dim or act_dim, config.sac, device, generator)
        self.pebble = Pebble(obs_dim, act_dim, config, run_dir, device, rng, teacher, generator)
        self.buffer = ReplayBuffer(obs_dim, act_dim, min(config.buffer_size, config.total_steps))
        self.agent_actions: np.ndarray | None = None
        """The agent's own actions per buffer slot, when they differ from the executed ones."""
        self.slot_arrays: dict[str, np.ndarray] = {}
        """Per-slot arrays saved and restored with the buffer (callers may add their own)."""
        if agent_act_dim is not None:
            self.agent_actions = np.zeros((self.buffer.capacity, agent_act_dim), np.float32)
            self.slot_arrays["agent_actions"] = self.agent_actions
        self.labels_reloaded = self.pebble.labels.stored
        """Queries found in the run folder's label store when the learner was built."""
        self.queried = False
        """Whether the last :meth:`learn` ran a query round (the reward changed)."""
        self._synced = False

    def sync_reward(self) -> bool:
        """Train r̂ on stored labels it has not seen (after a resume); True if it trained."""
        self._synced = True
        if self.config.oracle or self.pebble.labels.num_labelled <= self.pebble.trained_on:
            return False
        self.pebble.train_reward()
        self.relabel()
        return True

    def relabel(self) -> None:
        """Rewrite the buffer's rewards with the current r̂."""
        self.pebble.relabel(self.buffer)

    def observe(
        self,
        obs: np.ndarray,
        act: np.ndarray,
        teacher_reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        done: bool,
        agent_action: np.ndarray | None = None,
    ) -> None:
        """Record one env step: in the query pool (with the teacher's reward) and the buffer.

        ``agent_action``: the agent's own action, when the learner was built with
        ``agent_act_dim`` (the reward model still scores the executed ``act``).
        """
        if not self._synced:
            self.sync_reward()
        if self.agent_actions is not None:
            if agent_action is None:
                raise ValueError("this learner's agent acts in its own space: pass agent_action")
            self.agent_actions[self.buffer.pos] = agent_action
        self.pebble.observe(obs, act, teacher_reward, done)
        r_hat = 0.0
        if self.config.oracle:
            r_hat = teacher_reward
        elif self.pebble.has_reward:
            r_hat = float(self.pebble.reward(obs, act))
        self.buffer.add(obs, act, r_hat, next_obs, terminated)

    def update(self, intrinsic: bool = False) -> dict[str, float]:
        """One SAC update, once a batch fits: on the state-entropy reward if ``intrinsic``,
        else on r̂."""
        batch = self.config.sac.batch_size
        if len(self.buffer) < batch:
            return {}
        idx = self.rng.integers(0, len(self.buffer), size=batch)
        sample = self.buffer.batch(idx, self.device)
        if self.agent_actions is not None:
            own = torch.as_tensor(self.agent_actions[idx], device=self.device)
            sample = sample._replace(act=own)
        if intrinsic:
            states = self.buffer.obs[: len(self.buffer)]
            rew = self.pebble.intrinsic_reward(sample.obs, states)
            sample = sample._replace(rew=rew.to(sample.rew.dtype))
        return self.agent.update(sample)

    def learn(self, step: int, log: MetricsLog | None = None) -> dict[str, float]:
        """PEBBLE's learning for env step ``step``; returns ``sac/...`` metrics (may be empty).

        A query round's ``feedback/...`` and ``reward/...`` metrics go to ``log`` at once.
        """
        cfg, pebble = self.config, self.pebble
        metrics: dict[str, float] = {}
        self.queried, was_pending = False, pebble.pending
        if step == pebble.first_query_step:
            self.queried = False if cfg.oracle else pebble.query_round(step)
            if pebble.has_reward:
                self.relabel()
            if cfg.unsup_steps > 0:
                self.agent.reset_critic()
            for _ in range(cfg.reset_updates):
                metrics = self.update()
        elif step > pebble.first_query_step:
            self.queried = False if cfg.oracle else pebble.maybe_query(step)
            if self.queried:
                self.relabel()
            for _ in range(cfg.updates_per_step):
                metrics = self.update()
        elif step > cfg.random_steps:
            for _ in range(cfg.updates_per_step):
                metrics = self.update(intrinsic=True)
        if log is not None and (self.queried or (pebble.pending and not was_pending)):
            log.write(step, **pebble.last_metrics)
        return {f"sac/{k}": v for k, v in metrics.items()}

    def save(self, folder: Path) -> None:
        """Write SAC, the reward model, the query pool, the replay buffer and small state."""
        folder.mkdir(parents=True, exist_ok=True)
        self.agent.save(folder)
        self.pebble.save(folder)
        self.buffer.save(folder / self.REPLAY_FILE, self.slot_arrays)
        write_json(folder / self.STATE_FILE, {"sac_updates": self.agent.updates})

    def load(self, folder: Path) -> None:
        """Read what :meth:`save` wrote; labels asked after it replay on the query schedule.

        Checkpoints written before the buffer was saved resume with an empty buffer.
        """
        self.agent.load(folder)
        self.pebble.load(folder)
        self.agent.updates = int(read_json(folder / self.STATE_FILE)["sac_updates"])
        if (folder / self.REPLAY_FILE).is_file():
            for name, rows in self.buffer.load(folder / self.REPLAY_FILE).items():
                if name in self.slot_arrays:
                    self.slot_arrays[name][: len(rows)] = rows
        self._synced = False

    def close(self) -> None:
        self.pebble.labels.close()
