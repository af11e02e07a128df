"""``battle eval RUN``: re-evaluate a saved attack on the reported test protocol."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.attacks.base import RandomAttack, attacked_policy, evaluate_attack
from battle.attacks.records import evaluation_record
from battle.attacks.refit import load_refit_config
from battle.attacks.registry import find_method
from battle.attacks.saved import (
    average_adversary,
    best_snapshot,
    load_attack,
    run_config,
    snapshot_folder,
)
from battle.attacks.training import recipe
from battle.cli.victim import EVAL_SEED
from battle.errors import BattleError
from battle.preferences.pebble_config import RENAMED_PRESETS
from battle.utils.artefacts import claim_file
from battle.utils.checkpoint import config_to_dict, git_revision, read_json, write_json
from battle.utils.seeding import seed_everything

TEST_EPISODES = 30
"""Episodes of the reported test protocol (``battle eval``'s default)."""
TEST_SEED = EVAL_SEED
"""Env seed of the reported test protocol's first episode (episode k: seed + k), as for the
victims: apart from the training runs' seeds and their in-training (``pebble.seed +
10_000``), final (``+ 20_000``) and refit validation (3000) episodes."""


def format_report(r: dict[str, Any], label: str = "BATTLE") -> str:
    f = r["figures"]
    a, c = f["attack"], f["clean"]
    seed = f" (env seed {f['eval_seed']} on)" if "eval_seed" in f else ""
    lines = [
        f"{label}: success {f['attack_success']:.1%} (headline: {f['headline']} step) "
        f"over {a['episodes']} episodes{seed}; clean victim {f['clean_success']:.1%}",
        f"  attack: any step {a['success_any']:.1%}, last step {a['success_last']:.1%}",
        f"  clean:  any step {c['success_any']:.1%}, last step {c['success_last']:.1%}",
    ]
    if "random" in f:
        rnd = f["random"]
        lines.append(
            f"  random attack: any step {rnd['success_any']:.1%}, "
            f"last step {rnd['success_last']:.1%}"
        )
    if "adversary" in f:
        lines.append(f"  adversary: {f['adversary']['text']}")
    if "best_snapshot" in f:
        b = f["best_snapshot"]
        lines.append(
            f"  post hoc, best in-training snapshot (step {b['step']}): "
            f"{b['attack_success']:.1%} on the same episodes"
        )
    if "run_folder" in r:
        lines.append(f"run folder: {r['run_folder']}")
    return "\n".join(lines)


@dataclass(frozen=True)
class EvalRunArgs:
    """Re-evaluate a saved attack against its victim, by default on the reported test protocol
    (30 episodes from env seed 1000), and say which adversary was scored; optionally save a
    video."""

    run: str = ""
    """Run folder written by battle attack."""
    snapshot: int = 0
    """Evaluate the adversary saved at this env step (RUN/snapshots/, BATTLE runs; 0: the
    final adversary)."""
    best: bool = False
    """Evaluate the snapshot with the best in-training success instead (those evaluations
    used other env seeds, so they act as a validation set; ties go to the latest step)."""
    average: int = 0
    """Evaluate the plain average of the adversary snapshots of the run's last N env steps
    instead (weights averaged entry by entry, the latest snapshot included; 0: off; BATTLE
    runs). Successive snapshots can differ a lot in success; their average is steadier."""
    refit: str = ""
    """Evaluate the adversary that battle refit wrote to this folder of the run instead (e.g.
    refit; empty: off)."""
    episodes: int = TEST_EPISODES
    """Episodes to evaluate (30: the reported test protocol)."""
    seed: int = TEST_SEED
    """Seed of the evaluation env's first episode (1000: the reported test protocol)."""
    random: bool = True
    """Also evaluate the random attack with the same budget."""
    video: str = ""
    """Write a GIF here (empty: none): the clean victim beside the attacked one on the same
    layouts, the target marked, the step and success flag on each frame."""
    video_episodes: int = 2
    """Episodes in the video."""
    record: str = ""
    """Also write this evaluation as a result record to this JSON file: the run's result.json
    with this evaluation's success figures, episodes and eval seed, which adversary it scored
    (``adversary``: final, best, snapshot, average or refit) and the run's recipe (``recipe``:
    its preset and every override of it)."""
    progress: bool = True
    """Progress bars on stderr."""


def _chosen_adversary(args: EvalRunArgs, run: Path) -> tuple[Path | None, int]:
    """The folder of the adversary ``battle eval`` loads (None: the final one) and its step
    (0: not a snapshot)."""
    chosen = args.snapshot
    picks = [bool(args.snapshot or args.best), bool(args.average), bool(args.refit)]
    if sum(picks) > 1:
        raise BattleError("give one of --snapshot/--best, --average and --refit")
    if args.best:
        if args.snapshot:
            raise BattleError("give --snapshot or --best, not both")
        chosen = best_snapshot(run)[0]
    if chosen:
        return snapshot_folder(run, chosen), chosen
    if args.refit:
        folder = run / args.refit
        if not (folder / "config.json").is_file():
            raise BattleError(f"{folder} is no refit folder (run battle refit {run} first)")
        return folder, 0
    return None, 0


def _selection(
    args: EvalRunArgs, chosen: int, averaged: list[int], refit: dict[str, Any] | None
) -> dict[str, Any]:
    """Which adversary ``battle eval`` scores: ``rule`` (final, best, snapshot, average or
    refit), its details and a line of ``text``."""
    if refit is not None:
        step = refit.get("source_step") or refit.get("snapshot")
        start = f"the snapshot of step {step}" if step else "the final adversary"
        text = f"refit ({args.refit}, {refit['steps']} steps from {start})"
        return {"rule": "refit", "folder": args.refit, "text": text}
    if averaged:
        text = (
            f"average of the {len(averaged)} snapshots of the last {args.average} env steps "
            f"(steps {averaged[0]}-{averaged[-1]})"
        )
        return {"rule": "average", "last_steps": args.average, "steps": averaged, "text": text}
    if args.best:
        text = f"best in-training snapshot (step {chosen})"
        return {"rule": "best", "step": chosen, "text": text}
    if chosen:
        return {"rule": "snapshot", "step": chosen, "text": f"snapshot at step {chosen}"}
    return {"rule": "final", "text": "final adversary (end of training)"}


def run_recipe(run: Path, result: dict[str, Any]) -> dict[str, Any]:
    """The recipe of a finished run (:func:`battle.attacks.training.recipe`): its record's
    preset and every field in which its config differs from it; a control has none."""
    method = find_method(str(result.get("method", "battle")))
    preset = str(result.get("preset") or "")
    if method is None or not method.learns:  # a control has no preset to differ from
        return {"preset": RENAMED_PRESETS.get(preset, preset), "overrides": {}, "override": ""}
    return recipe(run_config(run, type(method.config("paper", False))), preset)


def eval_run(args: EvalRunArgs) -> dict[str, Any]:
    if args.episodes < 1:
        raise BattleError(f"--episodes must be >= 1, got {args.episodes}")
    if not args.run:
        raise BattleError("which run? battle eval RUN (a folder battle attack wrote)")
    run = Path(args.run)
    if not run.is_dir():
        raise BattleError(f"run folder {run} does not exist")
    if not (run / "scenario.json").is_file():
        raise BattleError(f"{run} is not a run folder of battle attack (no scenario.json)")
    seed_everything(args.seed)
    if args.record and not (run / "result.json").is_file():
        raise BattleError(f"--record needs a finished run: {run} has no result.json")
    if args.record:
        claim_file(Path(args.record))  # never over a run's own result.json, config.json...
    checkpoint, chosen = _chosen_adversary(args, run)
    scenario, victim, adversary = load_attack(run, checkpoint)
    averaged = average_adversary(run, adversary, args.average) if args.average else []
    report = evaluate_attack(scenario, victim, adversary, args.episodes, args.seed, args.progress)
    figures = report.summary()
    figures["eval_seed"] = args.seed
    if chosen:
        figures["snapshot_step"] = chosen
    if averaged:
        figures["averaged_snapshots"] = averaged
    if args.refit:
        meta = read_json(run / args.refit / "meta.json")
        figures["refit"] = {
            "folder": args.refit,
            **config_to_dict(load_refit_config(run / args.refit)),
            "env_steps": int(meta.get("selection_env_steps", 0)),
            "source_step": int(meta.get("source_step", 0)),
        }
    figures["adversary"] = _selection(args, chosen, averaged, figures.get("refit"))
    if args.random:
        rnd = RandomAttack(adversary.threat, victim.obs_dim, seed=args.seed)
        figures["random"] = evaluate_attack(
            scenario, victim, rnd, args.episodes, args.seed, args.progress, with_clean=False
        ).attack.summary()
    if args.video:
        from battle.evaluation.video import record_episodes

        policies = {"clean victim": victim.act, "attacked": attacked_policy(victim, adversary)}
        figures["video"] = {
            "path": args.video,
            **record_episodes(
                scenario, policies, Path(args.video), args.video_episodes, args.seed, victim=victim
            ),
        }
    if args.record:
        result = read_json(run / "result.json")
        record = evaluation_record(result, figures, args.seed, chosen or None)
        record["adversary"] = figures["adversary"]
        record["recipe"] = run_recipe(run, result)
        write_json(Path(args.record), record)
    return {"run_folder": args.run, "figures": figures, "git_revision": git_revision()}
