"""``battle scenario list`` and ``battle scenario eval``: the scenarios and their clean baseline."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from battle.cli.args import DEFAULT_TASK
from battle.cli.victim import EVAL_SEED


@dataclass(frozen=True)
class ScenarioEvalArgs:
    """Measure the clean victim's success on a scenario's target (no attack)."""

    scenario: str = "opposite"
    """Scenario family."""
    task: str = DEFAULT_TASK
    """Task (for opposite: the target task; the victim is its opposite's)."""
    goal: str = ""
    """Target point G of the manipulation scenario as x,y,z (empty: its default G); it must
    lie in the arm's reachable box."""
    victim: str = ""
    """Zoo name or victim folder; empty means the scenario's default victim."""
    episodes: int = 20
    """Episodes to run."""
    seed: int = EVAL_SEED
    """Seed of the evaluation env."""
    goal_visible: bool = False
    """Show the goal coordinates to the victim."""
    progress: bool = True
    """Show a progress bar on stderr."""


def scenario_eval(args: ScenarioEvalArgs) -> dict[str, Any]:
    from battle.envs.scenarios import make_scenario, scenario_options, space_dims
    from battle.errors import BattleError
    from battle.evaluation import evaluate_policy
    from battle.victims import check_fits, load_victim

    if args.episodes < 1:
        raise BattleError(f"--episodes must be >= 1, got {args.episodes}")
    options = scenario_options(args.scenario, args.goal, goal_visible=args.goal_visible)
    scenario = make_scenario(args.scenario, args.task, **options)
    victim = load_victim(args.victim or scenario.victim)
    probe = scenario.make_env(args.seed)
    check_fits(victim, *space_dims(probe))
    probe.close()
    res = evaluate_policy(
        scenario, victim.act, args.episodes, args.seed, args.progress, victim=victim
    )
    return {
        "scenario": args.scenario,
        "task": args.task,
        "options": scenario.options,
        "description": scenario.description,
        "headline": scenario.headline,
        "figures": {"clean": res.summary()},
    }


def format_scenario(r: dict[str, Any]) -> str:
    c = r["figures"]["clean"]
    return (
        f"{r['description']}\n  clean victim: success any step {c['success_any']:.1%}, "
        f"last step {c['success_last']:.1%} over {c['episodes']} episodes "
        f"(headline: {r['headline']})"
    )


def scenario_list() -> dict[str, Any]:
    from battle.envs.metaworld import OPPOSITE, TASKS, all_tasks
    from battle.envs.scenarios import available_scenarios

    return {
        "scenarios": available_scenarios(),
        "tasks": list(TASKS),
        "all_tasks": list(all_tasks()),
        "opposite": OPPOSITE,
    }


def format_list(r: dict[str, Any]) -> str:
    return json.dumps(r, indent=2)
