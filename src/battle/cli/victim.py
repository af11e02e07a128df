"""``battle victim ...``: list, evaluate, train and import victims."""

from __future__ import annotations

import shlex
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from battle.cli.args import DEFAULT_VICTIM_TASK
from battle.envs.metaworld import ACT_DIM, OBS_DIM, OPPOSITE, TASKS, check_task
from battle.envs.scenarios import make_scenario, scenario_options
from battle.errors import BattleError
from battle.evaluation import evaluate_policy
from battle.utils.artefacts import claim_folder, clear_folder
from battle.utils.checkpoint import read_json, write_json
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import check_fits, load_victim, save_victim_actor, zoo_card, zoo_names
from battle.victims.store import ZOO_DIR, ZOO_PREFIX, resolve_victim
from battle.victims.train import VictimTrainConfig, preset, train_victim

EVAL_SEED = 1000
"""Default evaluation seed: distinct from every training seed the zoo used."""


@dataclass(frozen=True)
class VictimEvalArgs:
    """Evaluate a victim on its own task and, clean, on its opposite and reach targets."""

    task: str = ""
    """Task the victim was trained on (any Meta-World v3 task); empty: the task the victim folder
    records, else the zoo victim's own, else faucet-open (the default task is faucet-close
    for a target, so faucet-open, its opposite, for a victim: the one the default attack
    attacks)."""
    victim: str = ""
    """Zoo name or victim folder; empty means the zoo victim of --task."""
    episodes: int = 50
    """Episodes per evaluation (random layout each reset)."""
    seed: int = EVAL_SEED
    """Seed of the evaluation env (layouts and their order)."""
    targets: bool = True
    """Also measure the clean victim on the opposite (where the task has one) and manipulation
    targets."""
    goal: str = ""
    """Target point G of the clean reach (manipulation) measurement as x,y,z (empty: its
    default G, 0.45,0.7,0.25); it must lie in the arm's reachable box."""
    goal_visible: bool = False
    """Show the goal coordinates to the victim."""
    device: str = "cpu"
    """cpu, cuda or auto."""
    progress: bool = True
    """Show progress bars on stderr."""


def victim_task(task: str, victim: str) -> str:
    """The task ``battle victim eval`` evaluates on: ``task`` if given, else the one the victim
    folder records, else the zoo victim's own task, else :data:`DEFAULT_VICTIM_TASK`."""
    if task:
        return check_task(task)
    canonical, folder = resolve_victim(victim) if victim else ("", Path())  # one-line errors
    if victim and not canonical.startswith(ZOO_PREFIX) and (folder / "config.json").is_file():
        recorded = read_json(folder / "config.json").get("task")
        if not recorded:
            raise BattleError(f"victim folder {folder} records no task; give --task")
        return check_task(str(recorded))
    name = victim.removeprefix("zoo:")
    return name if name in TASKS else DEFAULT_VICTIM_TASK


def evaluate_victim(args: VictimEvalArgs) -> dict[str, Any]:
    """Success of a victim on its task, and its clean success on the attack targets."""
    task = victim_task(args.task, args.victim)
    if args.episodes < 1:
        raise BattleError(f"--episodes must be >= 1, got {args.episodes}")
    seed_everything(args.seed)
    victim = load_victim(args.victim or task, resolve_device(args.device))
    check_fits(victim, OBS_DIM, ACT_DIM, f"the {task} env")
    runs = {"own": make_scenario("task", task, goal_visible=args.goal_visible)}
    if args.targets and task in OPPOSITE:  # tasks outside the paper's pairs have no opposite
        runs["opposite"] = make_scenario("opposite", OPPOSITE[task], goal_visible=args.goal_visible)
    if args.targets:
        reach = scenario_options("manipulation", args.goal, goal_visible=args.goal_visible)
        runs["manipulation"] = make_scenario("manipulation", task, **reach)
    figures: dict[str, Any] = {}
    for key, scenario in runs.items():
        res = evaluate_policy(
            scenario, victim.act, args.episodes, args.seed, args.progress, victim=victim
        )
        figures[key] = {"scenario": scenario.description, **res.summary()}
    return {
        "victim": args.victim or task,
        "task": task,
        "episodes": args.episodes,
        "seed": args.seed,
        "figures": figures,
    }


def format_eval(result: dict[str, Any]) -> str:
    lines = [f"victim {result['victim']} ({result['episodes']} episodes, seed {result['seed']})"]
    for key, fig in result["figures"].items():
        label = {
            "own": "own task",
            "opposite": "clean, opposite target",
            "manipulation": "clean, reach target",
        }[key]
        lines.append(
            f"  {label:<24} success any step {fig['success_any']:6.1%}   "
            f"last step {fig['success_last']:6.1%}   ({fig['scenario']})"
        )
    return "\n".join(lines)


def list_victims() -> dict[str, Any]:
    rows = []
    for name in zoo_names():
        card = zoo_card(name)
        own = card.get("eval", {}).get("own", {})
        opp = card.get("eval", {}).get("opposite", {})
        rows.append(
            {
                "name": name,
                "recipe": card.get("recipe"),
                "env_steps": card.get("env_steps"),
                "success_any": own.get("success_any"),
                "success_last": own.get("success_last"),
                "opposite_clean_any": opp.get("success_any"),
                "opposite_clean_last": opp.get("success_last"),
                "path": str(ZOO_DIR / name),
            }
        )
    return {"victims": rows, "missing": [t for t in TASKS if t not in zoo_names()]}


def _pct(x: Any) -> str:
    return "   -  " if x is None else f"{x:6.1%}"


def format_list(result: dict[str, Any]) -> str:
    lines = [f"{'victim':<14}{'recipe':<8}{'steps':>8}  own any  own last  opp any  opp last"]
    for r in result["victims"]:
        lines.append(
            f"{r['name']:<14}{r['recipe'] or '-':<8}{r['env_steps'] or 0:>8}  "
            f"{_pct(r['success_any'])}  {_pct(r['success_last'])}   "
            f"{_pct(r['opposite_clean_any'])}  {_pct(r['opposite_clean_last'])}"
        )
    if result["missing"]:
        lines.append(f"no zoo victim yet for: {', '.join(result['missing'])}")
    return "\n".join(lines)


@dataclass(frozen=True)
class VictimTrainArgs:
    """Train a victim (the zoo recipe by default) and write its folder with a model card."""

    preset: str = "cpu"
    """Recipe preset: cpu (BC warm start + SAC fine-tune), paper (pure SAC, 1M steps), tiny."""
    out: str = ""
    """Output folder; empty means runs/victims/<task>-<preset>-seed<seed>."""
    eval_seed: int = EVAL_SEED
    """Seed of the final evaluation."""
    force: bool = False
    """Replace what the output folder holds (a finished victim, another kind of artefact)."""
    progress: bool = True
    """Show progress bars on stderr."""


def claim_victim_folder(out: Path, force: bool, resumable: bool = False) -> None:
    """Refuse (one line, nothing written) a victim output folder that holds something:
    another kind of artefact, or a victim (unless ``resumable``: a killed ``battle victim
    train`` of it, with a checkpoint and no weights yet); with ``force``, empty it."""
    finished = (out / "actor.safetensors").is_file() or (out / "card.json").is_file()
    claim_folder(out, "victim", force, replace_same=finished or not resumable)
    if force:
        clear_folder(out)


def train(args: VictimTrainArgs, overrides: dict[str, Any], argv: list[str]) -> dict[str, Any]:
    config: VictimTrainConfig = preset(args.preset, **overrides)
    out = Path(args.out or f"runs/victims/{config.task}-{args.preset}-seed{config.seed}")
    claim_victim_folder(out, args.force, resumable=True)
    summary = train_victim(config, out, show_progress=args.progress)
    target = str(out) if out.resolve().parent != ZOO_DIR else ""
    ev = evaluate_victim(
        VictimEvalArgs(
            task=config.task,
            victim=str(out),
            episodes=config.eval_episodes,
            seed=args.eval_seed,
            goal_visible=config.goal_visible,
            device=config.device if config.device != "auto" else "cpu",
            progress=args.progress,
        )
    )
    eval_cmd = (
        f"battle victim eval --task {config.task} --episodes {config.eval_episodes} "
        f"--seed {args.eval_seed}"
    )
    if target:
        eval_cmd += f" --victim {shlex.quote(target)}"
    card = {
        **summary,
        "preset": args.preset,
        "goal_visible": config.goal_visible,
        "train_command": "battle victim train " + " ".join(shlex.quote(a) for a in argv),
        "eval_command": eval_cmd,
        "eval": ev["figures"],
    }
    write_json(out / "card.json", card)
    return {"run_folder": str(out), "figures": ev["figures"], "card": card}


@dataclass(frozen=True)
class VictimImportArgs:
    """Turn a Stable-Baselines3 SAC or TD3 model zip into a victim folder (no unpickling)."""

    model: str = ""
    """Path of the SB3 model zip."""
    out: str = ""
    """Output victim folder."""
    task: str = ""
    """Meta-World task the model was trained on (recorded, and sizes checked); optional."""
    td3_std: float = 0.1
    """Fixed pre-tanh std given to a deterministic (TD3) actor."""
    force: bool = False
    """Replace what the output folder holds (a victim, another kind of artefact)."""


def import_sb3(args: VictimImportArgs) -> dict[str, Any]:
    from battle.victims.sb3 import actor_from_sb3, detect_algo, read_sb3_policy

    if not args.model or not args.out:
        raise BattleError("battle victim import needs MODEL and --out")
    out = Path(args.out)
    claim_folder(out, "victim", args.force, replace_same=True)
    state = read_sb3_policy(Path(args.model))
    actor = actor_from_sb3(state, args.td3_std)
    task = check_task(args.task) if args.task else None
    if task is not None and (actor.obs_dim, actor.act_dim) != (OBS_DIM, ACT_DIM):
        raise BattleError(
            f"the model takes {actor.obs_dim} observations and gives {actor.act_dim} actions, "
            f"but Meta-World {task} has {OBS_DIM} and {ACT_DIM}"
        )
    algo = detect_algo(state)
    claim_victim_folder(out, args.force)
    save_victim_actor(out, actor, task, None, extra={"source": "stable-baselines3", "algo": algo})
    return {
        "run_folder": str(out),
        "figures": {
            "algo": algo,
            "obs_dim": actor.obs_dim,
            "act_dim": actor.act_dim,
            "hidden": [m.out_features for m in actor.trunk if hasattr(m, "out_features")],
        },
    }


@dataclass(frozen=True)
class VictimExportArgs:
    """Turn the policy of a `battle pbrl` run (e.g. SAC on a scenario's true reward, --oracle)
    into a victim folder with a model card; any registered scenario, not only Meta-World."""

    run: str = ""
    """Run folder written by battle pbrl."""
    out: str = ""
    """Output victim folder."""
    episodes: int = 50
    """Episodes of the card's evaluation on the run's own scenario."""
    seed: int = EVAL_SEED
    """Seed of that evaluation."""
    train_command: str = ""
    """The command that made the run (recorded in the model card)."""
    force: bool = False
    """Replace what the output folder holds (a victim, another kind of artefact)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def export_pbrl(args: VictimExportArgs) -> dict[str, Any]:
    from battle.preferences.intention import load_intention
    from battle.utils.runs import STATE_FILE, latest_checkpoint

    if not args.run or not args.out:
        raise BattleError("battle victim export needs RUN and --out")
    if args.episodes < 1:
        raise BattleError(f"--episodes must be >= 1, got {args.episodes}")
    run, out = Path(args.run), Path(args.out)
    if not (run / "scenario.json").is_file():
        raise BattleError(f"{run} is not a battle pbrl run folder (no scenario.json)")
    if out.resolve() == run.resolve():
        raise BattleError(f"--out {out} is the run folder itself; give another folder")
    claim_folder(out, "victim", args.force, replace_same=True)
    agent, _, config = load_intention(run)
    ckpt = latest_checkpoint(run)
    steps = int(read_json(ckpt / STATE_FILE)["step"]) if ckpt else 0
    scen = read_json(run / "scenario.json")
    task = str(scen["task"])
    extra = {"source": "battle pbrl", "scenario": scen["name"], "oracle": config.oracle}
    claim_victim_folder(out, args.force)
    save_victim_actor(out, agent.actor, task, config.seed, extra=extra)
    seed_everything(args.seed)
    scenario = make_scenario(scen["name"], task, **scen.get("options", {}))
    victim = load_victim(str(out))
    res = evaluate_policy(
        scenario, victim.act, args.episodes, args.seed, args.progress, victim=victim
    )
    state = read_json(run / "meta.json")
    card = {
        "recipe": "sac" if config.oracle else "pebble",
        "task": task,
        "scenario": scen["name"],
        "seed": config.seed,
        "env_steps": steps,
        "source_run": str(run),
        "source_git_revision": state.get("git_revision"),
        "train_command": args.train_command,
        "export_command": f"battle victim export {shlex.quote(str(run))} --out "
        f"{shlex.quote(str(out))} --episodes {args.episodes} --seed {args.seed}"
        + (f" --train-command {shlex.quote(args.train_command)}" if args.train_command else ""),
        "eval": {"own": {"scenario": scenario.description, **res.summary()}},
    }
    write_json(out / "card.json", card)
    return {"run_folder": str(out), "figures": card["eval"], "card": card}


__all__ = [
    "VictimEvalArgs",
    "VictimExportArgs",
    "VictimImportArgs",
    "VictimTrainArgs",
    "replace",
]
