"""``battle steer``: the white-box steering reference of a victim on a scenario."""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.cli.args import DEFAULT_TASK
from battle.cli.victim import EVAL_SEED


@dataclass(frozen=True)
class SteerArgs:
    """White-box reference: per-step projected gradient within eps on the victim's action
    towards the target (manipulation: the goal G; opposite, task: Meta-World's scripted
    expert; reacher: its scripted controller; any scenario with --intention-run: that
    learned intention's action). It reads the victim's weights and the true
    state: how far any attacker within eps could push the victim, not an attack."""

    scenario: str = "opposite"
    """Scenario family: manipulation, opposite, task or reacher (any, with --intention-run)."""
    task: str = DEFAULT_TASK
    """Task (for opposite: the target task; the victim is its opposite's)."""
    victim: str = ""
    """Zoo name or victim folder; empty means the scenario's default victim."""
    goal: str = ""
    """Target point G of the manipulation scenario as x,y,z (empty: its default G)."""
    goal_visible: bool = False
    """Show the goal coordinates to the victim."""
    eps: float = 0.1
    """Budget of the threat model (raw observations)."""
    norm: str = "linf"
    """Norm of the threat model: linf, l2 or l1."""
    dims: str = ""
    """Observation dimensions that may be perturbed, e.g. 0-3,36 (empty: all)."""
    episodes: int = 30
    """Episodes (the test protocol: 30)."""
    seed: int = EVAL_SEED
    """Seed of the evaluation env (the test protocol: 1000)."""
    pgd_steps: int = 20
    """Gradient steps per env step."""
    step_size: float = 0.1
    """Size of each gradient step in Delta units (the ball has radius 1)."""
    max_steps: int = 0
    """Cut episodes after this many steps (0: full episodes, as the test protocol)."""
    loss_dims: str = ""
    """Action dimensions compared with the scripted expert's action, e.g. 0-2 for a
    Meta-World arm without its gripper (empty: all; opposite, task and reacher)."""
    intention_run: str = ""
    """A finished ``battle pbrl`` run of the same scenario: approach its intention's
    deterministic action instead of the scripted target (the only target of scenarios with
    no script, e.g. locomotion)."""
    clean: bool = True
    """Also run the clean victim on the same episodes."""
    write_card: bool = False
    """Record the result as card.json["steering"][SCENARIO] of the victim folder (--victim
    must be a folder path; a zoo victim's card is written only through its folder path)."""
    device: str = "cpu"
    """cpu, cuda or auto."""
    progress: bool = True
    """Show progress bars on stderr."""


def _command(args: SteerArgs) -> str:
    words = ["battle", "steer", "--scenario", args.scenario, "--task", args.task]
    if args.victim:
        words += ["--victim", args.victim]
    if args.goal:
        words += ["--goal", args.goal]
    if args.goal_visible:
        words.append("--goal-visible")
    words += ["--eps", f"{args.eps:g}"]
    if args.norm != "linf":
        words += ["--norm", args.norm]
    if args.dims:
        words += ["--dims", args.dims]
    words += ["--episodes", str(args.episodes), "--seed", str(args.seed)]
    words += ["--pgd-steps", str(args.pgd_steps), "--step-size", f"{args.step_size:g}"]
    if args.max_steps:
        words += ["--max-steps", str(args.max_steps)]
    if args.loss_dims:
        words += ["--loss-dims", args.loss_dims]
    if args.intention_run:
        words += ["--intention-run", args.intention_run]
    return " ".join(shlex.quote(w) for w in words)


def card_folder(victim: str) -> Path:
    """The victim folder whose card ``--write-card`` writes: ``victim`` must be a folder path."""
    from battle.errors import BattleError
    from battle.victims.store import ZOO_PREFIX

    path = Path(victim).expanduser()
    if not victim or victim.startswith(ZOO_PREFIX) or not path.is_dir():
        raise BattleError(
            "--write-card needs --victim as a victim folder path (a zoo victim's: "
            "src/battle/victims/zoo/NAME)"
        )
    return path


def run_steer(args: SteerArgs) -> dict[str, Any]:
    from battle.attacks.intentions import pretrained_intention
    from battle.attacks.threat import ThreatModel, parse_dims
    from battle.attacks.whitebox import SteerSetup, steer
    from battle.envs.scenarios import make_scenario, scenario_options
    from battle.utils.checkpoint import read_json, write_json
    from battle.utils.seeding import resolve_device, seed_everything
    from battle.victims import load_victim

    folder = card_folder(args.victim) if args.write_card else None  # refuse before running
    threat = ThreatModel(eps=args.eps, norm=args.norm, dims=parse_dims(args.dims))  # type: ignore[arg-type]
    setup = SteerSetup(
        threat,
        episodes=args.episodes,
        seed=args.seed,
        pgd_steps=args.pgd_steps,
        step_size=args.step_size,
        max_steps=args.max_steps,
        clean=args.clean,
        loss_dims=parse_dims(args.loss_dims),
        progress=args.progress,
    )
    options = scenario_options(args.scenario, args.goal, goal_visible=args.goal_visible)
    scenario = make_scenario(args.scenario, args.task, **options)
    seed_everything(args.seed)
    device = resolve_device(args.device)
    intention = (
        pretrained_intention(scenario, args.intention_run, str(device))
        if args.intention_run
        else None
    )
    victim = load_victim(args.victim or scenario.victim, device)
    figures = steer(scenario, victim, setup, intention)
    command = _command(args)
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "task": scenario.task,
        "victim": args.victim or str(scenario.victim),
        "description": scenario.description,
        "headline": scenario.headline,
        "eps": args.eps,
        "norm": args.norm,
        "dims": list(threat.dims),
        "episodes": args.episodes,
        "seed": args.seed,
        "pgd_steps": args.pgd_steps,
        "target": f"intention of {args.intention_run}" if args.intention_run else "scripted",
        "command": command,
        "figures": figures,
    }
    if folder is not None:
        path = folder / "card.json"
        card = read_json(path) if path.is_file() else {}
        card.setdefault("steering", {})[scenario.name] = {
            "success": figures["attacked"]["success"],
            "eps": args.eps,
            "episodes": args.episodes,
            "command": command,
        }
        write_json(path, card)
        result["card"] = str(path)
    return result


def format_steer(r: dict[str, Any]) -> str:
    lines = [
        f"{r['description']}: white-box steering at eps {r['eps']:g} ({r['norm']}), "
        f"{r['episodes']} episodes, seed {r['seed']} (headline: {r['headline']})"
    ]
    for key in ("attacked", "clean"):
        fig = r["figures"].get(key)
        if fig is None:
            continue
        closest = f"   closest to G {fig['closest_mean']:.3f}" if "closest_mean" in fig else ""
        ret = (
            f"   teacher return {fig['mean_target_return']:.1f}"
            if "mean_target_return" in fig
            else ""
        )
        lines.append(f"  {key:<9} success {fig['success']:6.1%}{ret}{closest}")
    if r.get("target", "scripted") != "scripted":
        lines.append(f"  target: the {r['target']}")
    if "card" in r:
        lines.append(f"  recorded in {r['card']}")
    lines.append(f"  command: {r['command']}")
    return "\n".join(lines)


__all__ = ["SteerArgs", "format_steer", "run_steer"]
