"""Any method's saved attack, rebuilt from its run folder (JSON and safetensors only)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

from battle.attacks.adversary import ADVERSARY_FILE, Adversary
from battle.attacks.config import BattleConfig
from battle.attacks.ppo_attack import PPOAttack
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.utils.checkpoint import config_from_dict, read_json
from battle.utils.runs import keep_from_checkpoint, kept_folder, latest_checkpoint
from battle.utils.seeding import resolve_device
from battle.victims import load_victim
from battle.victims.store import check_victim_hash

T = TypeVar("T")

KEPT_ATTACK = "attack"
"""The subfolder where a finished run keeps its final attack (:func:`keep_attack`)."""
KEPT_ATTACK_FILES = (ADVERSARY_FILE, PPOAttack.POLICY_FILE, PPOAttack.SETTINGS_FILE)
"""The checkpoint files the methods' loaders read (BATTLE's adversary; a PPO attack's policy
and settings): a few hundred kB that a run keeps of its checkpoint when it finishes."""


def keep_attack(run: Path) -> Path | None:
    """Copy the final attack's files from ``run``'s last checkpoint into ``run/attack/``, so a
    finished run is re-scored (``battle eval``) without its git-ignored checkpoint; the folder
    (None: nothing to keep, e.g. an untrained control)."""
    return keep_from_checkpoint(run, KEPT_ATTACK_FILES, KEPT_ATTACK)


def attack_checkpoint(run: Path) -> Path | None:
    """Where ``run``'s trained attack is read from: its last checkpoint, else the copy the
    finished run kept (:func:`keep_attack`); None: neither."""
    return latest_checkpoint(run) or kept_folder(run, KEPT_ATTACK)


def run_config(run: Path, config_type: type[T]) -> T:
    """The ``config_type`` configuration in ``run``'s ``config.json``."""
    return config_from_dict(config_type, read_json(run / "config.json"), f"{run}/config.json")


def load_attack(run: Path, checkpoint: Path | None = None) -> tuple[Any, Any, Any]:
    """Scenario, victim and trained attack of any method's run folder (JSON + safetensors).

    The method is the one ``meta.json`` names; its loader comes from
    :mod:`battle.attacks.registry` (``checkpoint``, None: the run's latest complete one). The
    victim is the one ``scenario.json`` records, refused if its weights changed since.
    """
    from battle.attacks.registry import get_method

    if not run.is_dir():
        raise BattleError(f"run folder {run} does not exist")
    scen = read_json(run / "scenario.json")
    scenario = make_scenario(scen["name"], scen["task"], **scen.get("options", {}))
    if scen.get("victim"):  # the victim the run attacked (older folders: the scenario's own)
        scenario = replace(scenario, victim=scen["victim"])
        if scen.get("victim_sha256"):  # and the weights it had then (older folders: none)
            check_victim_hash(str(scen["victim"]), str(scen["victim_sha256"]), f"{run}")
    method = get_method(read_json(run / "meta.json").get("method", "battle"))
    ckpt = checkpoint or attack_checkpoint(run)
    if ckpt is None and method.learns:
        raise BattleError(f"{run} has no checkpoint yet")
    device = resolve_device("cpu")
    victim = load_victim(scenario.victim, device)
    return scenario, victim, method.load(run, ckpt, victim, device)


def load_intention(
    run: Path, obs_dim: int, act_dim: int, snapshot: Path | None = None, victim: Any = None
) -> tuple[Any, bool]:
    """The intention policy's SAC of a BATTLE run with a learned intention, and whether its
    actor is the one of ``snapshot`` (``obs_dim``, ``act_dim``: the victim's).

    The critics are always the run's latest checkpoint's; the actor is the snapshot's where the
    snapshot holds one (older runs' snapshots keep only the adversary), else the checkpoint's.
    A run with ``intention_pinned`` needs its clean ``victim``: the answer is then a
    :class:`~battle.attacks.intentions.LearnedIntention` whose ``act`` and ``actor`` complete
    the SAC's free dimensions with the victim's action, and ``agent`` is the SAC itself.
    """
    from battle.agents.sac import SAC
    from battle.attacks.battle import INTENTION_SNAPSHOT
    from battle.attacks.intentions import LearnedIntention
    from battle.utils.checkpoint import load_weights

    config = run_config(run, BattleConfig)
    ckpt = latest_checkpoint(run)
    if ckpt is None or config.intention != "pebble":
        raise BattleError(f"{run} has no learned intention (a checkpoint of --intention pebble)")
    pinned = config.intention_pinned
    if pinned and victim is None:
        raise BattleError(
            f"{run} pins the intention's action dimensions {list(pinned)} to the victim's: "
            "load its intention with the victim (load_intention(..., victim=victim))"
        )
    own_dim = act_dim - len(pinned)
    agent = SAC(obs_dim, own_dim, config.pebble.sac, resolve_device("cpu"))
    agent.load(ckpt)
    own = snapshot is not None and (snapshot / INTENTION_SNAPSHOT).is_file()
    if own:
        assert snapshot is not None
        load_weights(snapshot / INTENTION_SNAPSHOT, agent.actor)
    if pinned:
        return LearnedIntention(agent, victim, pinned, act_dim, None), own
    return agent, own


def load_reward(run: Path, obs_dim: int, act_dim: int) -> Any:
    """The learned reward ensemble of a BATTLE run's latest checkpoint (``obs_dim``,
    ``act_dim``: the victim's), the one its intention trained on last."""
    from battle.preferences.pebble import Pebble
    from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig

    ckpt = latest_checkpoint(run)
    if ckpt is None or not (ckpt / Pebble.REWARD_FILE).is_file():
        raise BattleError(f"{run} has no learned reward (a checkpoint of --intention pebble)")
    pebble = read_json(run / "config.json")["pebble"]
    config = config_from_dict(RewardModelConfig, pebble["reward"], f"{run}/config.json")
    model = RewardEnsemble(obs_dim, act_dim, config, resolve_device("cpu"))
    model.load(ckpt / Pebble.REWARD_FILE)
    return model


def snapshot_weights(
    run: Path, file: str, what: str, first: int, last: int
) -> tuple[list[dict[str, Any]], list[int]]:
    """The ``file`` weights (``what``: their name in errors) that ``run``'s snapshots from
    step ``first`` to ``last`` hold, in step order, and those snapshots' steps."""
    from battle.attacks.battle import SNAPSHOTS
    from battle.utils.checkpoint import load_tensors

    folders = sorted(
        p
        for p in (run / SNAPSHOTS).glob("step*")
        if first <= int(p.name.removeprefix("step")) <= last and (p / file).is_file()
    )
    if not folders:
        raise BattleError(f"{run} has no snapshot with {what} in [{first}, {last}]")
    saved = [load_tensors(p / file) for p in folders]
    return saved, [int(p.name.removeprefix("step")) for p in folders]


def mean_weights(saved: list[dict[str, Any]]) -> dict[str, Any]:
    """Entry-by-entry mean of state dicts with the same keys and shapes."""
    import torch

    return {k: torch.stack([w[k] for w in saved]).mean(0) for k in saved[0]}


def average_intention(run: Path, agent: Any, first: int, last: int) -> list[int]:
    """Load into ``agent.actor`` the plain average of the intention actors that ``run``'s
    snapshots from step ``first`` to ``last`` hold (the weights, entry by entry); the steps.

    An analysis of a finished run: a stand-in for a Polyak-averaged intention policy.
    """
    from battle.attacks.battle import INTENTION_SNAPSHOT

    saved, steps = snapshot_weights(run, INTENTION_SNAPSHOT, "an intention actor", first, last)
    agent.actor.load_state_dict(mean_weights(saved))
    return steps


def average_adversary(run: Path, adversary: Adversary, last_steps: int) -> list[int]:
    """Load into ``adversary`` the plain average of the adversary snapshots of ``run``'s last
    ``last_steps`` env steps (those at most ``last_steps`` before its latest snapshot, which
    is included; the weights, entry by entry); the steps averaged.

    Successive snapshots of one run can differ a lot in success (the adversary follows a
    moving intention policy); their average is a steadier attack, as an averaged intention
    is a steadier policy (stochastic weight averaging, applied after training).
    """
    from battle.attacks.battle import SNAPSHOTS

    if last_steps < 0:
        raise BattleError(f"the averaging window must be >= 0 steps, got {last_steps}")
    steps = sorted(
        int(p.name.removeprefix("step"))
        for p in (run / SNAPSHOTS).glob("step*")
        if (p / ADVERSARY_FILE).is_file()
    )
    if not steps:
        raise BattleError(f"{run} has no adversary snapshots (a BATTLE run saves them)")
    first = steps[-1] - last_steps
    saved, used = snapshot_weights(run, ADVERSARY_FILE, "an adversary", first, steps[-1])
    adversary.net.load_state_dict(mean_weights(saved))
    return used


def snapshot_folder(run: Path, step: int) -> Path:
    """The adversary snapshot a BATTLE run saved at its evaluation of ``step``."""
    from battle.attacks.battle import SNAPSHOTS

    folder = run / SNAPSHOTS / f"step{step:08d}"
    if not folder.is_dir():
        saved = sorted(p.name for p in (run / SNAPSHOTS).glob("step*"))
        raise BattleError(f"no snapshot at step {step} in {run}; saved: {saved}")
    return folder


def best_snapshot(run: Path, metric: str = "eval/attack_success") -> tuple[int, float]:
    """Step and score of the snapshot with the best in-training evaluation.

    The in-training evaluations (``metric`` in ``metrics.jsonl``: ``eval/attack_success``, the
    headline count of the attacked victim, or ``eval/intention_success``, the intention policy
    alone) play the part of a validation set: their episodes use other env seeds than
    ``battle eval``'s. Ties go to the latest step, so a run that never succeeded gives its
    last snapshot. For ``eval/intention_success`` only snapshots that keep an intention actor
    are candidates.
    """
    from battle.attacks.battle import INTENTION_SNAPSHOT, SNAPSHOTS
    from battle.utils.logging import read_metrics

    def candidate(step: int) -> bool:
        folder = run / SNAPSHOTS / f"step{step:08d}"
        if metric == "eval/intention_success":
            return (folder / INTENTION_SNAPSHOT).is_file()
        return folder.is_dir()

    rows = read_metrics(run / "metrics.jsonl") if (run / "metrics.jsonl").is_file() else []
    scored = [
        (float(r[metric]), int(r["step"]))
        for r in rows
        if r.get(metric) is not None and candidate(int(r["step"]))
    ]
    if not scored:
        raise BattleError(f"{run} has no snapshots evaluated for {metric}")
    success, step = max(scored)
    return step, success
