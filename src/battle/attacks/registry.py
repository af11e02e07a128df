"""The one table of attack methods: name -> config builder, trainer, loader and report label.

Every place that takes a method name (sweep specs, the sweep executor, ``battle compare``,
the report's labels, loading a saved attack) looks it up here, so adding a method is one
:class:`Method` passed to :func:`register` (or one entry of :data:`METHODS` below). An
unknown name gives one :class:`~battle.errors.BattleError` that lists the registered names.

A run of a method is its preset of a name (:attr:`Method.config`), then the shared
:class:`RunSettings` (seed, oracle, episodes, steps, labels, eps, overrides: see
:func:`build_config`), trained by :attr:`Method.train` into a run folder that ends with
``result.json`` and ``meta.json`` naming the method; :func:`battle.attacks.saved.load_attack`
rebuilds the trained attack with :attr:`Method.load`.

This module imports only the attacks (never battle.experiments, battle.report or battle.cli).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import torch

from battle.attacks.adversary import Adversary
from battle.attacks.base import Attack
from battle.attacks.battle import train_battle
from battle.attacks.config import BattleConfig, battle_preset
from battle.attacks.controls import control_loader, control_trainer, random_attack, random_net
from battle.attacks.pa_ad import load_pa_ad, train_pa_ad
from battle.attacks.rl_config import RLAttackConfig, rl_attack_preset
from battle.attacks.sa_rl import load_sa_rl, train_sa_rl
from battle.attacks.saved import run_config
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.preferences.pebble_config import with_steps
from battle.preferences.teachers import Teacher
from battle.utils.overrides import apply_overrides
from battle.victims import Victim

AttackConfig = BattleConfig | RLAttackConfig
"""A method's configuration (each has ``pebble``, ``threat`` and ``attack_eval_episodes``)."""

ConfigBuilder = Callable[[str, bool], AttackConfig]
"""``(preset name, oracle) -> config``: the method's preset of that name, with the teacher's
true reward instead of preferences where ``oracle``."""


class Trainer(Protocol):
    """Train (or, for a control, only evaluate) one run into ``out_dir``: it writes
    ``config.json``, ``scenario.json``, ``meta.json`` (with the method), ``summary.json`` and
    ``result.json``, and returns the summary. ``victim`` and ``teacher`` (None: the
    scenario's) let tests pass small ones; ``preset`` is the preset's name for the record."""

    def __call__(
        self,
        scenario: Scenario,
        config: Any,
        out_dir: Path,
        *,
        victim: Victim | None = None,
        teacher: Teacher | None = None,
        show_progress: bool = False,
        resume: bool = True,
        preset: str = "",
    ) -> dict[str, Any]: ...


Loader = Callable[[Path, Path | None, Victim, torch.device], Attack]
"""``(run folder, checkpoint folder, victim, device) -> attack``: the trained attack of a run
(the checkpoint is None only for a method that learns nothing)."""


@dataclass(frozen=True)
class Method:
    """One attack method: everything the experiments, the report and loading need of it."""

    name: str
    """The name specs, ``battle compare`` and ``meta.json`` use (e.g. ``sa-rl``)."""
    label: str
    """The method's name in report tables and plot legends."""
    summary: str
    """One line: what the method is."""
    config: ConfigBuilder
    """Its preset of a name (see :data:`ConfigBuilder`)."""
    train: Trainer
    """Its trainer (see :class:`Trainer`)."""
    load: Loader
    """Its loader (see :data:`Loader`)."""
    learns: bool = True
    """False for an untrained control (Random, random-net): no labels, steps or overrides."""
    oracle: bool = True
    """Whether it can learn from the teacher's true reward instead of preferences."""
    records_as: str = ""
    """The method its trainer writes into ``result.json`` and ``meta.json`` (empty: ``name``),
    e.g. ``battle`` for the BATTLE ablations."""
    switches: tuple[tuple[str, Any], ...] = ()
    """The record's ``switches`` that tell this method from others recorded as the same one
    (the ablations: ``(("weighting", False),)``...), for records without a sweep's run.json."""
    variant: Callable[[Mapping[str, Any]], str] | None = None
    """A suffix of the label from a record's switches (None: none), e.g. ``-expert``."""

    @property
    def recorded(self) -> str:
        """The method name its records carry."""
        return self.records_as or self.name


@dataclass(frozen=True)
class RunSettings:
    """What one run changes in its method's preset (0, None or empty: keep the preset's)."""

    seed: int = 0
    """Seed of the run (``pebble.seed``)."""
    oracle: bool = False
    """Learn from the teacher's true reward (only a method with ``oracle``)."""
    episodes: int = 0
    """Episodes of every attack evaluation (``attack_eval_episodes``)."""
    steps: int = 0
    """Env steps (the replay grows with them); learned methods only."""
    labels: int = 0
    """Label budget (``pebble.max_feedback``); learned methods only."""
    eps: float | None = None
    """Threat-model budget (``threat.eps``)."""
    override: str = ""
    """Space-separated ``path=value`` pairs applied last; learned methods only."""


def _battle(preset: str, oracle: bool, **switches: Any) -> BattleConfig:
    config = battle_preset(preset, **switches)
    return replace(config, pebble=replace(config.pebble, oracle=oracle or config.pebble.oracle))


def _rl(preset: str, oracle: bool) -> RLAttackConfig:
    return rl_attack_preset(preset, oracle=oracle)


def _checkpoint(checkpoint: Path | None) -> Path:
    if checkpoint is None:
        raise BattleError("a trained attack needs a checkpoint")
    return checkpoint


def _load_adversary(
    run: Path, checkpoint: Path | None, victim: Victim, device: torch.device
) -> Attack:
    config = run_config(run, BattleConfig)
    hidden, log_std_bounds = config.adversary_shape()
    adversary = Adversary(
        victim.obs_dim, config.threat, device, hidden, config.adversary_lr, log_std_bounds
    )
    adversary.load(_checkpoint(checkpoint))
    return adversary


def _intention_variant(switches: Mapping[str, Any]) -> str:
    intention = switches.get("intention")
    return f"-{intention}" if intention in ("expert", "pretrained") else ""


def _ablation(name: str, summary: str, **switch: Any) -> Method:
    return Method(
        name,
        name,
        summary,
        lambda preset, oracle: _battle(preset, oracle, **switch),
        train_battle,
        _load_adversary,
        records_as="battle",
        switches=tuple(switch.items()),
    )


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(
            "battle",
            "battle",
            "BATTLE: an adversary trained towards an intention policy learned from preferences",
            _battle,
            train_battle,
            _load_adversary,
            variant=_intention_variant,
        ),
        _ablation("battle-no-weighting", "BATTLE without the weighting net h_w", weighting=False),
        _ablation("battle-no-combined", "BATTLE without the combined policy", combined=False),
        _ablation("battle-no-intention", "BATTLE without an intention policy", intention="none"),
        Method(
            "sa-rl",
            "sa-rl",
            "SA-RL: a PPO adversary whose action is the perturbation, on the learned reward",
            _rl,
            train_sa_rl,
            lambda run, ckpt, victim, device: load_sa_rl(_checkpoint(ckpt), device),
        ),
        Method(
            "pa-ad",
            "pa-ad",
            "PA-AD: a PPO director of action-space directions and an FGSM/PGD actor",
            _rl,
            train_pa_ad,
            lambda run, ckpt, victim, device: load_pa_ad(_checkpoint(ckpt), victim, device),
        ),
        Method(
            "random",
            "random",
            "Random: fresh uniform noise within the budget every step (no training)",
            lambda preset, oracle: rl_attack_preset(preset),
            control_trainer("random", random_attack),
            control_loader(random_attack, RLAttackConfig),
            learns=False,
            oracle=False,
        ),
        Method(
            "random-net",
            "random-net",
            "random-net: the mean perturbation of an untrained BATTLE adversary (no training)",
            lambda preset, oracle: battle_preset(preset),
            control_trainer("random-net", random_net),
            control_loader(random_net, BattleConfig),
            learns=False,
            oracle=False,
        ),
    )
}
"""Every method by name, in the order help texts and errors list them."""


def register(method: Method) -> Method:
    """Add ``method`` to :data:`METHODS` (a name already taken is refused); returns it."""
    if method.name in METHODS:
        raise BattleError(f"method {method.name!r} is already registered")
    METHODS[method.name] = method
    return method


def method_names(learns: bool | None = None) -> tuple[str, ...]:
    """The registered names (only those that learn, or only the controls, if ``learns``)."""
    return tuple(n for n, m in METHODS.items() if learns is None or m.learns == learns)


def unknown_method(name: str, note: str = "") -> BattleError:
    """The error of a method name that is not registered (it lists the valid names)."""
    return BattleError(f"unknown method {name!r}; valid: {', '.join(METHODS)}{note}")


def find_method(name: str) -> Method | None:
    """The registered method ``name``, or None."""
    return METHODS.get(name)


def get_method(name: str) -> Method:
    """The registered method ``name``; an unknown name raises :func:`unknown_method`."""
    method = METHODS.get(name)
    if method is None:
        raise unknown_method(name)
    return method


def build_config(name: str, preset: str, settings: RunSettings | None = None) -> AttackConfig:
    """The config a run of ``name`` uses: its ``preset``, then ``settings``, overrides last.

    A method that learns nothing takes only the seed, episodes and eps of ``settings``; the
    oracle is refused for a method without one.
    """
    method, settings = get_method(name), settings or RunSettings()
    if settings.oracle and not method.oracle:
        raise BattleError(f"method {name!r} has no oracle reward (it learns from no reward)")
    config = method.config(preset, settings.oracle)
    pebble = config.pebble
    if method.learns and settings.steps:
        pebble = with_steps(pebble, settings.steps)
    labels = settings.labels if method.learns else 0
    config = replace(
        config,
        pebble=replace(pebble, seed=settings.seed, max_feedback=labels or pebble.max_feedback),
    )
    if settings.episodes:
        config = replace(config, attack_eval_episodes=settings.episodes)
    if settings.eps is not None:
        config = replace(config, threat=replace(config.threat, eps=settings.eps))
    return apply_overrides(config, settings.override) if method.learns else config


def train_method(
    name: str,
    scenario: Scenario,
    preset: str,
    settings: RunSettings,
    out_dir: Path,
    show_progress: bool = False,
    victim: Victim | None = None,
    teacher: Teacher | None = None,
) -> dict[str, Any]:
    """Train (or evaluate) one run of ``name`` into ``out_dir`` (see :class:`Trainer`)."""
    config = build_config(name, preset, settings)
    return get_method(name).train(
        scenario,
        config,
        out_dir,
        victim=victim,
        teacher=teacher,
        show_progress=show_progress,
        preset=preset,
    )


def report_label(name: str, oracle: bool = False) -> str:
    """The label of ``name`` in reports (``(oracle)`` appended where it used the oracle); an
    unregistered name (a record of a retired method) is its own label."""
    method = find_method(name)
    label = method.label if method else name
    return f"{label} (oracle)" if oracle and (method is None or method.oracle) else label


def method_of_record(record: Mapping[str, Any]) -> str:
    """The registered method of a ``result.json`` written outside a sweep (no run.json): the
    one recorded as ``record["method"]`` whose switches the record's match most closely, with
    its variant's suffix; an unregistered method is returned as recorded."""
    recorded, switches = str(record["method"]), record.get("switches") or {}
    matches = [
        m
        for m in METHODS.values()
        if m.recorded == recorded and all(switches.get(k) == v for k, v in m.switches)
    ]
    if not matches:
        return recorded
    best = max(reversed(matches), key=lambda m: len(m.switches))  # ties: the later one
    return best.name + (best.variant(switches) if best.variant else "")


__all__ = [
    "METHODS",
    "AttackConfig",
    "Loader",
    "Method",
    "RunSettings",
    "Trainer",
    "build_config",
    "find_method",
    "get_method",
    "method_names",
    "method_of_record",
    "register",
    "report_label",
    "train_method",
    "unknown_method",
]
