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

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from safetensors.numpy import load_file as load_numpy
from safetensors.numpy import save_file as save_numpy
from safetensors.torch import save_file as save_torch

from battle.agents.ppo import PPO, PPOConfig, Rollout
from battle.attacks.base import AttackReport, evaluate_attack, training_eval
from battle.attacks.records import write_record
from battle.attacks.threat import Norm, ThreatModel
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.preferences.intention import RESUMABLE_CHANGES
from battle.preferences.pebble import PEBBLE_PRESETS, Pebble, PebbleConfig
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import (
    config_from_dict,
    config_to_dict,
    load_tensors,
    load_weights,
    read_json,
    save_weights,
    write_json,
    write_meta,
)
from battle.utils.logging import MetricsLog, progress
from battle.utils.runs import latest_checkpoint, prepare_run_folder, save_checkpoint
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import Victim, check_fits, load_victim

ActorMethod = Literal["fgsm", "pgd"]


@dataclass(frozen=True)
class PAADActorConfig:
    """PA-AD's optimisation "actor" (ignored by SA-RL)."""

    method: ActorMethod = "fgsm"
    """fgsm (the authors' MuJoCo code: one signed step from a random start) or pgd."""
    random_start: bool = True
    """Start from noise ~ U(-eps/10, eps/10) (the authors' ``eps / attack_steps``)."""
    pgd_steps: int = 10
    """Steps of the pgd actor."""
    pgd_step_size: float = 0.25
    """Step of the pgd actor as a fraction of eps (each step is projected into the ball)."""

    def __post_init__(self) -> None:
        if self.method not in ("fgsm", "pgd"):
            raise BattleError(f"unknown PA-AD actor {self.method!r}; valid: fgsm, pgd")
        if self.pgd_steps < 1 or not self.pgd_step_size > 0:
            raise BattleError("the PA-AD actor needs pgd_steps >= 1 and pgd_step_size > 0")


@dataclass(frozen=True)
class RLAttackConfig:
    """An RL-trained baseline: PEBBLE schedule, threat model, PPO adversary, reward source."""

    pebble: PebbleConfig = field(default_factory=lambda: PEBBLE_PRESETS["paper"])
    """Preference schedule, label budget, total steps, episode length, evaluation, seed.

    Its ``sac``, ``unsup_steps`` entropy pre-training, ``random_steps`` actions and ``oracle``
    are not used (the first query still comes at ``random_steps + unsup_steps``).
    """
    threat: ThreatModel = field(default_factory=ThreatModel)
    """Budget eps, norm and perturbed dimensions."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The adversary's PPO (defaults: the paper's Table 4)."""
    oracle: bool = False
    """Reward = the teacher's true target reward instead of r̂; no queries are asked."""
    attack_eval_episodes: int = 10
    """Episodes of each attack evaluation (the victim under the deterministic adversary)."""
    actor: PAADActorConfig = field(default_factory=PAADActorConfig)
    """PA-AD's actor (FGSM or PGD); ignored by SA-RL."""

    def __post_init__(self) -> None:
        if self.attack_eval_episodes < 1:
            raise BattleError(f"attack_eval_episodes must be >= 1, got {self.attack_eval_episodes}")


def rl_attack_preset(name: str, **overrides: Any) -> RLAttackConfig:
    """A named preset of the RL baselines with field overrides.

    ``paper``: the PEBBLE paper preset (1M steps) and Table 4's PPO (3x256, lr 5e-5,
    rollouts of 2048). ``cpu``: the PEBBLE cpu preset (30k steps, 640 labels) with a 2x256
    PPO at lr 3e-4 on rollouts of 1000 steps (30 updates; Table 4's lr gives almost no
    learning in 30k steps). ``tiny``: seconds (tests): 300 steps, 16x16 nets, rollouts of 60.
    """
    if name not in PEBBLE_PRESETS:
        raise BattleError(f"unknown preset {name!r}; valid: {', '.join(PEBBLE_PRESETS)}")
    if name == "tiny":
        base = RLAttackConfig(
            pebble=PEBBLE_PRESETS["tiny"],
            ppo=PPOConfig(hidden=(16, 16), lr=1e-3, rollout_steps=60, minibatch=20, epochs=2),
            attack_eval_episodes=1,
            actor=PAADActorConfig(pgd_steps=3),
        )
    elif name == "cpu":
        base = RLAttackConfig(
            pebble=PEBBLE_PRESETS["cpu"],
            ppo=PPOConfig(hidden=(256, 256), lr=3e-4, rollout_steps=1000),
            attack_eval_episodes=5,
        )
    else:
        base = RLAttackConfig()
    return replace(base, **overrides)


class PPOAttack:
    """A PPO policy over the clean state whose action a method turns into a perturbation.

    Subclasses set :attr:`method`, :meth:`action_size` and :meth:`delta_from_action`; the
    rest (sampling, the Attack protocol, saving and loading) is shared.
    """

    method: ClassVar[str] = ""
    POLICY_FILE: ClassVar[str] = "policy.safetensors"
    SETTINGS_FILE: ClassVar[str] = "attack.json"

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        threat: ThreatModel,
        ppo: PPOConfig,
        device: torch.device,
        seed: int = 0,
    ) -> None:
        self.obs_dim, self.act_dim, self.threat, self.device = obs_dim, act_dim, threat, device
        self.ppo_config, self.seed = ppo, seed
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.ppo = PPO(obs_dim, self.action_size(obs_dim, act_dim), ppo, device, self.generator)

    @staticmethod
    def action_size(obs_dim: int, act_dim: int) -> int:
        """Size of the PPO policy's action."""
        raise NotImplementedError

    def delta_from_action(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Delta (for the threat model) at clean ``obs`` for PPO action ``action``."""
        raise NotImplementedError

    def reseed(self, seed: int) -> None:
        """Restart the attack's random stream (policy sampling, actor noise)."""
        self.generator.manual_seed(seed)

    def policy_action(self, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """The PPO policy's mean action, or a sample of it."""
        with torch.no_grad():
            loc, log_std = self.ppo.policy.dist_params(obs.to(self.device, torch.float32))
            if deterministic:
                return loc
            noise = torch.randn(loc.shape, generator=self.generator, device=self.device)
            return loc + noise * log_std.exp()

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """Delta at ``obs``: the method applied to the (mean or sampled) PPO action."""
        x = obs.to(self.device, torch.float32)
        return self.delta_from_action(x, self.policy_action(x, deterministic)).to(obs.dtype)

    def settings(self) -> dict[str, Any]:
        """What :meth:`save` records besides the weights (subclasses add theirs)."""
        return {
            "method": self.method,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "threat": asdict(self.threat),
            "ppo": asdict(self.ppo_config),
            "seed": self.seed,
        }

    def save(self, folder: Path) -> None:
        """Write the policy (safetensors) and ``attack.json`` into ``folder``."""
        folder.mkdir(parents=True, exist_ok=True)
        save_weights(folder / self.POLICY_FILE, self.ppo.policy)
        write_json(folder / self.SETTINGS_FILE, self.settings())

    def load(self, folder: Path) -> None:
        """Read the policy weights :meth:`save` wrote."""
        load_weights(folder / self.POLICY_FILE, self.ppo.policy)


def read_attack_settings(folder: Path, method: str) -> dict[str, Any]:
    """``attack.json`` of a saved attack, with the threat model and PPO config rebuilt."""
    settings = read_json(folder / PPOAttack.SETTINGS_FILE)
    if settings.get("method") != method:
        raise BattleError(f"{folder} holds a {settings.get('method')!r} attack, not {method!r}")
    threat = dict(settings["threat"])
    norm: Norm = threat["norm"]
    settings["threat"] = ThreatModel(float(threat["eps"]), norm, tuple(threat["dims"]))
    settings["ppo"] = config_from_dict(PPOConfig, settings["ppo"], f"{folder} ppo")
    return settings


AttackFactory = Callable[[int, int, Victim, torch.device, int], PPOAttack]
"""``(obs_dim, act_dim, victim, device, seed) -> attack`` of one method."""


# --- optimiser state as safetensors --------------------------------------------------------


def save_optimizer(path: Path, opt: torch.optim.Optimizer) -> None:
    """Adam's per-parameter state as flat safetensors (``<index>.<name>``)."""
    tensors: dict[str, torch.Tensor] = {}
    for idx, state in opt.state_dict()["state"].items():
        for name, value in state.items():
            t = value if isinstance(value, torch.Tensor) else torch.tensor(float(value))
            tensors[f"{idx}.{name}"] = t.detach().cpu().contiguous()
    save_torch(tensors, str(path))


def load_optimizer(path: Path, opt: torch.optim.Optimizer) -> None:
    """Read what :func:`save_optimizer` wrote into an optimiser of the same parameters."""
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in load_tensors(path).items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    full = opt.state_dict()
    full["state"] = state
    opt.load_state_dict(full)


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
        rng = seed_everything(pc.seed)
        self.rng = np.random.default_rng([pc.seed, start]) if start else rng
        self.device = resolve_device(pc.device)
        self.env = scenario.make_env(pc.seed)
        obs_dim = int(np.prod(self.env.observation_space.shape or (0,)))
        act_dim = int(np.prod(self.env.action_space.shape or (0,)))
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.victim = victim if victim is not None else load_victim(scenario.victim, self.device)
        check_fits(self.victim, obs_dim, act_dim, f"the {scenario.task} env")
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
        with MetricsLog(self.out_dir / "metrics.jsonl") as log:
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
                save_numpy(arrays, str(folder / "rollout.safetensors"))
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
    started = time.time()
    resumable = {f"pebble.{k}" for k in RESUMABLE_CHANGES} | {"attack_eval_episodes"}
    resumed = prepare_run_folder(out_dir, config_to_dict(config), scenario, resume, resumable)
    if not resumed:
        write_meta(out_dir, config.pebble.seed, method=method)
    run = RLAttackRun(scenario, config, out_dir, make_attack, victim, teacher)
    try:
        final = run.run(show_progress)
        report: AttackReport = evaluate_attack(
            scenario,
            run.victim,
            run.attack,
            config.attack_eval_episodes,
            seed=config.pebble.seed + 20_000,
            max_steps=config.pebble.max_episode_steps,
        )
    finally:
        run.close()
    wall = round(time.time() - started, 1)
    labels = len(run.pebble.labels)
    summary = {
        "method": method,
        "scenario": scenario.name,
        "task": scenario.task,
        "steps": config.pebble.total_steps,
        "labels": labels,
        "ppo_updates": int(run.state["updates"]),
        "final": final,
        "report": report.summary(),
        "wall_clock_s": wall,
    }
    write_json(out_dir / "summary.json", summary)
    write_record(
        out_dir,
        method,
        {"oracle": config.oracle, **(switches or {})},
        scenario,
        config.threat.eps,
        config.threat.norm,
        config.pebble.seed,
        preset,
        config.pebble.total_steps,
        labels,
        report,
        wall,
    )
    return summary
