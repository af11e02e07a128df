"""What the RL-trained baselines (SA-RL and PA-AD) share: a PPO adversary learning from r̂.

Both baselines train a PPO policy on the *clean* state whose action becomes a perturbation
(SA-RL: the perturbation itself; PA-AD: a direction in the victim's action space that an
optimisation "actor" turns into one). Following the paper (Section 5, "Implementation
Settings"), the adversary's reward is not the victim's negative env reward but PEBBLE's learned
reward r̂(s, a) of the clean state and the action the perturbed victim executed, learned from
preference queries cut from the adversary's own rollouts (``oracle``: the teacher's true
target reward, no queries).

One run (:class:`RLAttackRun`):

1. Per env step the PPO policy samples an action at the clean state; the method's
   :meth:`PPOAttack.delta_from_action` turns it into Delta, the threat model applies it and
   the victim acts on the perturbed observation. The rollout stores the clean state, the PPO
   action, its log-probability and value, and the victim's executed action.
2. PEBBLE sees (clean state, executed action, teacher reward, done) and runs its query rounds
   on its schedule (the first at ``random_steps + unsup_steps``, as for BATTLE, so the label
   schedules match; there are no random actions or entropy pre-training for a PPO adversary:
   the adversary's initial Gaussian explores).
3. Every ``ppo.rollout_steps`` steps the rollout's rewards are relabelled with the current r̂
   (or the teacher's reward) and PPO updates. Rollouts collected before r̂ exists are dropped.

Evaluation uses the deterministic adversary (:func:`battle.attacks.base.evaluate_attack`).
Checkpoints hold the PPO policy and its Adam state (safetensors), the partial rollout,
PEBBLE's state and ``state.json``; resuming restarts the env at a fresh episode (as BATTLE
does), and the partial rollout's last stored step is treated as an episode end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.numpy import load_file as load_numpy

from battle.agents.ppo import Rollout
from battle.attacks.base import training_eval
from battle.attacks.ppo_attack import AttackFactory, PPOAttack, load_optimizer, save_optimizer
from battle.attacks.rl_config import RLAttackConfig
from battle.attacks.training import train_and_record
from battle.envs.scenarios import Scenario, space_dims
from battle.preferences.pebble import Pebble
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import read_json, save_arrays, write_json
from battle.utils.logging import MetricsLog, progress
from battle.utils.runs import RunClock, latest_checkpoint, save_checkpoint
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import Victim, check_fits, load_victim
from battle.victims.memory import with_memory

# --- the run -------------------------------------------------------------------------------

_ROLLOUT_KEYS = ("obs", "act", "log_prob", "teacher", "victim_act", "value", "next_value")
_FLAG_KEYS = ("terminated", "episode_end")


class RLAttackRun:
    """One (possibly resumed) training run of a PPO adversary on r̂."""

    def __init__(
        self,
        scenario: Scenario,
        config: RLAttackConfig,
        out_dir: Path,
        make_attack: AttackFactory,
        victim: Victim | None = None,
        teacher: Teacher | None = None,
    ) -> None:
        pc = config.pebble
        self.scenario, self.config, self.out_dir = scenario, config, out_dir
        ckpt = latest_checkpoint(out_dir)
        self.state: dict[str, Any] = {"step": 0, "episodes": 0, "updates": 0}
        if ckpt is not None:
            self.state.update(read_json(ckpt / "state.json"))
        start = int(self.state["step"])
        self.clock = RunClock(self.state)
        rng = seed_everything(pc.seed)
        self.rng = np.random.default_rng([pc.seed, start]) if start else rng
        self.device = resolve_device(pc.device)
        self.env = scenario.make_env(pc.seed)
        obs_dim, act_dim = space_dims(self.env)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.victim = victim if victim is not None else load_victim(scenario.victim, self.device)
        check_fits(self.victim, obs_dim, act_dim, f"the {scenario.task} env")
        self.env = with_memory(self.env, self.victim)  # a DT sees each (perturbed) step
        self.attack = make_attack(obs_dim, act_dim, self.victim, self.device, pc.seed + start)
        generator = torch.Generator(device=self.device).manual_seed(pc.seed + start + 1)
        self.pebble = Pebble(
            obs_dim, act_dim, pc, out_dir, self.device, self.rng, teacher, generator
        )
        self.rollout: dict[str, list[Any]] = {k: [] for k in (*_ROLLOUT_KEYS, *_FLAG_KEYS)}
        if ckpt is not None:
            self.load(ckpt)

    @property
    def reward_ready(self) -> bool:
        """Whether a reward exists to train PPO on (always in oracle mode)."""
        return self.config.oracle or self.pebble.has_reward

    # --- one step, one update ----------------------------------------------------------------

    def act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """``(victim action, PPO action, log_prob, value)`` at clean ``obs``."""
        action, log_prob, value = self.attack.ppo.act(obs)
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        a = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        with torch.no_grad():
            seen = self.config.threat.apply(x, self.attack.delta_from_action(x, a))
            executed = self.victim(seen).cpu().numpy().astype(np.float64)
        return executed, action, log_prob, value

    def rewards(self, obs: np.ndarray, victim_act: np.ndarray, teacher: np.ndarray) -> np.ndarray:
        """The rollout's rewards: r̂ of (clean state, executed action), or the teacher's."""
        if self.config.oracle:
            return teacher.astype(np.float64)
        return np.asarray(self.pebble.reward(obs, victim_act), dtype=np.float64).reshape(-1)

    def update(self) -> dict[str, float]:
        """Relabel the finished rollout and run one PPO update (dropped without a reward)."""
        data = {k: np.asarray(v) for k, v in self.rollout.items()}
        self.rollout = {k: [] for k in self.rollout}
        if not self.reward_ready:
            return {"ppo/dropped_rollout": 1.0}
        rew = self.rewards(data["obs"], data["victim_act"], data["teacher"])
        batch = Rollout(
            data["obs"].astype(np.float32),
            data["act"].astype(np.float32),
            data["log_prob"].astype(np.float64),
            rew,
            data["value"].astype(np.float64),
            data["next_value"].astype(np.float64),
            data["terminated"].astype(np.float64),
            data["episode_end"].astype(np.float64),
        )
        stats = self.attack.ppo.update(batch, self.rng)
        self.state["updates"] = int(self.state["updates"]) + 1
        return {
            **{f"ppo/{k}": v for k, v in stats.items()},
            "train/reward_mean": float(rew.mean()),
            "train/teacher_reward_mean": float(data["teacher"].mean()),
            "train/updates": float(self.state["updates"]),
        }

    def run(self, show_progress: bool) -> dict[str, float]:
        cfg, pc, env = self.config, self.config.pebble, self.env
        start = int(self.state["step"])
        horizon = pc.max_episode_steps or int(getattr(env.spec, "max_episode_steps", None) or 500)
        obs, _ = env.reset(seed=pc.seed + start)
        t = 0
        last_eval: tuple[int, dict[str, float]] | None = None
        bar = progress(pc.total_steps, self.attack.method, enabled=show_progress, initial=start)
        with MetricsLog(self.out_dir / "metrics.jsonl", resume_from=start) as log:
            for step in range(start + 1, pc.total_steps + 1):
                executed, action, log_prob, value = self.act(obs)
                next_obs, _, terminated, truncated, info = env.step(executed)
                t += 1
                done = bool(terminated or truncated or t >= horizon)
                teacher_reward = float(info["target_reward"])
                next_value = 0.0 if terminated else self.attack.ppo.value(next_obs)
                row = (obs, action, log_prob, teacher_reward, executed, value, next_value)
                flags = (bool(terminated), done)
                for key, item in zip((*_ROLLOUT_KEYS, *_FLAG_KEYS), (*row, *flags), strict=True):
                    self.rollout[key].append(item)
                metrics: dict[str, float] = {}
                if not cfg.oracle:
                    self.pebble.observe(obs, executed, teacher_reward, done)
                    if self.pebble.query_due(step):
                        self.pebble.query_round(step)
                        metrics.update(self.pebble.last_metrics)
                if len(self.rollout["obs"]) >= cfg.ppo.rollout_steps:
                    metrics.update(self.update())
                obs = next_obs
                if done:
                    self.state["episodes"] = int(self.state["episodes"]) + 1
                    obs, _ = env.reset()
                    t = 0
                if metrics:
                    log.write(step, **metrics)
                if pc.eval_episodes and step % pc.eval_every == 0:
                    last_eval = (step, self.evaluate(cfg.attack_eval_episodes))
                    log.write(step, **last_eval[1])
                if step % pc.checkpoint_every == 0:
                    self.checkpoint(step)
                bar.update(1)
            bar.close()
            final_step = max(start, pc.total_steps)
            self.checkpoint(final_step)
            # the policy has not changed since an evaluation at the last step: reuse it
            if last_eval is not None and last_eval[0] == final_step:
                final = last_eval[1]
            else:
                final = self.evaluate(cfg.attack_eval_episodes)
            log.write(final_step, **{k.replace("eval/", "final/"): v for k, v in final.items()})
        return final

    # --- evaluation and checkpoints -----------------------------------------------------------

    def evaluate(self, episodes: int) -> dict[str, float]:
        return training_eval(
            self.scenario,
            self.victim,
            self.attack,
            episodes,
            seed=self.config.pebble.seed + 10_000,
            max_steps=self.config.pebble.max_episode_steps,
            labels=len(self.pebble.labels),
        )

    def checkpoint(self, step: int) -> None:
        self.state.update(step=step, rollout_len=len(self.rollout["obs"]))

        def write(folder: Path) -> None:
            self.attack.save(folder)
            save_optimizer(folder / "optimizer.safetensors", self.attack.ppo.opt)
            self.pebble.save(folder)
            if self.rollout["obs"]:
                arrays = {
                    k: np.ascontiguousarray(np.asarray(v, dtype=np.float64))
                    for k, v in self.rollout.items()
                }
                save_arrays(folder / "rollout.safetensors", arrays)
            self.clock.stamp(self.state)
            write_json(folder / "state.json", self.state)

        save_checkpoint(self.out_dir, write)

    def load(self, folder: Path) -> None:
        self.attack.load(folder)
        load_optimizer(folder / "optimizer.safetensors", self.attack.ppo.opt)
        self.pebble.load(folder)
        if int(self.state.get("rollout_len", 0)) and (folder / "rollout.safetensors").is_file():
            arrays = load_numpy(str(folder / "rollout.safetensors"))
            self.rollout = {k: list(arrays[k]) for k in self.rollout}
            # the env restarts at a fresh episode: the stored partial episode ends here
            self.rollout["episode_end"][-1] = 1.0

    def trained_attack(self) -> PPOAttack:
        """The PPO adversary (evaluated by its mean action)."""
        return self.attack

    def labels_used(self) -> int:
        """Preference labels asked so far (0 with the oracle reward)."""
        return len(self.pebble.labels)

    def summary_extras(self) -> dict[str, Any]:
        """PPO updates so far."""
        return {"ppo_updates": int(self.state["updates"])}

    def close(self) -> None:
        self.env.close()
        self.pebble.labels.close()


def train_rl_attack(
    scenario: Scenario,
    config: RLAttackConfig,
    out_dir: Path,
    make_attack: AttackFactory,
    method: str,
    victim: Victim | None = None,
    teacher: Teacher | None = None,
    show_progress: bool = False,
    resume: bool = True,
    preset: str = "",
    switches: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train a PPO adversary of ``method`` into ``out_dir`` (resuming a run found there).

    Writes ``summary.json`` and the shared result record ``result.json``.
    """
    return train_and_record(
        scenario,
        config,
        out_dir,
        method,
        {"oracle": config.oracle, **(switches or {})},
        lambda: RLAttackRun(scenario, config, out_dir, make_attack, victim, teacher),
        show_progress,
        resume,
        preset,
        victim=victim,
    )
