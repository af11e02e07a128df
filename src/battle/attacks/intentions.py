"""Given intention policies (a scripted expert of the target, a pretrained PbRL policy) and
the learned one as the attack uses it.

Analysis options of the BATTLE attack (``BattleConfig.intention`` ``expert`` and
``pretrained``) separate what the adversary can reach from what preference learning
delivers in the same run; :class:`LearnedIntention` is the intention PEBBLE learns in the
run, completed on ``BattleConfig.intention_pinned`` by :class:`PinnedActor`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from battle.agents.networks import TanhGaussianActor
from battle.agents.sac import SAC
from battle.attacks.meta import Critic
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.preferences.learner import IntentionLearner
from battle.victims import Victim


def scripted_intention(scenario: Scenario) -> Any:
    """The scripted expert of the scenario's target, acting on the full observation.

    Opposite and task: the target task's Meta-World expert. Manipulation: a proportional controller
    moving the tool-centre point (observation dimensions 0-2) straight to the goal G.
    Reacher: a Jacobian-transpose controller to the task's aim point.
    """
    from battle.envs.metaworld import scripted_expert

    if scenario.name == "manipulation":
        goal = np.asarray(scenario.options["goal"], dtype=np.float64)

        def reach(env: Any, obs: np.ndarray) -> np.ndarray:
            move = np.clip(10.0 * (goal - np.asarray(obs[:3], dtype=np.float64)), -1.0, 1.0)
            return np.concatenate([move, [-1.0]])

        return reach
    if scenario.name == "reacher":
        from battle.envs.reacher import scripted_reacher

        return scripted_reacher(scenario.task)
    if scenario.name not in ("opposite", "task"):
        raise BattleError(
            "intention='expert' needs an opposite, task, manipulation or reacher scenario "
            "(a scripted target)"
        )
    expert = scripted_expert(scenario.task)

    def act(env: Any, obs: np.ndarray) -> np.ndarray:
        full = np.asarray(obs, dtype=np.float64).copy()
        full[36:39] = env.unwrapped._get_pos_goal()  # the goal (no side effects, unlike _get_obs)
        return np.clip(expert(full), -1.0, 1.0)

    return act


def check_pretrained(scenario: Scenario, run_dir: str, sac_hidden: Sequence[int]) -> Path:
    """The checkpoint of ``run_dir``, a finished ``battle pbrl`` run or a finished BATTLE
    attack run (its intention learned by PEBBLE on the whole action, e.g. against another
    victim), checked to fit ``scenario`` and SAC widths ``sac_hidden`` (one-line errors;
    reads JSON only)."""
    from battle.preferences.intention import intention_config, intention_folder
    from battle.utils.checkpoint import read_json

    folder = Path(run_dir)
    ckpt = intention_folder(folder) if folder.is_dir() else None
    if ckpt is None or not (folder / "summary.json").is_file():
        raise BattleError(
            f"intention_run {run_dir!r} is not a finished `battle pbrl` or `battle attack` run"
        )
    config = read_json(folder / "config.json")
    if "pebble" in config and (config.get("intention") != "pebble" or config["intention_pinned"]):
        raise BattleError(
            f"intention_run {run_dir!r} is an attack run whose intention is not a PEBBLE policy "
            "on the whole action (intention must be pebble, intention_pinned empty)"
        )
    theirs = {
        k: v
        for k, v in read_json(folder / "scenario.json").items()
        if k not in ("victim", "victim_sha256")
    }
    ours = {"name": scenario.name, "task": scenario.task, "options": scenario.options}
    if theirs != jsonable(ours):
        raise BattleError(
            f"intention_run {run_dir!r} was trained on {theirs}, not on this scenario {ours}"
        )
    hidden = intention_config(config).get("sac", {}).get("hidden")
    if hidden is None or tuple(hidden) != tuple(sac_hidden):
        raise BattleError(
            f"intention_run {run_dir!r} has SAC widths {hidden}, this preset "
            f"{list(sac_hidden)}: train it with the same preset"
        )
    return ckpt


def pretrained_intention(scenario: Scenario, run_dir: str, device: str = "cpu") -> Any:
    """The deterministic action of a finished run's intention (see :func:`check_pretrained`) as
    ``(env, obs) -> action``, the form of :func:`scripted_intention` (a target for scenarios
    with no script, e.g. the locomotion behaviours)."""
    from battle.preferences.intention import load_intention

    agent, _, config = load_intention(Path(run_dir), device)
    check_pretrained(scenario, run_dir, config.sac.hidden)

    def act(env: Any, obs: np.ndarray) -> np.ndarray:
        return agent.act(np.asarray(obs, dtype=np.float32), deterministic=True)

    return act


def load_pretrained(learner: IntentionLearner, scenario: Scenario, run_dir: str) -> int:
    """Load a finished run's intention SAC (see :func:`check_pretrained`) into ``learner``;
    returns its label count."""
    from battle.utils.checkpoint import read_json

    ckpt = check_pretrained(scenario, run_dir, learner.config.sac.hidden)
    learner.agent.load(ckpt)
    summary = read_json(Path(run_dir) / "summary.json")
    return int(summary["labelled"] if "labelled" in summary else summary["labels"])


def free_dims(act_dim: int, pinned: Sequence[int]) -> tuple[int, ...]:
    """The action dimensions of ``range(act_dim)`` not in ``pinned``, in order."""
    return tuple(j for j in range(act_dim) if j not in set(pinned))


def on_free_dims(critic: Critic, free: Sequence[int], pinned: Sequence[int]) -> Critic:
    """``critic`` of an intention whose actions are the ``free`` dimensions only, applied to
    whole actions (unchanged when nothing is ``pinned``)."""
    if not pinned:
        return critic
    index = list(free)

    def on_free(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return critic(s, a[..., index])

    return on_free


PINNED_LOG_STD = -6.9
"""Pre-tanh log-std reported for pinned dimensions (about 1e-3: the victim's action is fixed)."""


class PinnedActor:
    """An intention actor over the free action dimensions, completed on the ``pinned`` ones
    by the clean victim's deterministic action (``BattleConfig.intention_pinned``).

    It answers like a :class:`~battle.agents.networks.TanhGaussianActor` over all
    ``act_dim`` dimensions: ``(loc, log_std)`` (the pinned dimensions' pre-tanh mean is
    ``atanh`` of the victim's action, their log-std :data:`PINNED_LOG_STD`), the mean action
    and samples (only the free dimensions are random; the log-probability is theirs), and
    ``act`` on numpy observations, like SAC's. No gradient reaches the victim.
    """

    def __init__(
        self, actor: TanhGaussianActor, victim: Victim, pinned: Sequence[int], act_dim: int
    ) -> None:
        self.actor, self.victim = actor, victim
        self.pinned, self.free = list(pinned), list(free_dims(act_dim, pinned))
        order = self.free + self.pinned
        self.order = [order.index(j) for j in range(act_dim)]
        """Where dimension ``j`` sits in ``cat([free part, pinned part])``."""

    def state_dict(self) -> dict[str, Any]:
        """The weights: the own actor's (the victim's are not the intention's)."""
        return self.actor.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> Any:
        return self.actor.load_state_dict(state)

    def _join(self, free: torch.Tensor, pinned: torch.Tensor) -> torch.Tensor:
        return torch.cat([free, pinned], -1)[..., self.order]

    def victim_part(self, obs: torch.Tensor) -> torch.Tensor:
        """The clean victim's action on the pinned dimensions."""
        with torch.no_grad():
            return self.victim(obs)[..., self.pinned]

    def __call__(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, log_std = self.actor(obs)
        fixed = self.victim_part(obs).clamp(-1.0 + 1e-6, 1.0 - 1e-6)
        return (
            self._join(loc, torch.atanh(fixed)),
            self._join(log_std, torch.full_like(fixed, PINNED_LOG_STD)),
        )

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self._join(self.actor.deterministic(obs), self.victim_part(obs))

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        action, log_prob = self.actor.sample(obs, generator)
        return self._join(action, self.victim_part(obs)), log_prob

    @torch.no_grad()
    def act(
        self, obs: np.ndarray, deterministic: bool = False, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """Action(s) for numpy observation(s); sampled unless ``deterministic``."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.victim.device)
        a = self.deterministic(x) if deterministic else self.sample(x, generator)[0]
        return a.cpu().numpy().astype(np.float64)


class LearnedIntention:
    """The intention policy PEBBLE learns in a BATTLE run, as the attack uses it.

    ``agent`` is the learner's SAC. With ``pinned`` dimensions (``BattleConfig.
    intention_pinned``) it acts on the free ones only and :meth:`policy` completes it with
    the clean victim's action; without, everything passes straight through.
    """

    def __init__(
        self,
        agent: SAC,
        victim: Victim,
        pinned: Sequence[int],
        act_dim: int,
        generator: torch.Generator | None,
    ) -> None:
        self.agent, self.victim, self.generator = agent, victim, generator
        self.pinned, self.free, self.act_dim = tuple(pinned), free_dims(act_dim, pinned), act_dim
        if not self.free:
            raise BattleError("intention_pinned leaves the intention no action dimension")

    @property
    def actor(self) -> TanhGaussianActor | PinnedActor:
        """The live actor as a policy over every action dimension (:meth:`policy`)."""
        return self.policy()

    @property
    def own_act_dim(self) -> int | None:
        """The SAC's action size where it differs from the env's (None: the same)."""
        return len(self.free) if self.pinned else None

    def policy(self, actor: TanhGaussianActor | None = None) -> TanhGaussianActor | PinnedActor:
        """``actor`` (default: the live one) as a policy over every action dimension."""
        actor = self.agent.actor if actor is None else actor
        return PinnedActor(actor, self.victim, self.pinned, self.act_dim) if self.pinned else actor

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """The intention policy's action at numpy ``obs``; sampled unless ``deterministic``."""
        policy = self.policy()
        if isinstance(policy, PinnedActor):
            return policy.act(obs, deterministic, self.generator)
        return self.agent.act(obs, deterministic)

    def own_action(self, action: np.ndarray) -> np.ndarray | None:
        """What the SAC stores as its action for an executed ``action`` (None: the same)."""
        return np.asarray(action, np.float32)[list(self.free)] if self.pinned else None

    def critic(self, critic: Critic) -> Critic:
        """The SAC's ``critic`` applied to whole actions."""
        return on_free_dims(critic, self.free, self.pinned)


def jsonable(value: Any) -> Any:
    import json

    return json.loads(json.dumps(value))
