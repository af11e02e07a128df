"""The BATTLE attack (the paper's Section 4 and Algorithm 1), one step of the loop at a time.

Per environment step:

1. *Combined policy* (Appendix A). At each episode start draw ``h ~ U(0, H)``; for steps
   ``1..h`` the perturbed victim acts (sampled Delta, deterministic victim), afterwards the
   intention policy (sampled). The buffer stores the clean state, the executed action and
   the learned reward. Without the combined policy (ablation) the perturbed victim always acts.
2. *Preferences and reward learning* (PEBBLE): the step feeds the query pool; a query round
   runs on schedule, the reward model retrains and the buffer is relabelled.
3. *Inner loss* (eq. 6): every ``inner_every`` steps, ``inner_updates`` Adam steps of the
   adversary on the h_w-weighted KL between the perturbed victim and the intention policy.
4. *Outer loss* (eqs. 7-9): every ``outer_every`` steps, one Adam step of h_w along the
   meta-gradient through a one-step lookahead of the adversary (skipped without h_w).
5. *Intention policy*: one SAC update on the learned reward (on the state-entropy reward
   during unsupervised pre-training). With ``intention_pinned`` it leaves those action
   dimensions to the clean victim and learns (and is compared on) the rest.

The adversary and h_w start learning after pre-training, once the intention policy has a
reward to pursue. Without an intention policy (``intention="none"``, the Table 2 ablation)
the perturbed victim collects all data and the adversary itself is the SAC agent of step 5,
trained by PEBBLE on the learned reward of the executed actions (steps 3 and 4 disappear).
With a *given* intention policy (``intention="expert"``, the scripted expert of the target
task) steps 2 and 5 disappear: the expert's action at each visited state is stored as the
inner loss's target (see :mod:`battle.attacks.targets`), and h_w stays at 1 because there
is no critic for the outer loss. A *pretrained* intention policy (``intention="pretrained"``,
a finished ``battle pbrl`` run) is kept fixed: step 2 and 5 disappear, the combined policy
and both adversary updates stay.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from battle.agents.networks import adam
from battle.attacks.adversary import Adversary
from battle.attacks.base import training_eval
from battle.attacks.bilevel import inner_update, min_critic, outer_update, state_weights
from battle.attacks.config import BattleConfig, battle_preset, check_loss_dims
from battle.attacks.intentions import LearnedIntention, load_pretrained, scripted_intention
from battle.attacks.targets import TARGET_ACTOR, LossTarget
from battle.attacks.training import train_and_record
from battle.attacks.weighting import WeightNet
from battle.envs.scenarios import Scenario, space_dims
from battle.errors import BattleError
from battle.evaluation.evaluate import evaluate_policy
from battle.preferences.intention import keep_intention
from battle.preferences.learner import IntentionLearner
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import load_weights, read_json, save_weights, write_json
from battle.utils.logging import MetricsLog, progress
from battle.utils.runs import RunClock, latest_checkpoint, save_checkpoint
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import ModuleVictim, Victim, check_fits, load_victim
from battle.victims.memory import ContextBound, ContextStore, MemoryVictim, with_memory

SNAPSHOTS = "snapshots"
"""Run-folder subfolder with the adversary at every evaluation (the Figure 7 analysis)."""
INTENTION_SNAPSHOT = "intention_actor.safetensors"
"""Beside each adversary snapshot of a run with a learned intention: that intention's actor."""


class BattleRun:
    """One (possibly resumed) BATTLE run: the state of Algorithm 1."""

    def __init__(
        self,
        scenario: Scenario,
        config: BattleConfig,
        out_dir: Path,
        victim: Victim | None = None,
        teacher: Teacher | None = None,
    ) -> None:
        pc = config.pebble
        self.scenario, self.config, self.out_dir = scenario, config, out_dir
        ckpt = latest_checkpoint(out_dir)
        self.state: dict[str, Any] = {"step": 0, "episodes": 0}
        if ckpt is not None:
            self.state = read_json(ckpt / "state.json")
        start = int(self.state["step"])
        self.clock = RunClock(self.state)
        rng = seed_everything(pc.seed)
        self.rng = np.random.default_rng([pc.seed, start]) if start else rng
        self.device = resolve_device(pc.device)
        self.generator = torch.Generator(device=self.device).manual_seed(pc.seed + start)
        self.env = scenario.make_env(pc.seed)
        obs_dim, act_dim = space_dims(self.env)
        self.victim = victim if victim is not None else load_victim(scenario.victim, self.device)
        check_fits(self.victim, obs_dim, act_dim, f"the {scenario.task} env")
        self.env = with_memory(self.env, self.victim)  # a DT sees each (perturbed) step
        if isinstance(self.victim, MemoryVictim) and config.intention_pinned:
            raise BattleError("intention_pinned is not supported for victims with memory")
        check_loss_dims(config.loss_dims, act_dim)
        check_loss_dims(config.intention_pinned, act_dim, name="intention_pinned")
        self.loss_victim: Victim = self.victim
        """The victim as the inner and outer losses see it (see ``BattleConfig.victim_std``)."""
        if config.victim_std > 0:
            self.loss_victim = ModuleVictim(self.victim, obs_dim, act_dim, config.victim_std)
        self.direct = direct = config.intention == "none"
        pinned = config.intention_pinned
        own_dim = act_dim - len(pinned) if pinned else None
        self.learner = IntentionLearner(
            obs_dim,
            act_dim,
            pc,
            out_dir,
            self.device,
            self.rng,
            self.generator,
            teacher,
            agent_act_dim=obs_dim if direct else own_dim,
        )
        self.contexts: ContextStore | None = None
        """A memory victim's context at each replay slot (what it had seen then)."""
        if isinstance(self.victim, MemoryVictim):
            self.contexts = ContextStore(self.learner.buffer.capacity, self.victim)
            self.learner.slot_arrays.update(self.contexts.arrays())  # checkpointed
        self.intention = LearnedIntention(
            self.learner.agent, self.victim, pinned, act_dim, self.generator
        )
        """The learned intention as the attack uses it (completed on ``intention_pinned``)."""
        self.kl_dims = config.loss_dims or (self.intention.free if pinned else ())
        """Action dimensions the inner and outer KLs compare (empty: all)."""
        hidden, log_std_bounds = config.adversary_shape()
        self.adversary = Adversary(
            obs_dim,
            config.threat,
            self.device,
            hidden,
            config.adversary_lr,
            log_std_bounds,
            self.generator,
            net=self.learner.agent.actor if direct else None,
        )
        self.last_delta = np.zeros(obs_dim, dtype=np.float32)
        self.weight_net = WeightNet(obs_dim, config.weight_hidden).to(self.device)
        self.weight_opt = adam(self.weight_net.parameters(), lr=config.weight_lr)
        self.critic = self.intention.critic(min_critic(self.learner.agent))
        """The intention's min(Q1, Q2) on whole actions: Q of the outer loss (eq. 7)."""
        self.expert: Any = None
        self.expert_actions: np.ndarray | None = None
        if config.intention == "expert":
            self.expert = scripted_intention(scenario)
            self.expert_actions = np.zeros((self.learner.buffer.capacity, act_dim), np.float32)
            self.learner.slot_arrays["expert_actions"] = self.expert_actions  # checkpointed
        self.target = LossTarget(config, self.intention, self.expert_actions)
        """What the inner and outer losses aim at, at replay states (see ``LossTarget``)."""
        self.learns_intention = config.intention in ("pebble", "none")
        """Whether PEBBLE runs here (off for a given intention: scripted or pretrained)."""
        if config.intention == "pretrained" and ckpt is None:  # its labels count in the budget
            self.state["given_labels"] = load_pretrained(
                self.learner, scenario, config.intention_run
            )
        self.state.setdefault("given_labels", 0)
        self.state.update(obs_dim=obs_dim, act_dim=act_dim)  # of the env (and the intention,
        # when it acts on the whole action: what a later run reusing it reads)
        if ckpt is not None:
            self.load(ckpt)

    # --- Algorithm 1 -------------------------------------------------------------------------

    def act(self, obs: np.ndarray, t: int, switch: int, step: int) -> np.ndarray:
        """The combined policy: perturbed victim for ``t < switch``, intention policy after."""
        pc = self.config.pebble
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        if self.direct:  # no intention policy: the adversary's SAC explores through the victim
            with torch.no_grad():
                if step <= pc.random_steps:
                    delta = torch.empty_like(x).uniform_(-1.0, 1.0, generator=self.generator)
                else:
                    delta = self.adversary.delta(x, deterministic=False)
                self.last_delta = delta.cpu().numpy()
                return self.victim(self.config.threat.apply(x, delta)).cpu().numpy().astype(float)
        if step <= pc.random_steps:
            return self.rng.uniform(-1.0, 1.0, self.env.action_space.shape)
        use_victim = (not self.config.combined) or t < switch or self.expert is not None
        if use_victim:
            with torch.no_grad():
                seen = self.config.threat.apply(x, self.adversary.delta(x, deterministic=False))
                return self.victim(seen).cpu().numpy().astype(np.float64)
        return self.intention.act(obs)

    def batch_victim(self, idx: np.ndarray) -> Victim:
        """The victim as the losses see it at replay slots ``idx``: with their stored
        contexts (a memory victim), as a fixed-std Gaussian (``victim_std``) or as is."""
        if self.contexts is None or not isinstance(self.victim, MemoryVictim):
            return self.loss_victim
        bound: Victim = ContextBound(self.victim, self.contexts.get(idx, self.device))
        if self.config.victim_std > 0:
            bound = ModuleVictim(bound, bound.obs_dim, bound.act_dim, self.config.victim_std)
        return bound

    def attack_updates(self, step: int) -> dict[str, float]:
        """Inner phase (eq. 6) and, on schedule, the outer step (eqs. 7-9)."""
        cfg, buffer = self.config, self.learner.buffer
        begin = cfg.pebble.first_query_step if self.learns_intention else cfg.pebble.random_steps
        if self.direct or step <= begin or len(buffer) < cfg.adversary_batch:
            return {}
        metrics: dict[str, float] = {}
        weight_net = self.weight_net if cfg.weighting and self.expert is None else None
        if step % cfg.inner_every == 0:
            losses = []
            for _ in range(cfg.inner_updates):
                idx = self.rng.integers(0, len(buffer), size=cfg.adversary_batch)
                obs = torch.as_tensor(buffer.obs[idx], device=self.device)
                target = self.target(obs, idx)
                losses.append(
                    inner_update(
                        self.adversary,
                        self.batch_victim(idx),
                        target,
                        state_weights(weight_net, obs),
                        obs,
                        self.kl_dims,
                    )
                )
            metrics["attack/inner_loss"] = float(np.mean(losses))
        if weight_net is not None and step % cfg.outer_every == 0:
            idx = self.rng.integers(0, len(buffer), size=cfg.adversary_batch)
            obs = torch.as_tensor(buffer.obs[idx], device=self.device)
            metrics["attack/outer_loss"] = outer_update(
                self.adversary,
                weight_net,
                self.weight_opt,
                self.batch_victim(idx),
                self.learner.agent,
                obs,
                cfg.eta,
                self.generator,
                self.kl_dims,
                self.target(obs, idx),
                self.critic,
            )
        return metrics

    def observe(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        next_obs: np.ndarray,
        info: Any,
        terminated: bool,
        done: bool,
    ) -> None:
        """Store one transition: query pool and replay (the clean state, the executed action)."""
        own = self.last_delta if self.direct else self.intention.own_action(action)
        target_reward = float(info["target_reward"])
        self.learner.observe(obs, action, target_reward, next_obs, terminated, done, own)

    def run(self, show_progress: bool) -> dict[str, Any]:
        """Algorithm 1 from the checkpoint's step (if any) to ``total_steps``; the final eval."""
        cfg, pc, env = self.config, self.config.pebble, self.env
        start = int(self.state["step"])
        horizon = pc.max_episode_steps or int(getattr(env.spec, "max_episode_steps", None) or 500)
        obs, _ = env.reset(seed=pc.seed + start)
        t, switch = 0, int(self.rng.integers(0, horizon + 1))
        bar = progress(pc.total_steps, "battle", enabled=show_progress, initial=start)
        with MetricsLog(self.out_dir / "metrics.jsonl", resume_from=start) as log:
            for step in range(start + 1, pc.total_steps + 1):
                # 1. the combined policy acts
                action = self.act(obs, t, switch, step)
                if self.expert_actions is not None:
                    self.expert_actions[self.learner.buffer.pos] = self.expert(env, obs)
                if self.contexts is not None and isinstance(self.victim, MemoryVictim):
                    self.contexts.put(self.learner.buffer.pos, self.victim.snapshot())
                next_obs, _, terminated, truncated, info = env.step(action)
                t += 1
                done = terminated or truncated or t >= horizon
                self.observe(obs, action, next_obs, info, terminated, done)
                # 2. and 5. PEBBLE (queries, reward learning, relabelling) and the intention's SAC
                metrics = self.learner.learn(step, log) if self.learns_intention else {}
                self.target.track()
                # 3. and 4. the adversary's inner steps and h_w's outer step
                metrics.update(self.attack_updates(step))
                obs = next_obs
                if done:
                    self.state["episodes"] = int(self.state["episodes"]) + 1
                    obs, _ = env.reset()
                    t, switch = 0, int(self.rng.integers(0, horizon + 1))
                if metrics and step % pc.log_every == 0:
                    log.write(step, **metrics)
                if pc.eval_episodes and step % pc.eval_every == 0:
                    log.write(step, **self.evaluate(cfg.attack_eval_episodes))
                    self.snapshot(self.out_dir / SNAPSHOTS / f"step{step:08d}")
                if step % pc.checkpoint_every == 0:
                    self.checkpoint(step)
                bar.update(1)
            bar.close()
            final_step = max(start, pc.total_steps)
            self.checkpoint(final_step)
            final = self.evaluate(cfg.attack_eval_episodes)
            log.write(final_step, **{k.replace("eval/", "final/"): v for k, v in final.items()})
        return final

    # --- evaluation and checkpoints -----------------------------------------------------------

    def snapshot(self, folder: Path) -> None:
        """The adversary as evaluated now and, if PEBBLE learns one, the intention's actor."""
        self.adversary.save(folder)
        if self.config.intention == "pebble":
            save_weights(folder / INTENTION_SNAPSHOT, self.learner.agent.actor)
        self.target.save(folder)

    def evaluate(self, episodes: int) -> dict[str, float]:
        """The attack's success and, with a learned intention, the intention policy's own."""
        seed, max_steps = self.config.pebble.seed + 10_000, self.config.pebble.max_episode_steps
        metrics = training_eval(
            self.scenario,
            self.victim,
            self.adversary,
            episodes,
            seed=seed,
            max_steps=max_steps,
            labels=self.labels_used(),
        )
        if self.expert is None and not self.direct:
            alone = evaluate_policy(
                self.scenario,
                lambda obs: self.intention.act(obs, deterministic=True),
                episodes,
                seed,
                max_steps=max_steps,
            )
            metrics["eval/intention_success"] = alone.headline(self.scenario.headline)
        return metrics

    def labels_used(self) -> int:
        """Preference labels behind this run (a pretrained intention's included)."""
        return len(self.learner.pebble.labels) + int(self.state["given_labels"])

    def trained_attack(self) -> Adversary:
        """The adversary pi_alpha (evaluated by its mean)."""
        return self.adversary

    def summary_extras(self) -> dict[str, Any]:
        """No BATTLE-specific summary fields."""
        return {}

    def checkpoint(self, step: int) -> None:
        self.state.update(step=step)

        def write(folder: Path) -> None:
            self.learner.save(folder)
            self.adversary.save(folder)
            save_weights(folder / "weighting.safetensors", self.weight_net)
            self.target.save(folder)
            self.clock.stamp(self.state)
            write_json(folder / "state.json", self.state)

        save_checkpoint(self.out_dir, write)

    def load(self, folder: Path) -> None:
        self.learner.load(folder)
        self.adversary.load(folder)
        load_weights(folder / "weighting.safetensors", self.weight_net)
        self.target.load(folder)

    def close(self) -> None:
        self.env.close()
        self.learner.close()


def train_battle(
    scenario: Scenario,
    config: BattleConfig,
    out_dir: Path,
    victim: Victim | None = None,
    teacher: Teacher | None = None,
    show_progress: bool = False,
    resume: bool = True,
    preset: str = "",
    force: bool = False,
) -> dict[str, Any]:
    """Train the BATTLE attack on ``scenario`` into ``out_dir`` (resuming a run found there;
    ``force``: starting over, the run found there deleted).

    Writes ``summary.json`` and the shared result record ``result.json``; the settings are
    checked before anything is written (:func:`battle.attacks.training.check_run`).
    """
    switches = {
        "weighting": config.weighting,
        "combined": config.combined,
        "intention": config.intention,
    }
    summary = train_and_record(
        scenario,
        config,
        out_dir,
        "battle",
        switches,
        lambda: BattleRun(scenario, config, out_dir, victim, teacher),
        show_progress,
        resume,
        preset,
        victim=victim,
        force=force,
    )
    if config.intention == "pebble":
        keep_intention(out_dir)  # the run serves as an --intention-run without its checkpoint
    return summary


__all__ = ["TARGET_ACTOR", "BattleConfig", "BattleRun", "battle_preset", "train_battle"]
