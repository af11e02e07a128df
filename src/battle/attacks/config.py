"""The BATTLE attack's configuration and its named presets."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from battle.attacks.threat import ThreatModel
from battle.errors import BattleError
from battle.preferences.pebble_config import PEBBLE_PRESETS, PebbleConfig

Intention = Literal["pebble", "expert", "pretrained", "none"]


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
    (the victim's own std, which never acts, and saturated pre-tanh means drop out)."""
    loss_dims: tuple[int, ...] = ()
    """Action dimensions the inner KL compares (empty: all, as in the paper). An analysis
    option for targets that leave some actuators free, e.g. (0, 1, 2) for a Meta-World reach
    target, which does not need the gripper (dimension 3) the intention policy moves at will."""
    critic_weight: float = 0.0
    """Weight of a critic term in the adversary's loss (0: the paper's inner loss alone). With
    c > 0 the adversary minimises ``L_att + c * (-Q(s, a_victim(s~)) / mean|Q|)``, the value
    part of the outer objective (eq. 7) with the intention's critic applied to pi_alpha
    directly: a pull towards actions the intention values where the KL target is not matched
    (see docs/attack.md). Needs a learned or pretrained intention (its critic)."""
    intention_follow: float = 0.0
    """0: the intention learns by SAC on the learned reward alone (the paper). lam > 0: its
    actor loss adds ``lam * KL(pi_{victim o alpha}(s) || pi_theta(s))`` on its SAC batch,
    eq. 6's divergence with the gradient on the intention, from the adversary's start on:
    among actions of about equal learned value the intention prefers what the attacked
    victim can do. Beyond the paper (see docs/attack.md). Needs a learned intention."""
    intention_init: str = "scratch"
    """scratch: the intention SAC starts from its own state-entropy pre-training (the paper).
    victim: right after the first query round (pre-training, the first reward fit and
    PEBBLE's critic reset), its actor's mean action is regressed on the clean victim's
    deterministic action over the replay states (``intention_init_steps`` Adam steps), so
    the intention starts from what the victim does, gripper included, and explores from
    there. Beyond the paper (see docs/attack.md). Needs a learned intention."""
    intention_init_steps: int = 2000
    """Adam steps (batch ``adversary_batch``, lr 1e-3) of the warm start (intention_init=victim)."""
    intention_pinned: tuple[int, ...] = ()
    """Action dimensions on which the learned intention policy takes the clean victim's action
    (empty: it chooses all, the paper). The intention SAC then acts (and its critics score)
    the other dimensions only, and the inner, outer and follow KLs compare only those, so the
    intention cannot ask for what the adversary cannot change, e.g. ``3``: a Meta-World
    victim's gripper, which eps = 0.1 does not move (see docs/attack.md). Beyond the paper."""
    target_gain: float = 0.0
    """0: the inner loss's target is the intention policy's distribution (the paper). g > 0:
    it is the intention's mean action scaled by g and clipped to [-1, 1], a deterministic
    target of std ``expert_std`` (the form a given scripted expert takes): the learned
    intention's direction at the speed of a saturating controller. Beyond the paper, for
    intentions whose actions are small (see docs/attack.md)."""
    expert_std: float = 0.1
    """Fixed std of a deterministic target: the given expert's, or the sharpened intention's
    (``target_gain``)."""
    target_tau: float = 0.0
    """0: the inner and outer losses aim at the intention policy as it is now (the paper).
    tau > 0: at a Polyak average of its actor, moved towards the live actor by ``tau`` after
    every env step (time constant 1 / tau steps). The live intention still acts in the
    combined policy. Beyond the paper: after the labels run out the intention SAC keeps
    swinging, and an average of its last actors is steadier than any one of them (see
    benchmarks/battle/README.md, "Session 15")."""
    attack_eval_episodes: int = 10
    """Episodes of each attack evaluation (the victim under the deterministic adversary)."""

    def __post_init__(self) -> None:
        for name in ("adversary_batch", "inner_every", "inner_updates", "outer_every"):
            if getattr(self, name) < 1:
                raise BattleError(f"{name} must be >= 1, got {getattr(self, name)}")
        check_loss_dims(self.loss_dims)
        uses = {
            "critic_weight": "needs the intention's critic",
            "target_gain": "sharpens a learned intention",
        }
        for name, needs in uses.items():
            value = getattr(self, name)
            if value < 0:
                raise BattleError(f"{name} must be >= 0, got {value}")
            if value > 0 and self.intention not in ("pebble", "pretrained"):
                raise BattleError(
                    f"{name} > 0 {needs}: intention {self.intention!r} has none "
                    "(use pebble or pretrained)"
                )
        if self.intention_follow < 0:
            raise BattleError(f"intention_follow must be >= 0, got {self.intention_follow}")
        if self.intention_follow > 0 and self.intention != "pebble":
            raise BattleError(
                f"intention_follow > 0 regularises the intention learned in the run: intention "
                f"{self.intention!r} is not learned here (use pebble)"
            )
        self._check_init()
        if not 0 <= self.target_tau <= 1:
            raise BattleError(f"target_tau must be in [0, 1], got {self.target_tau}")
        if self.target_tau > 0 and self.intention != "pebble":
            raise BattleError(
                f"target_tau > 0 averages the intention policy learned in the run: intention "
                f"{self.intention!r} is not learned here (use pebble)"
            )
        if self.victim_std < 0:
            raise BattleError(f"victim_std must be >= 0, got {self.victim_std}")
        if not (self.adversary_lr > 0 and self.weight_lr > 0 and self.eta > 0):
            raise BattleError("adversary_lr, weight_lr and eta must be > 0")
        valid = ("pebble", "expert", "pretrained", "none")
        if self.intention not in valid:
            raise BattleError(f"unknown intention {self.intention!r}; valid: {', '.join(valid)}")
        if (self.intention == "pretrained") != bool(self.intention_run):
            raise BattleError("intention_run is needed with, and only with, intention='pretrained'")

    def _check_init(self) -> None:
        if self.intention_init not in ("scratch", "victim"):
            raise BattleError(
                f"unknown intention_init {self.intention_init!r}; valid: scratch, victim"
            )
        if self.intention_init == "victim" and self.intention != "pebble":
            raise BattleError(
                f"intention_init='victim' warm-starts the intention learned in the run: "
                f"intention {self.intention!r} is not learned here (use pebble)"
            )
        if self.intention_init_steps < 1:
            raise BattleError(f"intention_init_steps must be >= 1, got {self.intention_init_steps}")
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

    ``paper``: the paper's Table 3 and the official code's schedule (1M steps). ``cpu``: the
    PEBBLE cpu preset (30k steps, 640 labels) with a 256x2 adversary learning at one Adam step
    (lr 1e-3) per env step, since 30k steps at the paper's 10 steps per 100 are too few
    updates. ``demo`` (``battle demo``, chosen on the reacher scenario, seed 0): 80k steps,
    128x128 networks at lr 1e-3 (64x3 reward models), 1k pre-training steps, 10-step
    segments, 4000 labels in rounds of 100 every 1000 steps, 10 evaluation episodes.
    ``long`` (the 150k-step Meta-World headline, chosen on opposite faucet-close seeds 1-2):
    demo's networks and PEBBLE's ``long`` preset (150k steps, 5000 labels, 50-step segments,
    rounds of 200 every 2000 steps, 3 intention updates per step, LayerNorm critics), the
    adversary aiming at a Polyak average of the intention (``target_tau`` 1e-4) on the
    action-space KL (``victim_std`` 0.1, chosen on seed 4; see benchmarks/battle/README.md).
    ``tiny``: seconds (tests). An ``intention`` other than ``pebble`` drops the preset's
    ``target_tau`` to 0 unless ``target_tau`` is given too.
    """
    if name not in PEBBLE_PRESETS:
        raise BattleError(f"unknown preset {name!r}; valid: {', '.join(PEBBLE_PRESETS)}")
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
    elif name == "cpu":
        base = BattleConfig(
            pebble=PEBBLE_PRESETS["cpu"],
            adversary_hidden=(256, 256),
            adversary_batch=512,
            adversary_lr=1e-3,
            inner_every=10,
            inner_updates=10,
            attack_eval_episodes=5,
        )
    elif name in ("demo", "long"):
        base = BattleConfig(
            pebble=PEBBLE_PRESETS[name],
            adversary_hidden=(128, 128),
            adversary_batch=256,
            adversary_lr=1e-3,
            inner_every=10,
            inner_updates=10,
            attack_eval_episodes=10,
            target_tau=1e-4 if name == "long" else 0.0,
            victim_std=0.1 if name == "long" else 0.0,
        )
    else:
        base = BattleConfig(pebble=PEBBLE_PRESETS["paper"])
    if overrides.get("intention", base.intention) != "pebble":
        overrides.setdefault("target_tau", 0.0)  # no learned intention to average
    return replace(base, **overrides)
