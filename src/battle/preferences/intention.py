"""Train an intention policy with PEBBLE: SAC on a reward learned from preferences.

:func:`train_intention` owns the env loop and drives an
:class:`~battle.preferences.learner.IntentionLearner` (whose docstring lists PEBBLE's
phases). The first ``random_steps`` actions are uniform; after that the SAC actor samples.
Every ``eval_every`` steps and at the end, the deterministic actor runs ``eval_episodes``
held-out episodes (``run_episodes`` on a separate env, fixed seed); the log gets the
target's success (any step, last step and the scenario's headline) and the Pearson
correlation of r̂ with the teacher's reward over those episodes' steps.

Run folder: ``config.json``, ``meta.json``, ``scenario.json``, ``metrics.jsonl``,
``labels.sqlite`` (every query and label, committed per round), ``checkpoint/`` (SAC
actor/critics/temperature, reward ensemble, query pool, small state; written after every
query round, every ``checkpoint_every`` steps and at the end), ``summary.json`` and, once the
run is finished, ``intention/`` (:func:`keep_intention`: the final policy and reward model
alone, small enough to commit where checkpoints are not, so the run still serves as an
``--intention-run`` on another machine).

Resume (``train_intention`` on a folder that already holds a run) restores:

* every query and label from ``labels.sqlite`` (all of them: it is committed per round),
  counted against the budget, so the budget is never exceeded across restarts;
* from the last checkpoint, if any: the env step, SAC's actor, critics, target critics,
  temperature and update count, the reward ensemble's weights, the query pool (the last
  ``max_episodes`` completed episodes), the state-entropy running statistics, the episode
  numbering and a postponed round. Queries asked after the checkpoint (or all of them, with
  no checkpoint) are replayed: each stored round stands in, in order, for the next round the
  schedule asks, so the label schedule is the uninterrupted run's and no teacher is asked
  twice (checkpoints older than this rule show every stored label and retrain at once).

It also restores the replay buffer (checkpoints written before it was saved resume with an
empty one), but not the unfinished episode, optimiser states (Adam starts fresh) or
random-generator states: training continues from the checkpointed step in a freshly reset
env with the checkpointed transitions and generators reseeded from ``(seed, step)``. Only
``total_steps``, ``buffer_size`` (a smaller buffer keeps the newest transitions),
``max_feedback``, evaluation, checkpoint and log periods and ``device`` may change on
resume; other changes are refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from battle.agents.sac import SAC
from battle.envs.scenarios import Scenario, space_dims
from battle.errors import BattleError
from battle.evaluation.evaluate import run_episodes
from battle.preferences.learner import IntentionLearner
from battle.preferences.pebble import Pebble
from battle.preferences.pebble_config import PebbleConfig
from battle.preferences.reward_model import RewardEnsemble
from battle.preferences.teachers import Teacher
from battle.utils.artefacts import STATE_FILE
from battle.utils.checkpoint import (
    config_from_dict,
    config_to_dict,
    read_json,
    write_json,
    write_meta,
)
from battle.utils.logging import MetricsLog, progress, say
from battle.utils.runs import (
    RunClock,
    keep_from_checkpoint,
    latest_checkpoint,
    prepare_run_folder,
    run_lock,
    save_checkpoint,
)
from battle.utils.seeding import resolve_device, seed_everything

RESUMABLE_CHANGES: tuple[str, ...] = (
    "total_steps",
    "buffer_size",  # the checkpointed buffer loads into any capacity, newest kept
    "max_feedback",
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
    "log_every",
    "device",
)
"""Config fields a resumed run may change."""


class _Recorder(gym.Wrapper):
    """Keeps each step's observation, action and teacher reward (for r̂'s correlation)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.obs: list[np.ndarray] = []
        self.act: list[np.ndarray] = []
        self.true: list[float] = []
        self._last: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        assert self._last is not None, "step before reset"
        self.obs.append(self._last)
        self.act.append(np.asarray(action, dtype=np.float32))
        self.true.append(float(info["target_reward"]))
        self._last = np.asarray(obs, dtype=np.float32)
        return obs, reward, terminated, truncated, info


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation of two equal-length vectors (NaN if either is constant)."""
    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    if x.size < 2 or x.std() == 0 or y.std() == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def evaluate_intention(
    agent: SAC, pebble: Pebble, scenario: Scenario, env: gym.Env, config: PebbleConfig
) -> dict[str, float]:
    """Success of the deterministic actor and r̂'s correlation with the teacher's reward."""
    recorder = _Recorder(env)
    result = run_episodes(
        recorder,
        lambda obs: agent.act(obs, deterministic=True),
        config.eval_episodes,
        seed=config.seed + 10_000,
        max_steps=config.max_episode_steps,
    )
    corr = float("nan")
    if pebble.has_reward and recorder.obs:
        learned = pebble.reward(np.stack(recorder.obs), np.stack(recorder.act))
        corr = pearson(learned, np.asarray(recorder.true))
    return {
        "eval/success": result.headline(scenario.headline),
        "eval/success_any": result.success_any,
        "eval/success_last": result.success_last,
        "eval/target_return": result.mean_target_return,
        "eval/reward_pearson": corr,
    }


def train_intention(
    scenario: Scenario,
    config: PebbleConfig,
    out_dir: Path,
    teacher: Teacher | None = None,
    show_progress: bool = False,
    resume: bool = True,
    force: bool = False,
) -> dict[str, Any]:
    """Train the intention policy of ``scenario`` with PEBBLE into ``out_dir`` (``force``:
    starting over, the run found there deleted).

    ``teacher`` defaults to the scripted teacher of ``config.teacher``. A folder that already
    holds a run is resumed (see the module docstring for what is restored) unless ``resume``
    is False, which refuses it. Returns the run summary (also written to summary.json). The
    folder is locked for the whole call (:func:`battle.utils.runs.run_lock`).
    """
    with run_lock(out_dir):
        resumed = prepare_run_folder(
            out_dir,
            config_to_dict(config),
            scenario,
            resume,
            resumable=RESUMABLE_CHANGES,
            force=force,
        )
        if not (out_dir / "meta.json").is_file():
            write_meta(out_dir, config.seed, method="pebble-intention")
        run = _IntentionRun(scenario, config, out_dir, teacher)
        if resumed:
            say(f"battle: resuming from step {run.start} ({out_dir})")
        try:
            final = run.run(resumed, show_progress)
        finally:
            run.close()
        keep_intention(out_dir)
        labels = run.learner.pebble.labels
        summary: dict[str, Any] = {
            "scenario": scenario.name,
            "task": scenario.task,
            "steps": max(run.start, config.total_steps),
            "resumed_from_step": run.start if resumed else None,
            "labels_reloaded": run.learner.labels_reloaded,
            "queries": len(labels),
            "labelled": labels.num_labelled,
            "rounds": labels.rounds,
            "budget": config.max_feedback,
            "final": final,
            "wall_clock_s": round(run.clock.elapsed(), 1),  # summed over invocations
        }
        write_json(out_dir / "summary.json", json.loads(json.dumps(summary, default=float)))
        return summary


class _IntentionRun:
    """The state of one (possibly resumed) intention run; :meth:`run` is the env loop."""

    def __init__(
        self, scenario: Scenario, config: PebbleConfig, out_dir: Path, teacher: Teacher | None
    ) -> None:
        self.scenario, self.config, self.out_dir = scenario, config, out_dir
        ckpt = latest_checkpoint(out_dir)
        self.state: dict[str, Any] = {"step": 0, "train_episodes": 0}
        if ckpt is not None:
            self.state = read_json(ckpt / "state.json")
        self.start = int(self.state["step"])
        self.clock = RunClock(self.state)
        rng = seed_everything(config.seed)
        self.rng = np.random.default_rng([config.seed, self.start]) if self.start else rng
        device = resolve_device(config.device)
        generator = torch.Generator(device=device).manual_seed(config.seed + self.start)
        self.env = scenario.make_env(config.seed)
        self.eval_env = scenario.make_env(config.seed + 10_000)
        if not isinstance(self.env.action_space, gym.spaces.Box):
            raise BattleError(f"PEBBLE needs a Box action space, got {self.env.action_space}")
        obs_dim, act_dim = space_dims(self.env)
        self.learner = IntentionLearner(
            obs_dim, act_dim, config, out_dir, device, self.rng, generator, teacher
        )
        if ckpt is not None:
            self.learner.load(ckpt)
        self.state.update(obs_dim=obs_dim, act_dim=act_dim)

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()
        self.learner.close()

    def checkpoint(self, step: int) -> None:
        self.state.update(step=step, labels=len(self.learner.pebble.labels))

        def write(folder: Path) -> None:
            self.learner.save(folder)
            self.clock.stamp(self.state)
            write_json(folder / "state.json", self.state)

        save_checkpoint(self.out_dir, write)

    def evaluate(self) -> dict[str, float]:
        agent, pebble = self.learner.agent, self.learner.pebble
        return evaluate_intention(agent, pebble, self.scenario, self.eval_env, self.config)

    def run(self, resumed: bool, show_progress: bool) -> dict[str, float]:
        """Steps ``start + 1 .. total_steps``, then the final checkpoint and evaluation."""
        cfg, env, learner = self.config, self.env, self.learner
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        obs, _ = env.reset(seed=cfg.seed + self.start)
        ep_len, ep_return, ep_success = 0, 0.0, False
        bar = progress(cfg.total_steps, "pebble", enabled=show_progress, initial=self.start)
        with MetricsLog(self.out_dir / "metrics.jsonl", resume_from=self.start) as log:
            if resumed:
                log.write(self.start, **{"resume/labels_reloaded": learner.labels_reloaded})
            for step in range(self.start + 1, cfg.total_steps + 1):
                if step <= cfg.random_steps:
                    action: np.ndarray = self.rng.uniform(space.low, space.high)
                else:
                    action = learner.agent.act(obs)
                next_obs, _, terminated, truncated, info = env.step(action)
                true_r = float(info["target_reward"])
                ep_len, ep_return = ep_len + 1, ep_return + true_r
                ep_success = ep_success or bool(info.get("target_success", False))
                cut = cfg.max_episode_steps is not None and ep_len >= cfg.max_episode_steps
                done = terminated or truncated or cut
                learner.observe(obs, action, true_r, next_obs, terminated, done)
                obs = next_obs
                if done:
                    self.state["train_episodes"] = int(self.state["train_episodes"]) + 1
                    episode = {"return": ep_return, "success_any": float(ep_success)}
                    log.write(step, **{f"train/{k}": v for k, v in episode.items()})
                    obs, _ = env.reset()
                    ep_len, ep_return, ep_success = 0, 0.0, False
                metrics = learner.learn(step, log)
                if learner.queried:
                    self.checkpoint(step)
                if metrics and step % cfg.log_every == 0:
                    log.write(step, **metrics)
                if cfg.eval_episodes and step % cfg.eval_every == 0:
                    log.write(step, **self.evaluate())
                if step % cfg.checkpoint_every == 0:
                    self.checkpoint(step)
                bar.update(1)
            bar.close()
            final_step = max(self.start, cfg.total_steps)
            self.checkpoint(final_step)
            final = self.evaluate() if cfg.eval_episodes else {}
            log.write(final_step, **{k.replace("eval/", "final/"): v for k, v in final.items()})
        return final


KEPT_INTENTION = "intention"
"""Subfolder where a finished run keeps its final intention policy and reward model."""
KEPT_FILES = (
    "actor.safetensors",
    "critic.safetensors",
    "critic_target.safetensors",
    "alpha.safetensors",
    Pebble.REWARD_FILE,
    STATE_FILE,
)
"""What :func:`keep_intention` copies from the last checkpoint (a few hundred kB)."""


def keep_intention(out_dir: Path) -> Path | None:
    """Copy the intention's policy, critics, temperature, reward model and state from the run's
    last checkpoint into ``out_dir/intention/`` (replacing an older copy); without a checkpoint
    the copy already there stands. Returns the folder (None: neither exists)."""
    kept = keep_from_checkpoint(out_dir, KEPT_FILES, KEPT_INTENTION)
    return kept if kept is not None and _complete(kept) else None


def intention_folder(out_dir: Path) -> Path | None:
    """Where a run's intention is read from: its last checkpoint, else the copy a finished run
    kept (:func:`keep_intention`); None: neither."""
    ckpt = latest_checkpoint(out_dir)
    if ckpt is not None:
        return ckpt
    kept = out_dir / KEPT_INTENTION
    return kept if _complete(kept) else None


def _complete(kept: Path) -> bool:
    """Whether a kept intention folder holds every file :func:`keep_intention` copies."""
    return all((kept / name).is_file() for name in KEPT_FILES)


def load_intention(out_dir: Path, device: str = "cpu") -> tuple[SAC, RewardEnsemble, PebbleConfig]:
    """The intention policy (SAC), reward ensemble and config of a run folder (a ``battle
    pbrl`` run, or an attack run that learned its intention with PEBBLE): from its checkpoint,
    or the copy it kept when it finished."""
    ckpt = intention_folder(out_dir)
    if ckpt is None:
        raise BattleError(f"{out_dir} has no intention checkpoint")
    config = _config_from_json(intention_config(read_json(out_dir / "config.json")))
    dev = resolve_device(device)
    state = read_json(ckpt / "state.json")
    if "obs_dim" not in state:
        raise BattleError(f"{out_dir}'s checkpoint does not record its intention's dimensions")
    obs_dim, act_dim = int(state["obs_dim"]), int(state["act_dim"])
    agent = SAC(obs_dim, act_dim, config.sac, dev)
    agent.load(ckpt)
    model = RewardEnsemble(obs_dim, act_dim, config.reward, dev)
    model.load(ckpt / Pebble.REWARD_FILE)
    return agent, model, config


def intention_config(data: dict[str, Any]) -> dict[str, Any]:
    """The PEBBLE config of a run folder's ``config.json``: the file itself (a ``battle pbrl``
    run) or its ``pebble`` part (an attack run, whose intention is learned the same way)."""
    nested = data.get("pebble")
    return nested if isinstance(nested, dict) else data


def _config_from_json(data: dict[str, Any]) -> PebbleConfig:
    return config_from_dict(PebbleConfig, data, "config")  # nested configs included
