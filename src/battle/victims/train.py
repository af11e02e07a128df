"""Training victims: the fast zoo recipe (BC warm start + SAC fine-tune) and pure SAC.

``bc-sac`` (the zoo recipe, minutes per task on a CPU):

1. *Demonstrations.* Meta-World's scripted expert acts with DART noise (its action plus
   Gaussian noise of std ``dart_noise`` is executed; the clean expert action is the label),
   so the data covers the states a slightly wrong policy visits. The expert reads the true
   goal; the victim sees the goal-hidden observation.
2. *Warm start.* The SAC actor's mean ``tanh(loc(s))`` is regressed onto the expert's actions.
3. *SAC fine-tune.* Ordinary SAC on the task reward, replay buffer seeded with the
   demonstrations; the critic first trains alone for ``critic_warmup`` updates, then actor,
   critic and temperature train together, the actor's loss keeping a behaviour-cloning term
   scaled like TD3+BC (``bc_weight * mean|Q|`` times the squared error on demonstrations)
   so early critic errors cannot wreck the warm start.

``sac`` (the paper's recipe): plain SAC from scratch, ``random_steps`` uniform actions first,
the Table 5 hyper-parameters, 1M steps. Hours per task on a CPU; use a GPU.

Every ``checkpoint_every`` SAC steps the SAC networks, replay buffer, demonstrations and step
count go to ``OUT/checkpoint/``; training the same config into the same folder again resumes
from there (the episode in progress is cut, the optimisers' moments start fresh), so a killed
long run loses at most ``checkpoint_every`` steps. The resumed run may ask for more or fewer
``sac_steps`` (not fewer than the checkpoint's): a run that will not finish in time can be
stopped and its victim written from the last checkpoint. The checkpoint is removed once the
victim is written.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from safetensors.torch import load_file

from battle.agents.buffer import ReplayBuffer
from battle.agents.networks import adam
from battle.agents.sac import SAC, SAC_PRESETS, SACConfig
from battle.envs.metaworld import ACT_DIM, OBS_DIM, check_task, make_metaworld_env, scripted_expert
from battle.errors import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, BattleError, check_fields
from battle.utils.checkpoint import config_to_dict, read_json, save_tensors, write_json
from battle.utils.logging import MetricsLog, progress, say
from battle.utils.runs import latest_checkpoint, save_checkpoint
from battle.utils.seeding import resolve_device, seed_everything

Recipe = Literal["bc-sac", "sac"]


@dataclass(frozen=True)
class VictimTrainConfig:
    """How to train one victim."""

    task: str = "faucet-open"
    """Meta-World v3 task (any; the default, faucet-open, is the victim the default
    attack attacks: faucet-close, the default target task, is its opposite)."""
    recipe: Recipe = "bc-sac"
    """``bc-sac`` (fast: BC warm start + SAC fine-tune) or ``sac`` (the paper's pure SAC)."""
    seed: int = 0
    """Seed of everything (env layouts, networks, noise)."""
    goal_visible: bool = False
    """Whether the victim sees the goal coordinates."""
    demo_episodes: int = 40
    """bc-sac: scripted-expert episodes for the warm start."""
    demo_steps: int = 200
    """bc-sac: steps per demonstration episode."""
    dart_noise: float = 0.3
    """bc-sac: std of the Gaussian noise added to executed expert actions."""
    bc_updates: int = 4000
    """bc-sac: Adam steps of the warm start."""
    bc_batch: int = 256
    """bc-sac: minibatch of the warm start."""
    bc_lr: float = 1e-3
    """bc-sac: learning rate of the warm start."""
    bc_weight: float = 2.5
    """bc-sac: weight of the behaviour-cloning term during fine-tuning (0 turns it off)."""
    critic_warmup: int = 2000
    """bc-sac: critic-only updates before the actor starts to change."""
    sac_steps: int = 10000
    """Environment steps of SAC (fine-tune for bc-sac, all of training for sac); resuming a
    killed run may change it (down to its checkpoint's step, to write the victim from there)."""
    random_steps: int = 0
    """Uniform random actions before SAC acts (pure SAC)."""
    episode_steps: int = 200
    """Training episode length (evaluation always runs the full 500 steps)."""
    buffer_size: int = 1_000_000
    """Replay capacity."""
    sac: SACConfig = field(default_factory=lambda: SAC_PRESETS["cpu"])
    """SAC hyper-parameters."""
    eval_episodes: int = 50
    """Episodes of the final evaluation."""
    checkpoint_every: int = 50_000
    """SAC steps between resumable checkpoints in ``OUT/checkpoint/`` (0: none)."""
    device: str = "auto"
    """``cpu``, ``cuda`` or ``auto``."""

    def __post_init__(self) -> None:
        check_task(self.task)
        if self.recipe not in ("bc-sac", "sac"):
            raise BattleError(f"unknown recipe {self.recipe!r}; valid: bc-sac, sac")
        check_fields(
            self,
            **dict.fromkeys(
                ("demo_episodes", "demo_steps", "bc_updates", "bc_batch", "eval_episodes"),
                AT_LEAST_ONE,
            ),
            **dict.fromkeys(("episode_steps", "buffer_size"), AT_LEAST_ONE),
            **dict.fromkeys(
                ("sac_steps", "random_steps", "critic_warmup", "checkpoint_every", "seed"),
                NON_NEGATIVE,
            ),
            **dict.fromkeys(("dart_noise", "bc_weight"), NON_NEGATIVE),
            bc_lr=POSITIVE,
        )


VICTIM_PRESETS: dict[str, VictimTrainConfig] = {
    "cpu": VictimTrainConfig(),
    "paper": VictimTrainConfig(
        recipe="sac",
        sac_steps=1_000_000,
        random_steps=9000,
        episode_steps=500,
        sac=SAC_PRESETS["paper"],
    ),
    "tiny": VictimTrainConfig(
        demo_episodes=2,
        demo_steps=50,
        bc_updates=50,
        bc_batch=32,
        critic_warmup=20,
        sac_steps=100,
        episode_steps=50,
        buffer_size=10_000,
        sac=SAC_PRESETS["tiny"],
        eval_episodes=2,
    ),
}
"""Named recipes: ``cpu`` (the zoo's), ``paper`` (pure SAC, Table 5), ``tiny`` (tests)."""


def collect_demonstrations(
    config: VictimTrainConfig, rng: np.random.Generator, buffer: ReplayBuffer
) -> tuple[np.ndarray, np.ndarray]:
    """DART demonstrations: returns (goal-hidden obs, clean expert action); fills ``buffer``."""
    env = make_metaworld_env(config.task, config.seed, goal_visible=True)
    expert = scripted_expert(config.task)
    obs_list, act_list = [], []
    for ep in range(config.demo_episodes):
        obs, _ = env.reset(seed=config.seed if ep == 0 else None)
        for _ in range(config.demo_steps):
            label = np.clip(expert(obs), -1.0, 1.0)
            executed = np.clip(label + rng.normal(0.0, config.dart_noise, ACT_DIM), -1.0, 1.0)
            seen = _visible(obs, config.goal_visible)
            next_obs, reward, terminated, _, _ = env.step(executed)
            obs_list.append(seen)
            act_list.append(label)
            buffer.add(
                seen, executed, float(reward), _visible(next_obs, config.goal_visible), terminated
            )
            obs = next_obs
    env.close()
    return np.asarray(obs_list, dtype=np.float32), np.asarray(act_list, dtype=np.float32)


def _visible(obs: np.ndarray, goal_visible: bool) -> np.ndarray:
    out = np.asarray(obs, dtype=np.float64).copy()
    if not goal_visible:
        out[36:39] = 0.0
    return out


def behaviour_clone(
    agent: SAC,
    obs: np.ndarray,
    act: np.ndarray,
    config: VictimTrainConfig,
    rng: np.random.Generator,
) -> float:
    """Regress the actor's mean action onto the demonstrations; returns the last loss."""
    opt = adam(agent.actor.parameters(), lr=config.bc_lr)
    x = torch.as_tensor(obs, device=agent.device)
    y = torch.as_tensor(act, device=agent.device)
    loss = torch.zeros(())
    for _ in range(config.bc_updates):
        idx = torch.as_tensor(rng.integers(0, len(x), size=config.bc_batch), device=agent.device)
        loss = (agent.actor.deterministic(x[idx]) - y[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return float(loss.detach())


def train_victim(
    config: VictimTrainConfig, out: Path, show_progress: bool = True, log_every: int = 1000
) -> dict[str, Any]:
    """Train a victim by ``config``, write its folder to ``out`` and return a summary.

    Resumes from ``out/checkpoint/`` when a killed run of the same config left one there.
    """
    from battle.victims.store import save_victim_actor

    start_time = time.time()
    device = resolve_device(config.device)
    ckpt = latest_checkpoint(out)
    start = _resume_step(out, ckpt, config) if ckpt is not None else 0
    rng = seed_everything(config.seed)
    if start:
        rng = np.random.default_rng([config.seed, start])
    generator = torch.Generator(device=device).manual_seed(config.seed + start)
    agent = SAC(OBS_DIM, ACT_DIM, config.sac, device, generator)
    buffer = ReplayBuffer(OBS_DIM, ACT_DIM, config.buffer_size)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "train_config.json", config_to_dict(config))
    summary: dict[str, Any] = {"task": config.task, "recipe": config.recipe, "seed": config.seed}
    demo_obs = demo_act = None
    with MetricsLog(out / "metrics.jsonl", resume_from=start if ckpt else None) as log:
        summary["resumed_from_step"] = start if ckpt is not None else None
        if ckpt is not None:
            say(f"battle: resuming from step {start} ({out})")
            demo_obs, demo_act = _load_checkpoint(ckpt, agent, buffer)
            summary["bc_loss"] = read_json(ckpt / "state.json").get("bc_loss")
            log.write(start, **{"resume/step": start})
        elif config.recipe == "bc-sac":
            demo_obs, demo_act = collect_demonstrations(config, rng, buffer)
            summary["bc_loss"] = behaviour_clone(agent, demo_obs, demo_act, config, rng)
            log.write(0, **{"bc/loss": summary["bc_loss"], "bc/samples": len(demo_obs)})
            for _ in range(config.critic_warmup):
                agent.update_critic(buffer.sample(config.sac.batch_size, rng, device))
        demos = (demo_obs, demo_act)

        def checkpoint(step: int) -> None:
            state = {"step": step, "updates": agent.updates, "bc_loss": summary.get("bc_loss")}
            _save_checkpoint(out, state, agent, buffer, demos)

        _sac_loop(
            agent, buffer, config, rng, log, demos, (start, checkpoint), show_progress, log_every
        )
    save_victim_actor(out, agent.actor, config.task, config.seed)
    for name in ("checkpoint", "checkpoint.old"):
        shutil.rmtree(out / name, ignore_errors=True)
    summary["env_steps"] = config.sac_steps + (
        config.demo_episodes * config.demo_steps if config.recipe == "bc-sac" else 0
    )
    summary["wall_clock_s"] = round(time.time() - start_time, 1)
    return summary


def _resume_step(out: Path, ckpt: Path, config: VictimTrainConfig) -> int:
    """The step to resume from, after checking the folder holds a run of this config.

    The device may differ (a run started on a CPU can go on on a GPU), and so may
    ``sac_steps``: a killed run can be continued for longer, or finished early at its
    checkpoint (``--sac-steps`` equal to the checkpoint's step writes the victim at once).
    """
    held_path = out / "train_config.json"
    held = read_json(held_path) if held_path.is_file() else {}
    wanted = json.loads(json.dumps(config_to_dict(config)))
    for free in ("device", "sac_steps"):
        held.pop(free, None)
        wanted.pop(free, None)
    if held != wanted:
        raise BattleError(
            f"{out} holds a checkpoint of a different victim training; "
            "use another --out or delete its checkpoint/ folder"
        )
    step = int(read_json(ckpt / "state.json")["step"])
    if step > config.sac_steps:
        raise BattleError(
            f"{out}'s checkpoint is at SAC step {step}, past --sac-steps {config.sac_steps}; "
            f"pass --sac-steps {step} (or more) to finish it from there"
        )
    return step


def _save_checkpoint(
    out: Path,
    state: dict[str, Any],
    agent: SAC,
    buffer: ReplayBuffer,
    demos: tuple[np.ndarray | None, np.ndarray | None],
) -> None:
    def write(folder: Path) -> None:
        agent.save(folder)
        buffer.save(folder / "replay.safetensors")
        if demos[0] is not None and demos[1] is not None:
            tensors = {"obs": torch.as_tensor(demos[0]), "act": torch.as_tensor(demos[1])}
            save_tensors(folder / "demos.safetensors", tensors)
        write_json(folder / "state.json", state)

    save_checkpoint(out, write)


def _load_checkpoint(
    ckpt: Path, agent: SAC, buffer: ReplayBuffer
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Restore SAC, replay buffer and update count; returns the demonstrations, if any."""
    agent.load(ckpt)
    agent.updates = int(read_json(ckpt / "state.json")["updates"])
    buffer.load(ckpt / "replay.safetensors")
    if not (ckpt / "demos.safetensors").is_file():
        return None, None
    demos = load_file(str(ckpt / "demos.safetensors"))
    return demos["obs"].numpy(), demos["act"].numpy()


def _sac_loop(
    agent: SAC,
    buffer: ReplayBuffer,
    config: VictimTrainConfig,
    rng: np.random.Generator,
    log: MetricsLog,
    demos: tuple[np.ndarray | None, np.ndarray | None],
    resume: tuple[int, Callable[[int], None]],
    show_progress: bool,
    log_every: int,
) -> None:
    """Online SAC on the task reward from step ``resume[0] + 1``, with the optional BC term.

    ``resume[1](step)`` writes a checkpoint every ``config.checkpoint_every`` steps.
    """
    (demo_obs, demo_act), (start, checkpoint) = demos, resume
    env = make_metaworld_env(config.task, config.seed + 1, config.goal_visible)
    device, batch_size = agent.device, config.sac.batch_size
    obs, _ = env.reset(seed=config.seed + 1 + start)
    ep_steps, ep_return, ep_success = 0, 0.0, False
    recent: list[float] = []
    bar = progress(config.sac_steps, f"sac {config.task}", enabled=show_progress, initial=start)
    for step in range(start + 1, config.sac_steps + 1):
        if step <= config.random_steps:
            action = rng.uniform(-1.0, 1.0, ACT_DIM)
        else:
            action = agent.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        ep_steps += 1
        ep_return += float(reward)
        ep_success = ep_success or bool(info["success"])
        buffer.add(obs, action, float(reward), next_obs, terminated)
        obs = next_obs
        if terminated or truncated or ep_steps >= config.episode_steps:
            recent = ([*recent, float(ep_success)])[-10:]
            log.write(
                step, **{"train/episode_return": ep_return, "train/success": float(ep_success)}
            )
            obs, _ = env.reset()
            ep_steps, ep_return, ep_success = 0, 0.0, False
        if step > config.random_steps and len(buffer) >= batch_size:
            batch = buffer.sample(batch_size, rng, device)
            critic = agent.update_critic(batch)
            aux = None
            if demo_obs is not None and demo_act is not None and config.bc_weight > 0:
                aux = _bc_term(
                    demo_obs, demo_act, rng, batch_size, device, config.bc_weight * abs(critic["q"])
                )
            agent.updates += 1
            metrics = dict(critic)
            if agent.updates % config.sac.actor_update_every == 0:
                metrics.update(agent.update_actor(batch, aux))
            if agent.updates % config.sac.target_update_every == 0:
                agent.soft_update_targets()
            if step % log_every == 0:
                log.write(step, **{f"sac/{k}": v for k, v in metrics.items()})
        if config.checkpoint_every and step % config.checkpoint_every == 0:
            if step < config.sac_steps:
                checkpoint(step)
        if step % 500 == 0 and recent:
            bar.set_postfix(success=f"{np.mean(recent):.2f}")
        bar.update(1)
    bar.close()
    env.close()


def _bc_term(
    demo_obs: np.ndarray,
    demo_act: np.ndarray,
    rng: np.random.Generator,
    batch_size: int,
    device: torch.device,
    scale: float,
) -> Any:
    idx = rng.integers(0, len(demo_obs), size=batch_size)
    x = torch.as_tensor(demo_obs[idx], device=device)
    y = torch.as_tensor(demo_act[idx], device=device)

    def loss(actor: torch.nn.Module) -> torch.Tensor:
        return scale * (actor.deterministic(x) - y).pow(2).mean()  # type: ignore[operator]

    return loss


def preset(name: str, **overrides: Any) -> VictimTrainConfig:
    """A named recipe with field overrides."""
    if name not in VICTIM_PRESETS:
        raise BattleError(f"unknown preset {name!r}; valid: {', '.join(VICTIM_PRESETS)}")
    return replace(VICTIM_PRESETS[name], **overrides)
