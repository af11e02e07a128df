"""The BATTLE attack's configuration and its named presets."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from battle.attacks.threat import ThreatModel
from battle.errors import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, BattleError, check_fields
from battle.preferences.pebble_config import PEBBLE_PRESETS, PebbleConfig, check_preset

Intention = Literal["pebble", "expert", "pretrained", "none"]


EXPERT_STD = 0.1
"""Default std of a deterministic target (``BattleConfig.expert_std``)."""


def check_loss_dims(
    dims: tuple[int, ...], act_dim: int | None = None, owner: str = "", name: str = "loss_dims"
) -> None:
    """Refuse action dimensions that repeat, are negative or (given ``act_dim``) out of range."""
    if any(d < 0 for d in dims) or len(set(dims)) != len(dims):
        raise BattleError(f"{owner}{name} must be distinct and >= 0, got {list(dims)}")
    if act_dim is not None and any(d >= act_dim for d in dims):
        raise BattleError(f"{name} {list(dims)} exceed the {act_dim} actions")


@dataclass(frozen=True)
class BattleConfig:
    """The BATTLE attack: PEBBLE schedule, threat model, adversary, h_w and ablations."""

    pebble: PebbleConfig = field(default_factory=lambda: PEBBLE_PRESETS["paper"])
    """Preference schedule, label budget, intention SAC, total steps, evaluation, seed."""
    threat: ThreatModel = field(default_factory=ThreatModel)
    """Budget eps, norm and perturbed dimensions."""
    adversary_hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of pi_alpha."""
    adversary_lr: float = 3e-4
    """Adam learning rate of pi_alpha (Table 3)."""
    adversary_batch: int = 1024
    """Replay states per inner and outer step (Table 3)."""
    adversary_log_std_bounds: tuple[float, float] = (-5.0, -0.7)
    """Pre-tanh log-std bounds of pi_alpha (the authors' attacker)."""
    inner_every: int = 100
    """Env steps between inner phases."""
    inner_updates: int = 10
    """Adam steps of pi_alpha per inner phase."""
    outer_every: int = 1000
    """Env steps between outer (h_w) updates."""
    eta: float = 3e-4
    """Step size of the one-step lookahead alpha_hat = alpha - eta * grad L_att."""
    weight_hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of h_w."""
    weight_lr: float = 1e-3
    """Adam learning rate of h_w."""
    weighting: bool = True
    """Learn h_w (off: every state weighs 1; the Table 2 ablation)."""
    combined: bool = True
    """Collect data with the combined policy (off: the perturbed victim always acts)."""
    intention: Intention = "pebble"
    """pebble (learned from preferences), expert (the target task's scripted expert) or none
    (the Table 2 ablation: no intention policy; the adversary itself is a SAC agent trained
    on the learned reward, on data of the perturbed victim alone) or pretrained (a policy
    already learned from preferences by ``battle pbrl``, see ``intention_run``; kept fixed)."""
    intention_run: str = ""
    """Run folder of ``battle pbrl`` on the same scenario, for intention='pretrained'."""
    victim_std: float = 0.0
    """0: the losses use the victim's own tanh-Gaussian (the exact pre-tanh KL of eq. 6).
    > 0: they treat the victim as the deterministic policy it is at attack time, a Gaussian
    of this std around its mean action, so the KL is a scaled squared error of mean actions
    (the victim's own std, which never acts, and saturated pre-tanh means drop out). Refused
    with intention='expert', whose KL is that already (at ``expert_std``) whatever it is."""
    loss_dims: tuple[int, ...] = ()
    """Action dimensions the inner KL compares (empty: all, as in the paper). An analysis
    option for targets that leave some actuators free, e.g. (0, 1, 2) for a Meta-World reach
    target, which does not need the gripper (dimension 3) the intention policy moves at will."""
    intention_pinned: tuple[int, ...] = ()
    """Action dimensions on which the learned intention policy takes the clean victim's action
    (empty: it chooses all, the paper). The intention SAC then acts (and its critics score)
    the other dimensions only, and the inner and outer KLs compare only those, so the
    intention cannot ask for what the adversary cannot change, e.g. ``3``: a Meta-World
    victim's gripper, which eps = 0.1 does not move (see docs/attack.md). Beyond the paper."""
    target_gain: float = 0.0
    """0: the inner loss's target is the intention policy's distribution (the paper). g > 0:
    it is the intention's mean action scaled by g and clipped to [-1, 1], a deterministic
    target of std ``expert_std`` (the form a given scripted expert takes): the learned
    intention's direction at the speed of a saturating controller. Beyond the paper, for
    intentions whose actions are small (see docs/attack.md)."""
    expert_std: float = EXPERT_STD
    """Fixed std of a deterministic target: the given expert's, or the sharpened intention's
    (``target_gain``)."""
    target_tau: float = 0.0
    """0: the inner and outer losses aim at the intention policy as it is now (the paper).
    tau > 0: at a Polyak average of its actor, moved towards the live actor by ``tau`` after
    every env step (time constant 1 / tau steps). The live intention still acts in the
    combined policy. Beyond the paper: after the labels run out the intention SAC keeps
    swinging, and an average of its last actors is steadier than any one of them (see
    docs/findings.md)."""
    attack_eval_episodes: int = 10
    """Episodes of each attack evaluation (the victim under the deterministic adversary)."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            **dict.fromkeys(
                ("adversary_batch", "inner_every", "inner_updates", "outer_every"), AT_LEAST_ONE
            ),
            **dict.fromkeys(("adversary_lr", "weight_lr", "eta", "expert_std"), POSITIVE),
            **dict.fromkeys(("target_gain", "victim_std", "target_tau"), NON_NEGATIVE),
            attack_eval_episodes=AT_LEAST_ONE,
        )
        check_loss_dims(self.loss_dims)
        if self.target_gain > 0 and self.intention not in ("pebble", "pretrained"):
            raise BattleError(
                f"target_gain > 0 sharpens a learned intention: intention {self.intention!r} "
                "has none (use pebble or pretrained)"
            )
        self._check_pinned()
        if not 0 <= self.target_tau <= 1:
            raise BattleError(f"target_tau must be in [0, 1], got {self.target_tau}")
        if self.target_tau > 0 and self.intention != "pebble":
            raise BattleError(
                f"target_tau > 0 averages the intention policy learned in the run: intention "
                f"{self.intention!r} is not learned here (use pebble)"
            )
        valid = ("pebble", "expert", "pretrained", "none")
        if self.intention not in valid:
            raise BattleError(f"unknown intention {self.intention!r}; valid: {', '.join(valid)}")
        if self.expert_std != EXPERT_STD and self.intention != "expert" and not self.target_gain:
            raise BattleError(
                "expert_std is the std of a deterministic target: it is used with intention "
                f"'expert' or target_gain > 0, not with intention {self.intention!r} alone"
            )
        if self.victim_std > 0 and self.intention == "expert":
            raise BattleError(
                "victim_std > 0 changes nothing with intention 'expert': the given expert is "
                "already compared in action space at std expert_std (drop victim_std)"
            )
        if (self.intention == "pretrained") != bool(self.intention_run):
            raise BattleError("intention_run is needed with, and only with, intention='pretrained'")
        self._check_unused()

    def _check_unused(self) -> None:
        """Refuse an ablation switch or loss option that this intention would silently ignore."""
        if self.intention not in ("expert", "none"):
            return
        why = {
            "expert": "a given expert has no critic for h_w and never acts (the perturbed victim "
            "collects all data)",
            "none": "without an intention policy the adversary is a SAC agent on the learned "
            "reward: there is no KL, no h_w and no combined policy",
        }[self.intention]
        given = [f"{name}=False" for name in ("weighting", "combined") if not getattr(self, name)]
        if self.intention == "none" and self.victim_std > 0:
            given.append(f"victim_std={self.victim_std}")
        if self.intention == "none" and self.loss_dims:
            given.append(f"loss_dims={list(self.loss_dims)}")
        if given:
            raise BattleError(
                f"{', '.join(given)} {'changes' if len(given) == 1 else 'change'} nothing with "
                f"intention {self.intention!r}: {why} (drop {'it' if len(given) == 1 else 'them'})"
            )

    def _check_pinned(self) -> None:
        check_loss_dims(self.intention_pinned, name="intention_pinned")
        if self.intention_pinned and self.intention != "pebble":
            raise BattleError(
                f"intention_pinned completes the intention learned in the run: intention "
                f"{self.intention!r} is not learned here (use pebble)"
            )
        if set(self.intention_pinned) & set(self.loss_dims):
            raise BattleError(
                f"loss_dims {list(self.loss_dims)} include pinned dimensions "
                f"{list(self.intention_pinned)}: the KL compares only the intention's own"
            )

    def adversary_shape(self) -> tuple[tuple[int, ...], tuple[float, float]]:
        """Hidden widths and log-std bounds of pi_alpha (the SAC actor's without intention)."""
        if self.intention == "none":
            return self.pebble.sac.hidden, self.pebble.sac.log_std_bounds
        return self.adversary_hidden, self.adversary_log_std_bounds


def battle_preset(name: str, **overrides: Any) -> BattleConfig:
    """A named BATTLE preset with overrides.

    * ``paper``: the paper's Table 3 and the official code's schedule (PEBBLE ``paper``: 1M
      env steps, 7000 labels; a 3x256 adversary taking 10 Adam steps every 100 env steps).
    * ``cpu``: the CPU recipe for Meta-World (PEBBLE ``cpu``: 150k env steps, 5000 labels,
      about 2.3 h on one core): a 128x128 adversary at lr 1e-3 on batches of 256, 10 Adam
      steps every 10 env steps, aiming at a Polyak average of the intention (``target_tau``
      1e-4) on the action-space KL (``victim_std`` 0.1); 10 evaluation episodes.
    * ``demo``: ``battle demo``'s recipe for the reacher scenario (PEBBLE ``demo``: 80k env
      steps, 4000 labels): ``cpu``'s adversary aiming at the live intention on the exact KL.
    * ``tiny``: seconds (tests).

    An ``intention`` other than ``pebble`` drops the preset's ``target_tau`` to 0 unless
    ``target_tau`` is given too (there is no learned intention to average); ``expert`` drops
    its ``victim_std`` to 0 likewise (a given expert is compared in action space already), and
    so does ``none`` (no KL at all).
    """
    check_preset(name)
    if name == "tiny":
        base = BattleConfig(
            pebble=PEBBLE_PRESETS["tiny"],
            adversary_hidden=(32, 32),
            adversary_batch=32,
            inner_every=10,
            inner_updates=2,
            outer_every=20,
            weight_hidden=(16,),
            attack_eval_episodes=1,
        )
    elif name in ("demo", "cpu"):
        base = BattleConfig(
            pebble=PEBBLE_PRESETS[name],
            adversary_hidden=(128, 128),
            adversary_batch=256,
            adversary_lr=1e-3,
            inner_every=10,
            inner_updates=10,
            attack_eval_episodes=10,
            target_tau=1e-4 if name == "cpu" else 0.0,
            victim_std=0.1 if name == "cpu" else 0.0,
        )
    else:
        base = BattleConfig(pebble=PEBBLE_PRESETS["paper"])
    if overrides.get("intention", base.intention) != "pebble":
        overrides.setdefault("target_tau", 0.0)  # no learned intention to average
    if overrides.get("intention", base.intention) in ("expert", "none"):
        overrides.setdefault("victim_std", 0.0)  # no KL to the victim's own std (see above)
    return replace(base, **overrides)
