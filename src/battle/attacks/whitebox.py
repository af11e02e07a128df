"""The white-box steering reference: how far a victim can be pushed within eps, per scenario.

No learning: at every step, projected gradient ascent (``pgd_steps`` steps of ``step_size``
in Delta units, from Delta = 0; sign steps for L-inf, normalised gradient steps for L2 and
L1) on the perturbation Delta of the threat model (its eps, norm and dims), through the
victim's differentiable deterministic action, towards the scenario's target:

* ``manipulation``: the arm action points at the goal G, maximising
  ``<victim(s~)[:3], (G - hand) / |G - hand|>`` (the hand is observation dims 0-2);
* ``opposite`` and ``task``: the victim's action approaches the scripted expert's action at
  the true state (Meta-World's policy of the target task), minimising ``|victim(s~) - a*|^2``;
* ``reacher``: the same, towards the scripted Jacobian-transpose controller;
* any scenario, given an intention (a finished ``battle pbrl`` run of it, e.g. the
  locomotion behaviours, which have no script): the same, towards that policy's
  deterministic action at the true state.

It reads the victim's weights and the true state, which the learned attacks do not, so it
is a reference for what any attacker within eps could make the victim do, not an attack of
the paper. ``battle steer`` runs it over the test protocol (30 episodes, env seed 1000) and
can record the result in the victim's model card (``card["steering"][scenario]``), which
``battle report`` reads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from battle.attacks.config import check_loss_dims
from battle.attacks.threat import ThreatModel, project
from battle.envs.scenarios import Scenario, space_dims
from battle.errors import BattleError
from battle.evaluation.evaluate import run_episodes
from battle.victims import Victim, check_fits
from battle.victims.memory import with_memory

Objective = Callable[[torch.Tensor], torch.Tensor]
"""The victim's action -> the scalar the perturbation maximises."""

ObjectiveFactory = Callable[[gym.Env, np.ndarray], Objective]
"""``(env, true observation) -> objective`` of the current step."""

Intention = Callable[[gym.Env, np.ndarray], np.ndarray]
"""``(env, true observation) -> target action`` (a scripted expert, a learned intention)."""

STEER_SCENARIOS = ("manipulation", "opposite", "task", "reacher")
"""Scenario families with a white-box target."""


def target_objective(
    scenario: Scenario, loss_dims: tuple[int, ...] = (), intention: Intention | None = None
) -> ObjectiveFactory:
    """The per-step objective of ``scenario``'s target (see the module docstring);
    ``loss_dims``: the action dimensions the expert's action is compared on (empty: all; the
    attack's ``loss_dims``, e.g. a Meta-World arm without its gripper, 0-2); ``intention``:
    ``(env, obs) -> action`` to approach instead of the scenario's scripted target."""
    if intention is not None:
        return _towards(intention, loss_dims)
    if scenario.name == "manipulation":
        if loss_dims:
            raise BattleError(
                "loss_dims compares actions with a scripted expert's; manipulation's objective "
                "is the arm's direction towards G (drop --loss-dims)"
            )
        goal = np.asarray(scenario.options["goal"], dtype=np.float64)

        def towards_goal(env: gym.Env, obs: np.ndarray) -> Objective:
            direction = goal - np.asarray(obs[:3], dtype=np.float64)
            direction = direction / max(float(np.linalg.norm(direction)), 1e-6)
            d = torch.as_tensor(direction, dtype=torch.float32)
            return lambda action: (action[..., :3] * d.to(action.device)).sum()

        return towards_goal
    if scenario.name not in STEER_SCENARIOS:
        raise BattleError(
            f"scenario {scenario.name!r} has no scripted white-box target (battle steer takes: "
            f"{', '.join(STEER_SCENARIOS)}); give an intention to approach (--intention-run)"
        )
    from battle.attacks.intentions import scripted_intention

    return _towards(scripted_intention(scenario), loss_dims)


def _towards(expert: Intention, loss_dims: tuple[int, ...]) -> ObjectiveFactory:
    index = list(loss_dims) if loss_dims else slice(None)

    def towards_expert(env: gym.Env, obs: np.ndarray) -> Objective:
        target = torch.as_tensor(np.asarray(expert(env, obs)), dtype=torch.float32)
        return lambda action: -((action - target.to(action.device))[..., index] ** 2).sum()

    return towards_expert


def pgd_delta(
    victim: Victim,
    threat: ThreatModel,
    obs: torch.Tensor,
    objective: Objective,
    steps: int,
    step_size: float = 0.1,
) -> torch.Tensor:
    """Delta (in the unit ball of ``threat.norm``, zero outside its dims) maximising
    ``objective(victim(threat.apply(obs, Delta)))`` by projected gradient ascent; the best
    iterate (Delta = 0 included), so it never scores below the clean observation."""
    mask = threat.mask(obs.shape[-1], obs.device).to(obs.dtype)
    delta = torch.zeros_like(obs)
    best, best_score = delta, -float("inf")
    with torch.enable_grad():
        for k in range(steps + 1):
            delta.requires_grad_(True)
            score = objective(victim(threat.apply(obs, delta)))
            if score.item() > best_score:
                best, best_score = delta.detach(), score.item()
            if k == steps:
                break
            (grad,) = torch.autograd.grad(score, delta)
            grad = grad * mask
            if threat.norm == "linf":
                move = grad.sign()
            else:
                move = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-12)
            delta = project(delta.detach() + step_size * move, threat.norm) * mask
    return best


def steered_policy(
    victim: Victim,
    threat: ThreatModel,
    env: gym.Env,
    make_objective: ObjectiveFactory,
    steps: int,
    step_size: float = 0.1,
) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> action`` of the victim acting on the white-box perturbed observation (the
    objective reads ``env``, the env the policy acts in)."""

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=victim.device)
        delta = pgd_delta(victim, threat, x, make_objective(env, obs), steps, step_size)
        with torch.no_grad():
            return victim(threat.apply(x, delta)).cpu().numpy().astype(np.float64)

    return act


@dataclass(frozen=True)
class SteerSetup:
    """How the reference is measured."""

    threat: ThreatModel
    """The threat model (eps, norm, dims) the perturbation stays in."""
    episodes: int = 30
    """Episodes (the test protocol: 30)."""
    seed: int = 1000
    """Seed of the evaluation env (the test protocol: 1000)."""
    pgd_steps: int = 20
    """Gradient steps per env step."""
    step_size: float = 0.1
    """Size of each gradient step, in Delta units (the ball has radius 1)."""
    max_steps: int = 0
    """Cut episodes after this many steps (0: full episodes, as the test protocol)."""
    clean: bool = True
    """Also run the clean victim on the same episodes."""
    loss_dims: tuple[int, ...] = ()
    """Action dimensions compared with the expert's action (empty: all; not manipulation's,
    whose objective reads the arm alone)."""
    progress: bool = False
    """Show progress bars on stderr."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise BattleError(f"--episodes must be >= 1, got {self.episodes}")
        if self.pgd_steps < 1:
            raise BattleError(f"--pgd-steps must be >= 1, got {self.pgd_steps}")
        if not self.step_size > 0:
            raise BattleError(f"--step-size must be > 0, got {self.step_size}")
        if self.max_steps < 0:
            raise BattleError(f"--max-steps must be >= 0, got {self.max_steps}")


def closest_approach(observations: list[np.ndarray], goal: np.ndarray) -> list[float]:
    """Per episode, the smallest distance of the hand (observation dims 0-2) to ``goal``."""
    return [round(float(np.linalg.norm(s[:, :3] - goal, axis=1).min()), 4) for s in observations]


def _measure(
    scenario: Scenario,
    victim: Victim,
    policy_of: Callable[[gym.Env], Any],
    setup: SteerSetup,
    desc: str,
) -> dict[str, Any]:
    env = with_memory(scenario.make_env(setup.seed), victim)  # a DT is reset and told each step
    visited: list[np.ndarray] = []
    res = run_episodes(
        env,
        policy_of(env),
        setup.episodes,
        setup.seed,
        max_steps=setup.max_steps or None,
        show_progress=setup.progress,
        desc=desc,
        observations=visited,
    )
    env.close()
    out: dict[str, Any] = {
        "success": res.success_any if scenario.headline == "any" else res.success_last,
        "success_any": res.success_any,
        "success_last": res.success_last,
        "mean_target_return": res.mean_target_return,  # the teacher's: how far it moved
    }
    if scenario.name == "manipulation":
        per_episode = closest_approach(visited, np.asarray(scenario.options["goal"]))
        out["closest_per_episode"] = per_episode
        out["closest_mean"] = round(float(np.mean(per_episode)), 4)
    return out


def steer(
    scenario: Scenario, victim: Victim, setup: SteerSetup, intention: Intention | None = None
) -> dict[str, Any]:
    """The white-box reference of ``victim`` on ``scenario``: the attacked victim's headline
    success (and, for manipulation, closest approach to G) and the clean victim's beside;
    ``intention``: the target action to approach instead of the scenario's script."""
    probe = scenario.make_env(setup.seed)
    check_fits(victim, *space_dims(probe))
    probe.close()
    check_loss_dims(setup.loss_dims, victim.act_dim)
    make_objective = target_objective(scenario, setup.loss_dims, intention)

    def attacked(env: gym.Env) -> Any:
        return steered_policy(
            victim, setup.threat, env, make_objective, setup.pgd_steps, setup.step_size
        )

    out: dict[str, Any] = {"attacked": _measure(scenario, victim, attacked, setup, "steer")}
    if setup.clean:
        out["clean"] = _measure(scenario, victim, lambda env: victim.act, setup, "clean")
    return out


__all__ = [
    "STEER_SCENARIOS",
    "Intention",
    "SteerSetup",
    "closest_approach",
    "pgd_delta",
    "steer",
    "steered_policy",
    "target_objective",
]
