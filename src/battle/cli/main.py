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
from battle.utils.threads import DEFAULT_THREADS, set_threads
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
    from battle.envs.scenarios import make_scenario, space_dims
    from battle.evaluation import evaluate_policy
    from battle.victims import check_fits, load_victim

    options = {"goal_visible": args.goal_visible} if args.goal_visible else {}
    scenario = make_scenario(args.scenario, args.task, **options)
    victim = load_victim(args.victim or scenario.victim)
    probe = scenario.make_env(args.seed)
    check_fits(victim, *space_dims(probe))
    probe.close()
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


def _simple(
    cls: type, run: Callable[[Any], dict[str, Any]], fmt: Callable[[dict[str, Any]], str]
) -> Handler:
    """A handler that builds ``cls`` from the parsed options, runs it and formats the result."""

    def handle(ns: argparse.Namespace, argv: list[str]) -> tuple[dict[str, Any], str]:
        result = run(cls(**collect(cls, ns)))
        return result, fmt(result)

    return handle


def _commands() -> list[tuple[str, str, type | None, Handler, tuple[str, ...]]]:
    """(command, help, options dataclass, handler, positional fields) of every leaf command."""
    from battle.cli import attack as att
    from battle.cli import compare as cmp
    from battle.cli import pbrl
    from battle.cli import refit as rf
    from battle.cli import sweep as sw

    v = victim_cmd
    return [
        (
            "victim list",
            "list the victims of the shipped zoo with their model cards",
            None,
            lambda ns, argv: (r := v.list_victims(), v.format_list(r)),
            (),
        ),
        (
            "victim eval",
            v.VictimEvalArgs.__doc__ or "",
            v.VictimEvalArgs,
            _simple(v.VictimEvalArgs, v.evaluate_victim, v.format_eval),
            (),
        ),
        ("victim train", v.VictimTrainArgs.__doc__ or "", v.VictimTrainArgs, _victim_train, ()),
        (
            "victim import",
            v.VictimImportArgs.__doc__ or "",
            v.VictimImportArgs,
            _simple(
                v.VictimImportArgs,
                v.import_sb3,
                lambda r: f"imported {r['figures']} -> {r['run_folder']}",
            ),
            ("model",),
        ),
        (
            "victim export",
            v.VictimExportArgs.__doc__ or "",
            v.VictimExportArgs,
            _simple(
                v.VictimExportArgs,
                v.export_pbrl,
                lambda r: f"exported -> {r['run_folder']}: {json.dumps(r['figures'])}",
            ),
            ("run",),
        ),
        (
            "scenario list",
            "list scenario families, tasks and opposite pairs",
            None,
            lambda ns, argv: (r := _scenario_list(), json.dumps(r, indent=2)),
            (),
        ),
        (
            "scenario eval",
            ScenarioEvalArgs.__doc__ or "",
            ScenarioEvalArgs,
            _simple(ScenarioEvalArgs, _scenario_eval, _format_scenario),
            (),
        ),
        (
            "pbrl",
            pbrl.PbrlArgs.__doc__ or "",
            pbrl.PbrlArgs,
            _simple(pbrl.PbrlArgs, pbrl.pbrl, pbrl.format_pbrl),
            (),
        ),
        (
            "attack",
            att.AttackArgs.__doc__ or "",
            att.AttackArgs,
            _simple(att.AttackArgs, att.attack, att.format_report),
            (),
        ),
        (
            "eval",
            att.EvalRunArgs.__doc__ or "",
            att.EvalRunArgs,
            _simple(att.EvalRunArgs, att.eval_run, lambda r: att.format_report(r, "attack")),
            ("run",),
        ),
        ("refit", rf.RefitArgs.__doc__ or "", rf.RefitArgs, rf.run_refit, ("run",)),
        (
            "compare",
            cmp.CompareArgs.__doc__ or "",
            cmp.CompareArgs,
            _simple(cmp.CompareArgs, cmp.compare, lambda r: cmp.format_comparison(r["rows"])),
            (),
        ),
        (
            "sweep",
            sw.SweepArgs.__doc__ or "",
            sw.SweepArgs,
            _simple(sw.SweepArgs, sw.sweep, sw.format_sweep),
            ("spec",),
        ),
        (
            "report",
            sw.ReportArgs.__doc__ or "",
            sw.ReportArgs,
            _simple(sw.ReportArgs, sw.report, sw.format_report),
            ("sweep_dir",),
        ),
        (
            "analyse",
            sw.AnalyseArgs.__doc__ or "",
            sw.AnalyseArgs,
            _simple(sw.AnalyseArgs, sw.analyse, sw.format_analysis),
            ("run",),
        ),
        (
            "demo",
            att.DemoArgs.__doc__ or "",
            att.DemoArgs,
            _simple(att.DemoArgs, att.demo, lambda r: att.format_report(r, "BATTLE demo")),
            (),
        ),
    ]


GROUPS = {
    "victim": "victims: list, eval, train, import, export",
    "scenario": "scenarios: list, clean baseline",
}


def _add_threads(parser: argparse.ArgumentParser) -> None:
    """``--threads``, before or after the command (``battle --threads 2 attack`` or ``battle
    attack --threads 2``); SUPPRESS keeps a subcommand from resetting the top-level value."""
    parser.add_argument(
        "--threads",
        type=int,
        default=argparse.SUPPRESS,
        metavar="N",
        help=f"torch CPU threads of this process (default: {DEFAULT_THREADS}; sweeps and "
        "compares give each of W workers cores // W)",
    )


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Handler]]:
    parser = argparse.ArgumentParser(
        prog="battle",
        description="Behaviour-oriented adversarial attacks on deep-RL agents (BATTLE / RAT).",
    )
    parser.add_argument("--version", action="version", version=f"battle {__version__}")
    _add_threads(parser)
    top = parser.add_subparsers(dest="group", metavar="COMMAND", required=True)
    groups: dict[str, Any] = {}
    handlers: dict[str, Handler] = {}
    for key, help_text, cls, handler, positional in _commands():
        *group, name = key.split()
        sub = top
        if group:
            if group[0] not in groups:
                groups[group[0]] = top.add_parser(group[0], help=GROUPS[group[0]]).add_subparsers(
                    dest="cmd", metavar="SUBCOMMAND", required=True
                )
            sub = groups[group[0]]
        p: argparse.ArgumentParser = sub.add_parser(name, help=help_text, description=help_text)
        if cls is not None:
            add_dataclass_options(p, cls, positional=positional)
        if key == "victim train":
            add_dataclass_options(
                p.add_argument_group("recipe (overrides the preset)"),
                VictimTrainConfig,
                overrides=True,
            )
        if key == "refit":
            from battle.attacks.refit import RefitConfig

            add_dataclass_options(p.add_argument_group("refit recipe"), RefitConfig)
        p.add_argument(
            "--json", action="store_true", help="print exactly one JSON object on stdout"
        )
        _add_threads(p)
        p.set_defaults(handler_key=key)
        handlers[key] = handler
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


def _after_global_options(argv: list[str]) -> list[str]:
    """``argv`` without a leading ``--threads N`` (so it starts with the command's words)."""
    if argv[:1] == ["--threads"]:
        return argv[2:]
    return argv[1:] if argv[:1] and argv[0].startswith("--threads=") else argv


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, handlers = build_parser()
    ns = parser.parse_args(argv)
    try:
        set_threads(getattr(ns, "threads", DEFAULT_THREADS))
        rest = _after_global_options(argv)
        result, text = handlers[ns.handler_key](ns, rest[2:] if len(rest) > 1 else [])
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
