"""The finishing phase (``battle refit``): the adversary fitted offline to the final intention.

During training (Algorithm 1) the adversary takes a few inner steps per env step towards an
intention policy that keeps moving, so the attack a run ends with lags the intention it ends
with: on Meta-World faucet-close an attacked victim often reaches the target and then undoes
it where the final intention alone holds it (see docs/findings.md). The refit keeps
the run's final intention (or a snapshot's) fixed and gives the adversary ``steps`` more Adam
steps of the inner loss (eq. 6 with h_w = 1, as the weighting function is a device of the
bi-level training) on the states of the run's replay. It takes no env step and no label: the
replay, the intention and the adversary are the run's own. By default the loss sees the
victim as the deterministic policy it is when evaluated (action-space KL,
``BattleConfig.victim_std``). The result is an adversary folder inside the run (``RUN/refit/``
by default, with ``config.json`` and ``meta.json``), evaluated by ``battle eval RUN --refit``.

Which intention to keep fixed matters most: a run's intention swings between snapshots
(faucet-close: 17% to 93% of validation episodes within its last 60k steps) and the refit
follows it. ``RefitConfig.select`` picks the snapshot whose intention scores best, on the
run's own in-training evaluations (``training``) or on fresh validation episodes
(``validation``, :func:`validate_intentions`; written to ``selection.json``), or refits
towards the few best validated ones and keeps the refit whose attack validates best
(``attack``); with validation the refit costs env episodes, though still no label.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.attacks.bilevel import inner_update, intention_distribution, state_weights
from battle.attacks.config import BattleConfig, check_loss_dims
from battle.attacks.intentions import LearnedIntention
from battle.attacks.saved import best_snapshot, load_attack, load_intention, snapshot_folder
from battle.errors import AT_LEAST_ONE, NON_NEGATIVE, BattleError, check_fields
from battle.utils.checkpoint import (
    config_from_dict,
    config_to_dict,
    read_json,
    with_schema,
    write_json,
    write_meta,
)
from battle.utils.logging import progress
from battle.utils.runs import latest_checkpoint
from battle.victims import ModuleVictim
from battle.victims.memory import MemoryVictim

REFIT_FOLDER = "refit"
"""Default name of the refit adversary's folder inside the run folder."""


@dataclass(frozen=True)
class RefitConfig:
    """How ``battle refit`` fits a run's adversary to its fixed intention policy."""

    snapshot: int = 0
    """Start from the adversary and intention actor saved at this env step (RUN/snapshots/;
    0: the run's final ones). The states are always the whole replay of the latest
    checkpoint."""
    select: Literal["none", "training", "validation", "attack"] = "none"
    """Instead of --snapshot, start from the snapshot whose intention policy scores best
    (the intention swings from snapshot to snapshot and the refit follows it): training =
    best eval/intention_success of the run's own in-training evaluations (free, but few
    episodes: noisy); validation = each snapshot's intention from --select-from on rolled out
    alone for --select-episodes episodes (first reset --select-seed), most last-step
    successes; costs those env episodes and reads the env's success flag; attack = refit
    towards each of the --select-top best validated intentions and keep the refit whose
    attacked victim succeeds most at the last step on the same validation episodes. Ties go
    to the later step (attack: to the better validated intention)."""
    select_from: int = 0
    """First env step whose snapshot --select validation/attack considers (0: every one)."""
    select_until: int = 0
    """Last env step whose snapshot --select considers (0: no limit). With --states-until the
    same step, the refit is that of a run trained for this many steps: nothing in training
    depends on --steps but the loop's length, so a longer run's first steps are the shorter
    run's."""
    select_episodes: int = 30
    """Validation episodes per snapshot intention, and per refit for --select attack."""
    select_seed: int = 3000
    """Env seed of the first validation episode; keep it apart from the test seeds."""
    select_top: int = 3
    """How many of the best validated intentions --select attack refits towards."""
    states_until: int = 0
    """Fit on the replay's states of the first this many env steps only (0: the whole replay;
    PEBBLE's replay never wraps, so its first N entries are the states of steps 1..N)."""
    steps: int = 10_000
    """Adam steps of the inner loss."""
    victim_std: float = 0.1
    """> 0: the loss treats the victim as deterministic with this std (action-space KL);
    0: the exact KL to the victim's own tanh-Gaussian (the paper's eq. 6)."""
    loss_dims: tuple[int, ...] = ()
    """Action dimensions the loss compares, in battle attack's format (e.g. 0-2, or 0,1,2 or
    0 1 2: a Meta-World arm without its gripper);
    empty: the run's own loss_dims (every dimension unless the run restricted them; the free
    ones of an ``intention_pinned`` run)."""
    batch: int = 0
    """States per step; 0: the run's adversary_batch."""
    lr: float = 0.0
    """Adam learning rate (fresh optimiser state); 0: the run's adversary_lr."""
    seed: int = 0
    """Seed of the minibatch draws."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "refit ",
            **dict.fromkeys(("steps", "select_episodes", "select_top"), AT_LEAST_ONE),
            **dict.fromkeys(
                ("snapshot", "select_from", "select_until", "select_seed", "states_until"),
                NON_NEGATIVE,
            ),
            **dict.fromkeys(("batch", "seed", "victim_std", "lr"), NON_NEGATIVE),
        )
        if self.steps < 1:
            raise BattleError(f"refit steps must be >= 1, got {self.steps}")
        if self.victim_std < 0 or self.batch < 0 or self.lr < 0 or self.snapshot < 0:
            raise BattleError("refit victim_std, batch, lr and snapshot must be >= 0")
        check_loss_dims(self.loss_dims, owner="refit ")
        if self.select not in ("none", "training", "validation", "attack"):
            raise BattleError(
                f"refit select must be none, training, validation or attack, got {self.select!r}"
            )
        if self.select != "none" and self.snapshot:
            raise BattleError("give either a refit snapshot or --select, not both")
        if self.select_episodes < 1 or self.select_top < 1:
            raise BattleError("refit select_episodes and select_top must be >= 1")
        if min(self.select_from, self.select_until, self.states_until) < 0:
            raise BattleError("refit select_from, select_until and states_until must be >= 0")
        if self.select_until and self.select_until < self.select_from:
            raise BattleError("refit select_until must be 0 or >= select_from")
        if self.select_until and self.select == "training":
            raise BattleError("--select-until applies to --select validation or attack")


def replay_states(run: Path, until: int = 0) -> np.ndarray:
    """The states stored in the replay of ``run``'s latest checkpoint, oldest first: every one,
    or (``until`` > 0) those of the first ``until`` env steps."""
    from battle.preferences.learner import IntentionLearner

    ckpt = latest_checkpoint(run)
    path = None if ckpt is None else ckpt / IntentionLearner.REPLAY_FILE
    if path is None or not path.is_file():
        raise BattleError(f"{run} has no checkpoint with a replay (a BATTLE run writes one)")
    obs = load_file(str(path))["obs"]
    if until:
        stored = len(obs)
        if until > stored:
            raise BattleError(f"{run}'s replay holds {stored} states, fewer than {until}")
        pebble = read_json(run / "config.json")["pebble"]
        if pebble["buffer_size"] < pebble["total_steps"]:
            raise BattleError(f"{run}'s replay is shorter than its run: its states are not 1..N")
        obs = obs[:until]
    return np.ascontiguousarray(obs, dtype=np.float32)


def validate_intentions(
    run: Path, first: int, episodes: int, seed: int, show_progress: bool = False, last: int = 0
) -> list[dict[str, Any]]:
    """Success of every snapshot intention of ``run`` from step ``first`` on (to ``last``; 0:
    the end), rolled out alone (deterministic) for ``episodes`` episodes whose first reset uses
    ``seed``: one ``{"step", "success_last", "success_any", "env_steps"}`` row per snapshot
    that keeps an actor (``env_steps``: what its episodes cost)."""
    from battle.attacks.battle import INTENTION_SNAPSHOT, SNAPSHOTS
    from battle.evaluation.evaluate import evaluate_policy

    scenario, victim, _ = load_attack(run)
    steps = sorted(int(p.name.removeprefix("step")) for p in (run / SNAPSHOTS).glob("step*"))
    steps = [
        s
        for s in steps
        if first <= s <= (last or s) and (snapshot_folder(run, s) / INTENTION_SNAPSHOT).is_file()
    ]
    if not steps:
        span = f"{first}-{last}" if last else f"{first} on"
        raise BattleError(f"{run} keeps no snapshot intention from step {span}")
    rows = []
    for step in steps:
        agent, _ = load_intention(
            run, victim.obs_dim, victim.act_dim, snapshot_folder(run, step), victim=victim
        )
        act = partial(agent.act, deterministic=True)
        result = evaluate_policy(scenario, act, episodes, seed, show_progress, f"intention {step}")
        rows.append(
            {
                "step": step,
                "success_last": result.success_last,
                "success_any": result.success_any,
                "env_steps": result.env_steps,
            }
        )
    return rows


def ranked_steps(rows: list[dict[str, Any]]) -> list[int]:
    """The rows' steps, most last-step successes first, ties to the later step."""
    ranked = sorted(rows, key=lambda r: (r["success_last"], r["step"]), reverse=True)
    return [int(r["step"]) for r in ranked]


def best_validated(rows: list[dict[str, Any]]) -> int:
    """The step of the row with the most last-step successes, ties to the later step."""
    return ranked_steps(rows)[0]


def fit_adversary(
    adversary: Any,
    loss_victim: Any,
    actor: torch.nn.Module,
    states: np.ndarray,
    steps: int,
    batch: int,
    rng: np.random.Generator,
    dims: tuple[int, ...] | None = None,
    show_progress: bool = False,
) -> list[float]:
    """``steps`` unweighted inner updates of ``adversary`` towards ``actor`` (fixed) on
    minibatches of ``states`` drawn with ``rng``; the KL of every step."""
    losses: list[float] = []
    bar = progress(steps, "refit", enabled=show_progress)
    for _ in range(steps):
        obs = torch.as_tensor(states[rng.integers(0, len(states), size=batch)])
        target = intention_distribution(actor, obs)
        weights = state_weights(None, obs)
        losses.append(inner_update(adversary, loss_victim, target, weights, obs, dims))
        bar.update(1)
    bar.close()
    return losses


def _refit_towards(
    run: Path, config: RefitConfig, step: int, states: np.ndarray, show_progress: bool
) -> tuple[Any, Any, Any, list[float], float]:
    """Scenario, victim, adversary, KL per step and learning rate of the refit that starts
    from snapshot ``step`` (0: the run's end) and follows that snapshot's (live) intention."""
    snapshot = snapshot_folder(run, step) if step else None
    scenario, victim, adversary = load_attack(run, snapshot)
    agent, _ = load_intention(run, victim.obs_dim, victim.act_dim, snapshot, victim=victim)
    run_config = config_from_dict(BattleConfig, read_json(run / "config.json"))
    check_loss_dims(config.loss_dims, victim.act_dim)
    pinned_free = agent.free if isinstance(agent, LearnedIntention) else ()
    if isinstance(victim, MemoryVictim):  # its replay contexts are not read back here yet
        raise BattleError("battle refit does not support victims with memory (a DT) yet")
    loss_victim = victim
    if config.victim_std > 0:
        loss_victim = ModuleVictim(victim, victim.obs_dim, victim.act_dim, config.victim_std)
    lr = config.lr or run_config.adversary_lr
    for group in adversary.opt.param_groups:
        group["lr"] = lr
    losses = fit_adversary(
        adversary,
        loss_victim,
        agent.actor,
        states,
        config.steps,
        batch=config.batch or run_config.adversary_batch,
        rng=np.random.default_rng(config.seed),
        dims=config.loss_dims or run_config.loss_dims or pinned_free,
        show_progress=show_progress,
    )
    return scenario, victim, adversary, losses, lr


def _candidates(
    run: Path, config: RefitConfig, show_progress: bool
) -> tuple[list[int], list[dict[str, Any]]]:
    """The snapshot steps to refit towards, best first, and the validation rows if any."""
    if config.select == "training":
        return [best_snapshot(run, "eval/intention_success")[0]], []
    if config.select == "none":
        return [config.snapshot], []
    rows = validate_intentions(
        run,
        config.select_from,
        config.select_episodes,
        config.select_seed,
        show_progress,
        config.select_until,
    )
    top = config.select_top if config.select == "attack" else 1
    return ranked_steps(rows)[:top], rows


def refit(
    run: Path, config: RefitConfig, name: str = REFIT_FOLDER, show_progress: bool = True
) -> dict[str, Any]:
    """Refit ``run``'s adversary (see the module docstring) and write it to ``run/name``."""
    from battle.attacks.base import evaluate_attack

    if not name or "/" in name or name in (".", "..", "checkpoint", "snapshots"):
        raise BattleError(f"refit folder must be a plain new name inside the run, got {name!r}")
    if not run.is_dir():
        raise BattleError(f"run folder {run} does not exist")
    steps, validation = _candidates(run, config, show_progress)
    states = replay_states(run, config.states_until)
    spent = sum(int(r["env_steps"]) for r in validation)
    best: tuple[float, int, Any] | None = None
    for step in steps:
        fitted = _refit_towards(run, config, step, states, show_progress)
        score = 0.0
        if config.select == "attack":
            scenario, victim, adversary = fitted[:3]
            report = evaluate_attack(
                scenario,
                victim,
                adversary,
                config.select_episodes,
                config.select_seed,
                show_progress,
                with_clean=False,
            )
            score, spent = report.attack.success_last, spent + report.attack.env_steps
            next(r for r in validation if r["step"] == step)["attack_success_last"] = score
        if best is None or score > best[0]:
            best = (score, step, fitted)
    assert best is not None
    _, step, (scenario, _, adversary, losses, lr) = best
    out = run / name
    out.mkdir(parents=True, exist_ok=True)
    adversary.save(out)
    write_json(out / "config.json", with_schema(config_to_dict(config)))
    if validation:
        write_json(out / "selection.json", {"picked": step, "validation": validation})
    window = max(1, min(500, len(losses) // 10))
    kl = {"first": float(np.mean(losses[:window])), "last": float(np.mean(losses[-window:]))}
    write_meta(
        out,
        config.seed,
        method="battle-refit",
        source_step=step,
        states=len(states),
        selection_env_steps=spent,
    )
    return {
        "run_folder": str(run),
        "refit_folder": str(out),
        "scenario": scenario.name,
        "source_step": step,
        "validation": validation,
        "selection_env_steps": spent,
        "states": len(states),
        "kl": kl,
        "lr": lr,
    }


def load_refit_config(folder: Path) -> RefitConfig:
    """The :class:`RefitConfig` a refit folder was written with."""
    return config_from_dict(RefitConfig, read_json(folder / "config.json"), f"{folder}")
