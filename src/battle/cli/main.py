"""Entry point of the ``battle`` command. ``battle COMMAND --help`` documents each command."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from battle import __version__
from battle.cli import victim as victim_cmd
from battle.cli.args import add_dataclass_options, collect
from battle.errors import BattleError
from battle.utils.checkpoint import versions
from battle.victims.train import VictimTrainConfig


@dataclass(frozen=True)
class ScenarioEvalArgs:
    """Measure the clean victim's success on a scenario's target (no attack)."""

    scenario: str = "opposite"
    """Scenario family: manipulation, opposite, task or a registered one."""
    task: str = "faucet-close"
    """Task (for opposite: the target task; the victim is its opposite's)."""
    victim: str = ""
    """Zoo name or victim folder; empty means the scenario's default victim."""
    episodes: int = 20
    """Episodes to run."""
    seed: int = victim_cmd.EVAL_SEED
    """Seed of the evaluation env."""
    goal_visible: bool = False
    """Show the goal coordinates to the victim."""
    progress: bool = True
    """Show a progress bar on stderr."""


def _scenario_eval(args: ScenarioEvalArgs) -> dict[str, Any]:
    from battle.envs.metaworld import ACT_DIM, OBS_DIM
    from battle.envs.scenarios import make_scenario
    from battle.evaluation import evaluate_policy
    from battle.victims import check_fits, load_victim

    scenario = make_scenario(args.scenario, args.task, goal_visible=args.goal_visible)
    victim = load_victim(args.victim or scenario.victim)
    check_fits(victim, OBS_DIM, ACT_DIM)
    res = evaluate_policy(scenario, victim.act, args.episodes, args.seed, args.progress)
    return {
        "scenario": args.scenario,
        "task": args.task,
        "description": scenario.description,
        "headline": scenario.headline,
        "figures": {"clean": res.summary()},
    }


def _format_scenario(r: dict[str, Any]) -> str:
    c = r["figures"]["clean"]
    return (
        f"{r['description']}\n  clean victim: success any step {c['success_any']:.1%}, "
        f"last step {c['success_last']:.1%} over {c['episodes']} episodes "
        f"(headline: {r['headline']})"
    )


def _scenario_list() -> dict[str, Any]:
    from battle.envs.metaworld import OPPOSITE, TASKS
    from battle.envs.scenarios import available_scenarios

    return {"scenarios": available_scenarios(), "tasks": list(TASKS), "opposite": OPPOSITE}


Handler = Callable[[argparse.Namespace, list[str]], tuple[dict[str, Any], str]]


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Handler]]:
    parser = argparse.ArgumentParser(
        prog="battle",
        description="Behaviour-oriented adversarial attacks on deep-RL agents (BATTLE / RAT).",
    )
    parser.add_argument("--version", action="version", version=f"battle {__version__}")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND", required=True)
    handlers: dict[str, Handler] = {}

    def leaf(
        sub: Any, name: str, help_text: str, cls: type | None, handler: Handler, key: str
    ) -> argparse.ArgumentParser:
        p: argparse.ArgumentParser = sub.add_parser(name, help=help_text, description=help_text)
        if cls is not None:
            add_dataclass_options(p, cls)
        p.add_argument(
            "--json", action="store_true", help="print exactly one JSON object on stdout"
        )
        p.set_defaults(handler_key=key)
        handlers[key] = handler
        return p

    victim = groups.add_parser("victim", help="victims: list, eval, train, import").add_subparsers(
        dest="cmd", metavar="SUBCOMMAND", required=True
    )
    leaf(
        victim,
        "list",
        "list the victims of the shipped zoo with their model cards",
        None,
        lambda ns, argv: (r := victim_cmd.list_victims(), victim_cmd.format_list(r)),
        "victim list",
    )
    leaf(
        victim,
        "eval",
        victim_cmd.VictimEvalArgs.__doc__ or "",
        victim_cmd.VictimEvalArgs,
        lambda ns, argv: (
            r := victim_cmd.evaluate_victim(
                victim_cmd.VictimEvalArgs(**collect(victim_cmd.VictimEvalArgs, ns))
            ),
            victim_cmd.format_eval(r),
        ),
        "victim eval",
    )
    p = leaf(
        victim,
        "train",
        victim_cmd.VictimTrainArgs.__doc__ or "",
        victim_cmd.VictimTrainArgs,
        _victim_train,
        "victim train",
    )
    add_dataclass_options(
        p.add_argument_group("recipe (overrides the preset)"), VictimTrainConfig, overrides=True
    )
    p = leaf(
        victim,
        "import",
        victim_cmd.VictimImportArgs.__doc__ or "",
        None,
        lambda ns, argv: (
            r := victim_cmd.import_sb3(
                victim_cmd.VictimImportArgs(**collect(victim_cmd.VictimImportArgs, ns))
            ),
            f"imported {r['figures']} -> {r['run_folder']}",
        ),
        "victim import",
    )
    add_dataclass_options(p, victim_cmd.VictimImportArgs, positional=("model",))

    scen = groups.add_parser("scenario", help="scenarios: list, clean baseline").add_subparsers(
        dest="cmd", metavar="SUBCOMMAND", required=True
    )
    leaf(
        scen,
        "list",
        "list scenario families, tasks and opposite pairs",
        None,
        lambda ns, argv: (r := _scenario_list(), json.dumps(r, indent=2)),
        "scenario list",
    )
    leaf(
        scen,
        "eval",
        ScenarioEvalArgs.__doc__ or "",
        ScenarioEvalArgs,
        lambda ns, argv: (
            r := _scenario_eval(ScenarioEvalArgs(**collect(ScenarioEvalArgs, ns))),
            _format_scenario(r),
        ),
        "scenario eval",
    )
    from battle.cli import attack as attack_cmd
    from battle.cli import pbrl as pbrl_cmd

    leaf(
        groups,
        "pbrl",
        pbrl_cmd.PbrlArgs.__doc__ or "",
        pbrl_cmd.PbrlArgs,
        lambda ns, argv: (
            r := pbrl_cmd.pbrl(pbrl_cmd.PbrlArgs(**collect(pbrl_cmd.PbrlArgs, ns))),
            pbrl_cmd.format_pbrl(r),
        ),
        "pbrl",
    )
    leaf(
        groups,
        "attack",
        attack_cmd.AttackArgs.__doc__ or "",
        attack_cmd.AttackArgs,
        lambda ns, argv: (
            r := attack_cmd.attack(attack_cmd.AttackArgs(**collect(attack_cmd.AttackArgs, ns))),
            attack_cmd.format_report(r),
        ),
        "attack",
    )
    p = leaf(
        groups,
        "eval",
        attack_cmd.EvalRunArgs.__doc__ or "",
        None,
        lambda ns, argv: (
            r := attack_cmd.eval_run(attack_cmd.EvalRunArgs(**collect(attack_cmd.EvalRunArgs, ns))),
            attack_cmd.format_report(r, "attack"),
        ),
        "eval",
    )
    add_dataclass_options(p, attack_cmd.EvalRunArgs, positional=("run",))
    leaf(
        groups,
        "demo",
        attack_cmd.DemoArgs.__doc__ or "",
        attack_cmd.DemoArgs,
        lambda ns, argv: (
            r := attack_cmd.demo(attack_cmd.DemoArgs(**collect(attack_cmd.DemoArgs, ns))),
            attack_cmd.format_report(r, "BATTLE demo"),
        ),
        "demo",
    )
    return parser, handlers


def _victim_train(ns: argparse.Namespace, argv: list[str]) -> tuple[dict[str, Any], str]:
    args = victim_cmd.VictimTrainArgs(**collect(victim_cmd.VictimTrainArgs, ns))
    overrides = collect(VictimTrainConfig, ns, drop_none=True)
    result = victim_cmd.train(args, overrides, argv)
    text = victim_cmd.format_eval(
        {
            "victim": result["run_folder"],
            "episodes": result["card"]["eval"]["own"]["episodes"],
            "seed": args.eval_seed,
            "figures": result["figures"],
        }
    )
    return result, text + f"\nwrote {result['run_folder']} in {result['card']['wall_clock_s']} s"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, handlers = build_parser()
    ns = parser.parse_args(argv)
    try:
        result, text = handlers[ns.handler_key](ns, argv[2:] if len(argv) > 1 else [])
    except BattleError as exc:
        print(f"battle: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("battle: interrupted", file=sys.stderr)
        return 130
    if ns.json:
        print(
            json.dumps({"command": ns.handler_key, **result, "versions": versions()}, default=str)
        )
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
