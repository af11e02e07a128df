"""Robust training by alternation (ATLA): a SAC agent and an attacker, one phase at a time.

The run's phases, in order: agent 1, attacker 1, agent 2, ..., attacker R-1, agent R
(see :mod:`battle.robust.config`).

* *Agent phase r*: SAC on the agent's own task, in its own env, for ``agent_steps`` env steps.
  Each episode is attacked with probability ``attack_prob`` by attacker r-1 (none in phase
  1): the agent acts on, and its replay stores, the perturbed observations (ATLA's agent
  trajectory stores the perturbed states; the perturbed next state is the one the agent sees
  next). The attack samples its perturbation (its training-time behaviour); the true state is
  never touched. The recipe's warm start (``bc-sac``: DART demonstrations, behaviour cloning,
  critic warm-up, a BC term in the actor loss) runs once before phase 1.
* *Attacker phase r*: the frozen agent of phase r is written as a victim folder
  (``rounds/roundRR/agent``) and a fresh attack of the chosen method is trained against it
  through the method registry on scenario ``opposite`` of the agent's task (the target is
  the opposite behaviour: door-lock's is door-unlock), into ``rounds/roundRR/attacker``.
  BATTLE's intention policy of the target behaviour does not depend on the agent, so it is
  learned once (a ``battle pbrl`` run in ``intention/``, or a given one) and every round's
  attacker uses it as ``intention="pretrained"``; only the adversary and h_w train per round.

Resuming: after every phase the agent's SAC, its replay, the demonstrations and the phase
count go to ``checkpoint/`` (atomically); running the same config into the same folder again
starts from the next phase. A killed agent phase is run again from its start; a killed
attacker phase resumes from the attack run's own checkpoint. The final agent is written to
``agent/`` as a victim folder (``battle.victims.load_victim(run / "agent")``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from battle.agents.buffer import ReplayBuffer
from battle.agents.sac import SAC
from battle.attacks.base import Attack, perturb
from battle.attacks.registry import RunSettings
from battle.attacks.saved import load_attack
from battle.envs.metaworld import ACT_DIM, OBS_DIM, make_metaworld_env
from battle.robust.attackers import attack_config, attack_scenario, ensure_intention, train_attacker
from battle.robust.config import RobustConfig, atla_label
from battle.utils.checkpoint import (
    config_to_dict,
    read_json,
    write_json,
    write_meta,
)
from battle.utils.logging import MetricsLog, progress
from battle.utils.runs import RunClock, latest_checkpoint, prepare_run_folder, run_lock
from battle.utils.runs import save_checkpoint as swap_checkpoint
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import save_victim_actor
from battle.victims.train import (
    VictimTrainConfig,
    _bc_term,
    behaviour_clone,
    collect_demonstrations,
)

AGENT_DIR = "agent"
"""Run-folder subfolder with the final agent, a victim folder."""
INTENTION_DIR = "intention"
"""Run-folder subfolder with the BATTLE intention's ``battle pbrl`` run (when learned here)."""


def round_dir(out: Path, r: int) -> Path:
    """The folder of round ``r`` (its frozen agent and the attacker trained against it)."""
    return out / "rounds" / f"round{r:02d}"


class RobustRun:
    """The state of one robust run: the agent's SAC, its replay and the phase count."""

    def __init__(self, config: RobustConfig, out: Path, show_progress: bool = False) -> None:
        self.config, self.out, self.show_progress = config, out, show_progress
        self.recipe: VictimTrainConfig = config.agent_recipe()
        self.device = resolve_device(config.device)
        seed_everything(config.seed)
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self.agent = SAC(OBS_DIM, ACT_DIM, self.recipe.sac, self.device, self.generator)
        self.buffer = ReplayBuffer(OBS_DIM, ACT_DIM, self.recipe.buffer_size)
        self.demos: tuple[np.ndarray, np.ndarray] | None = None
        self.state: dict[str, Any] = {"phases_done": 0, "agent_step": 0, "phases": []}
        ckpt = latest_checkpoint(out)
        if ckpt is not None:
            self.load(ckpt)
        self.clock = RunClock(self.state)
        self.attack: Attack | None = None
        self.env: Any = None
        """The agent's env, made once and reseeded at each agent phase's start."""

    @property
    def phases(self) -> int:
        """Phases of the whole run: R agent phases and R - 1 attacker phases."""
        return 2 * self.config.rounds - 1

    def run(self) -> dict[str, Any]:
        """Every phase from the checkpoint's on; the final agent; the summary."""
        cfg = self.config
        done = int(self.state["phases_done"])
        log_path, resume_from = self.out / "metrics.jsonl", int(self.state["agent_step"])
        with MetricsLog(log_path, resume_from=resume_from) as log, self.closing():
            if done == 0 and self.state["agent_step"] == 0:
                self.warm_start(log)
            if done > 0 and done % 2 == 0 and cfg.rounds > 1:  # an attacker phase was the last
                self.attack = load_attack(round_dir(self.out, done // 2) / "attacker")[2]
            for phase in range(done, self.phases):
                r = phase // 2 + 1
                if phase % 2 == 0:
                    record = self.agent_phase(r, log)
                    self.save_agent(round_dir(self.out, r) / "agent", r)
                else:
                    record = self.attacker_phase(r)
                self.state["phases"] = [*self.state["phases"], record]
                self.state["phases_done"] = phase + 1
                self.checkpoint()
        self.save_agent(self.out / AGENT_DIR, cfg.rounds)
        summary = {
            "task": cfg.task,
            "attacker": cfg.attacker,
            "model": atla_label(cfg.attacker),
            "target_task": cfg.target_task,
            "rounds": cfg.rounds,
            "agent_steps": int(self.state["agent_step"]),
            "intention_run": self.intention_run(),
            "phases": self.state["phases"],
            "agent": str(self.out / AGENT_DIR),
            "wall_clock_s": round(self.clock.elapsed(), 1),
        }
        write_json(self.out / "summary.json", summary)
        return summary

    def intention_run(self) -> str:
        """The BATTLE attackers' intention run (empty: none, another attacker or one round)."""
        cfg = self.config
        if cfg.attacker != "battle" or cfg.rounds < 2:
            return ""
        return cfg.intention_run or str(self.out / INTENTION_DIR)

    @contextmanager
    def closing(self) -> Iterator[None]:
        """Close the agent's env when the block ends (normally or not)."""
        try:
            yield
        finally:
            if self.env is not None:
                self.env.close()
                self.env = None

    # --- phases ---------------------------------------------------------------------------

    def warm_start(self, log: MetricsLog) -> None:
        """The recipe's warm start (bc-sac: demonstrations, behaviour cloning, critic warm-up)."""
        if self.recipe.recipe != "bc-sac":
            return
        rng = np.random.default_rng([self.config.seed, 0])
        obs, act = collect_demonstrations(self.recipe, rng, self.buffer)
        self.demos = (obs, act)
        loss = behaviour_clone(self.agent, obs, act, self.recipe, rng)
        log.write(0, **{"bc/loss": loss, "bc/samples": len(obs)})
        for _ in range(self.recipe.critic_warmup):
            self.agent.update_critic(
                self.buffer.sample(self.recipe.sac.batch_size, rng, self.device)
            )

    def agent_phase(self, r: int, log: MetricsLog) -> dict[str, Any]:
        """SAC on the agent's task for ``agent_steps``, episodes attacked with ``attack_prob``."""
        cfg, recipe, agent = self.config, self.recipe, self.agent
        rng = np.random.default_rng([cfg.seed, 2 * r - 1])
        self.generator.manual_seed(cfg.seed + 7919 * r)
        env_seed = cfg.seed + 1 + 1000 * r
        if self.env is None:  # the same env whichever phase a (resumed) invocation starts at
            self.env = make_metaworld_env(cfg.task, cfg.seed + 1, recipe.goal_visible)
        env = self.env
        start = int(self.state["agent_step"])
        returns: list[float] = []
        successes: list[float] = []
        attacked_eps: list[float] = []
        bar = progress(cfg.agent_steps, f"agent round {r}", enabled=self.show_progress)

        def episode() -> tuple[np.ndarray, bool]:
            obs, _ = env.reset() if returns or attacked_eps else env.reset(seed=env_seed)
            return obs, self.attack is not None and bool(rng.random() < cfg.attack_prob)

        def seen(obs: np.ndarray, attacked: bool) -> np.ndarray:
            if not attacked or self.attack is None:
                return np.asarray(obs, dtype=np.float32)
            x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
            return perturb(self.attack, x, deterministic=False).numpy()

        obs, attacked = episode()
        view, ep_steps, ep_return, ep_success = seen(obs, attacked), 0, 0.0, False
        for i in range(cfg.agent_steps):
            step = start + i + 1
            if step <= recipe.random_steps:
                action = rng.uniform(-1.0, 1.0, ACT_DIM)
            else:
                action = agent.act(view)
            next_obs, reward, terminated, truncated, info = env.step(action)
            next_view = seen(next_obs, attacked)
            self.buffer.add(view, action, float(reward), next_view, terminated)
            view, ep_steps = next_view, ep_steps + 1
            ep_return, ep_success = ep_return + float(reward), ep_success or bool(info["success"])
            if terminated or truncated or ep_steps >= recipe.episode_steps:
                returns.append(ep_return)
                successes.append(float(ep_success))
                attacked_eps.append(float(attacked))
                log.write(
                    step,
                    **{
                        "train/episode_return": ep_return,
                        "train/success": float(ep_success),
                        "train/attacked": float(attacked),
                        "train/round": r,
                    },
                )
                obs, attacked = episode()
                view, ep_steps, ep_return, ep_success = seen(obs, attacked), 0, 0.0, False
            if step > recipe.random_steps and len(self.buffer) >= recipe.sac.batch_size:
                self.sac_update(rng)
            bar.update(1)
        bar.close()
        self.state["agent_step"] = start + cfg.agent_steps
        return {
            "phase": "agent",
            "round": r,
            "steps": cfg.agent_steps,
            "episodes": len(returns),
            "attacked_share": float(np.mean(attacked_eps)) if attacked_eps else 0.0,
            "mean_return": float(np.mean(returns)) if returns else None,
            "success": float(np.mean(successes)) if successes else None,
        }

    def sac_update(self, rng: np.random.Generator) -> None:
        """One SAC update, with the recipe's behaviour-cloning term where it has demonstrations."""
        agent, recipe = self.agent, self.recipe
        batch = self.buffer.sample(recipe.sac.batch_size, rng, self.device)
        critic = agent.update_critic(batch)
        aux = None
        if self.demos is not None and recipe.bc_weight > 0:
            scale = recipe.bc_weight * abs(critic["q"])
            aux = _bc_term(*self.demos, rng, recipe.sac.batch_size, self.device, scale)
        agent.updates += 1
        if agent.updates % recipe.sac.actor_update_every == 0:
            agent.update_actor(batch, aux)
        if agent.updates % recipe.sac.target_update_every == 0:
            agent.soft_update_targets()

    def attacker_phase(self, r: int) -> dict[str, Any]:
        """A fresh attack of the configured method, trained against the frozen agent of round r."""
        cfg = self.config
        folder = round_dir(self.out, r)
        settings = RunSettings(
            seed=cfg.seed + r,
            oracle=cfg.oracle,
            episodes=cfg.attack_episodes,
            steps=cfg.attacker_steps,
            labels=cfg.attacker_labels,
        )
        intention = None
        if cfg.attacker == "battle":
            intention_settings = RunSettings(
                seed=cfg.seed,
                oracle=cfg.oracle,
                steps=cfg.intention_steps,
                labels=cfg.attacker_labels,
            )
            intention = ensure_intention(
                attack_scenario(cfg.task),
                cfg.preset,
                intention_settings,
                cfg.intention_run,
                self.out / INTENTION_DIR,
                self.show_progress,
            )
        scenario = attack_scenario(cfg.task, folder / "agent")
        config = attack_config(cfg.attacker, cfg.preset, settings, intention)
        self.attack, summary = train_attacker(
            cfg.attacker, scenario, config, folder / "attacker", cfg.preset, self.show_progress
        )
        return {
            "phase": "attacker",
            "round": r,
            "steps": cfg.attacker_steps,
            "attack_success": summary["report"]["attack_success"],
            "clean_success": summary["report"]["clean_success"],
            "folder": str(folder / "attacker"),
        }

    # --- saving ---------------------------------------------------------------------------

    def save_agent(self, folder: Path, r: int) -> None:
        """The agent's actor as a victim folder (loadable by ``battle.victims.load_victim``)."""
        extra = {"robust": {"attacker": self.config.attacker, "round": r}}
        save_victim_actor(folder, self.agent.actor, self.config.task, self.config.seed, extra)

    def checkpoint(self) -> None:
        """SAC, replay, demonstrations and state into ``checkpoint/`` (atomic swap)."""

        def write(folder: Path) -> None:
            self.agent.save(folder)
            self.buffer.save(folder / "replay.safetensors")
            if self.demos is not None:
                demos = {
                    "obs": torch.as_tensor(self.demos[0]),
                    "act": torch.as_tensor(self.demos[1]),
                }
                save_file(demos, str(folder / "demos.safetensors"))
            self.clock.stamp(self.state)
            write_json(folder / "state.json", {**self.state, "updates": self.agent.updates})

        swap_checkpoint(self.out, write)

    def load(self, ckpt: Path) -> None:
        """Restore what :meth:`checkpoint` wrote (the optimisers' moments start fresh)."""
        self.agent.load(ckpt)
        self.buffer.load(ckpt / "replay.safetensors")
        state = read_json(ckpt / "state.json")
        self.agent.updates = int(state.pop("updates", 0))
        self.state = state
        if (ckpt / "demos.safetensors").is_file():
            demos = load_file(str(ckpt / "demos.safetensors"))
            self.demos = (demos["obs"].numpy(), demos["act"].numpy())


def train_robust(config: RobustConfig, out: Path, show_progress: bool = False) -> dict[str, Any]:
    """Run (or resume) the robust training ``config`` in ``out``; returns its summary.

    ``out`` gets ``config.json`` (schema version 2), ``meta.json``, ``metrics.jsonl``,
    ``checkpoint/``, ``rounds/``, ``intention/`` (BATTLE, when learned here), ``agent/`` (the
    final agent) and ``summary.json``. A folder holding a run of another config is refused.
    """
    with run_lock(out):
        # scenario.json: the agent doing its own task (scenario "task"), the robust run's env
        owner = SimpleNamespace(
            name="task", task=config.task, options={"goal_visible": False}, victim=None
        )
        resumed = prepare_run_folder(
            out, config_to_dict(config), owner, resume=True, resumable=("device",)
        )
        if not resumed:
            write_meta(out, config.seed, method=f"robust-{config.attacker}")
        started = time.time()
        summary = RobustRun(config, out, show_progress).run()
        summary["this_invocation_s"] = round(time.time() - started, 1)
        return summary


__all__ = ["AGENT_DIR", "INTENTION_DIR", "RobustRun", "round_dir", "train_robust"]
