"""Entry point of the ``battle`` command. ``battle COMMAND --help`` documents each command.

Start-up stays fast: only the command named on the command line has its module imported (and
with it torch); ``battle --help``, ``battle --version`` and a group's help read the commands'
one-line descriptions from their modules' source without importing them.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import json
import os
import re
import sys
from collections.abc import Callable, Iterator
from functools import cache
from typing import Any, NamedTuple

from battle import __version__
from battle.errors import BattleError
from battle.utils.parsing import plain

Handler = Callable[[argparse.Namespace, list[str]], tuple[dict[str, Any], str]]

DEFAULT_THREADS = 1
"""Torch threads of a ``battle`` process unless ``--threads`` says otherwise (the value of
:data:`battle.utils.threads.DEFAULT_THREADS`, kept here so that parsing imports no torch)."""


class Command(NamedTuple):
    """One leaf command. References are ``module:name`` strings, imported only when run."""

    key: str
    """Its words, e.g. ``victim eval``."""
    args: str
    """``module:Class`` of its options dataclass; empty: no options."""
    run: str
    """``module:function``: ``run(args) -> result`` (or ``run() -> result`` without options),
    or with ``fmt`` empty a full handler ``(namespace, argv) -> (result, text)``."""
    fmt: str = ""
    """``module:function`` turning the result into the text printed without ``--json``."""
    positional: tuple[str, ...] = ()
    """Fields taken as positional arguments."""
    help: str = ""
    """Help of a command without options (else: its dataclass's docstring)."""
    recipe: tuple[str, str, bool] | None = None
    """An extra option group: (title, ``module:Class``, options default to the preset's)."""


_CLI = "battle.cli."
COMMANDS: tuple[Command, ...] = (
    Command(
        "victim list", "", _CLI + "victim:list_victims", _CLI + "victim:format_list",
        help="list the victims of the shipped zoo with their model cards",
    ),
    Command(
        "victim eval", _CLI + "victim:VictimEvalArgs", _CLI + "victim:evaluate_victim",
        _CLI + "victim:format_eval",
    ),
    Command(
        "victim train", _CLI + "victim:VictimTrainArgs", "battle.cli.main:victim_train",
        recipe=("recipe (overrides the preset)", "battle.victims.train:VictimTrainConfig", True),
    ),
    Command(
        "victim dataset", _CLI + "dt:VictimDatasetArgs", _CLI + "dt:dataset",
        _CLI + "dt:format_dataset",
    ),
    Command(
        "victim train-dt", _CLI + "dt:VictimTrainDTArgs", _CLI + "dt:train_dt_victim",
        _CLI + "dt:format_train_dt",
    ),
    Command(
        "victim import", _CLI + "victim:VictimImportArgs", _CLI + "victim:import_sb3",
        "battle.cli.main:format_import", ("model",),
    ),
    Command(
        "victim export", _CLI + "victim:VictimExportArgs", _CLI + "victim:export_pbrl",
        "battle.cli.main:format_export", ("run",),
    ),
    Command(
        "scenario list", "", _CLI + "scenario:scenario_list", _CLI + "scenario:format_list",
        help="list scenario families, tasks and opposite pairs",
    ),
    Command(
        "scenario eval", _CLI + "scenario:ScenarioEvalArgs", _CLI + "scenario:scenario_eval",
        _CLI + "scenario:format_scenario",
    ),
    Command("pbrl", _CLI + "pbrl:PbrlArgs", _CLI + "pbrl:pbrl", _CLI + "pbrl:format_pbrl"),
    Command(
        "attack", _CLI + "attack:AttackArgs", _CLI + "attack:attack",
        _CLI + "evaluate:format_report",
    ),
    Command(
        "eval", _CLI + "evaluate:EvalRunArgs", _CLI + "evaluate:eval_run",
        "battle.cli.main:format_eval_run", ("run",),
    ),
    Command(
        "refit", _CLI + "refit:RefitArgs", _CLI + "refit:run_refit", positional=("run",),
        recipe=("refit recipe", "battle.attacks.refit:RefitConfig", False),
    ),
    Command(
        "compare", _CLI + "compare:CompareArgs", _CLI + "compare:compare",
        "battle.cli.main:format_compare",
    ),
    Command(
        "sweep", _CLI + "sweep:SweepArgs", _CLI + "sweep:sweep", _CLI + "sweep:format_sweep",
        ("spec",),
    ),
    Command(
        "report", _CLI + "sweep:ReportArgs", _CLI + "sweep:report", _CLI + "sweep:format_report",
        ("sweep_dir",),
    ),
    Command(
        "analyse", _CLI + "sweep:AnalyseArgs", _CLI + "sweep:analyse",
        _CLI + "sweep:format_analysis", ("run",),
    ),
    Command(
        "demo", _CLI + "attack:DemoArgs", _CLI + "attack:demo", "battle.cli.main:format_demo"
    ),
    Command(
        "label export", _CLI + "labels_export:LabelExportArgs", _CLI + "labels_export:export",
        _CLI + "labels_export:format_export", ("run",),
    ),
    Command(
        "label serve", _CLI + "label:LabelServeArgs", _CLI + "label:serve",
        _CLI + "label:format_serve", ("run",),
    ),
    Command(
        "label import", _CLI + "label:LabelImportArgs", _CLI + "label:import_labels",
        _CLI + "label:format_import", ("run", "labels_file"),
    ),
    Command(
        "bench", _CLI + "bench:BenchArgs", _CLI + "bench:run_bench", _CLI + "bench:format_bench"
    ),
    Command(
        "steer", _CLI + "steer:SteerArgs", _CLI + "steer:run_steer", _CLI + "steer:format_steer"
    ),
    Command(
        "robust train", _CLI + "robust:RobustTrainArgs", _CLI + "robust:robust_train",
        _CLI + "robust:format_train",
    ),
    Command(
        "robust eval", _CLI + "robust:RobustEvalArgs", _CLI + "robust:robust_eval",
        _CLI + "robust:format_eval",
    ),
    Command(
        "robust median", _CLI + "robust:RobustMedianArgs", _CLI + "robust:robust_median",
        _CLI + "robust:format_median_result",
    ),
)  # fmt: skip

GROUPS = {
    "victim": "victims: list, eval, train, dataset, train-dt, import, export",
    "scenario": "scenarios: list, clean baseline",
    "label": "preference labels: serve the labelling page of a --teacher human run, import "
    "answers to it, export a run's labels as a file --teacher file replays",
    "robust": "robust training against an attacker (ATLA), the Table 1 evaluation and its "
    "median agent over seeds",
}


def _load(ref: str) -> Any:
    """The object a ``module:name`` reference names (importing its module)."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


@cache
def _source(module: str) -> str:
    """The source of ``module``, found without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return ""
    with open(spec.origin, encoding="utf-8") as fh:
        return fh.read()


def _class_doc(module: str, name: str) -> str:
    """The docstring of class ``name`` of ``module``, read from its source (a regular
    expression: parsing every command module would cost ``--help`` a quarter of a second)."""
    found = re.search(
        rf'^class {name}\b[^\n]*:\n\s*"""(.*?)"""', _source(module), re.DOTALL | re.MULTILINE
    )
    return " ".join(found.group(1).split()) if found else ""


def command_help(command: Command) -> str:
    """The one-paragraph help of a command (its dataclass's docstring), import-free."""
    if not command.args:
        return command.help
    module, _, name = command.args.partition(":")
    return plain(_class_doc(module, name))


def _handler(command: Command) -> Handler:
    """Build the command's options dataclass from the namespace, run it and format the result."""

    def handle(ns: argparse.Namespace, argv: list[str]) -> tuple[dict[str, Any], str]:
        run = _load(command.run)
        if not command.fmt:
            result: tuple[dict[str, Any], str] = run(ns, argv)
            return result
        if command.args:
            from battle.cli.args import collect

            cls = _load(command.args)
            out = run(cls(**collect(cls, ns)))
        else:
            out = run()
        return out, _load(command.fmt)(out)

    return handle


def _add_common(parser: argparse.ArgumentParser) -> None:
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


def _fill(parser: argparse.ArgumentParser, command: Command) -> None:
    """Add the options of ``command`` to its parser (imports its module)."""
    import dataclasses

    from battle.cli.args import add_dataclass_options

    cls = _load(command.args)
    extra = {}
    if "scenario" in {f.name for f in dataclasses.fields(cls)}:
        from battle.envs.scenarios import available_scenarios

        extra["scenario"] = f"Registered: {', '.join(available_scenarios())}."
    add_dataclass_options(parser, cls, positional=command.positional, extra_help=extra)
    if command.recipe is not None:
        title, ref, overrides = command.recipe
        add_dataclass_options(parser.add_argument_group(title), _load(ref), overrides=overrides)
    parser.add_argument(
        "--json", action="store_true", help="print exactly one JSON object on stdout"
    )


def build_parser(
    command: str | None = None, full: bool = True
) -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The ``battle`` parser and the parser of each leaf command by key. Every command's
    options are added with ``full``; otherwise only those of ``command`` (the others can
    still list themselves in help)."""
    parser = argparse.ArgumentParser(
        prog="battle",
        description="Behaviour-oriented adversarial attacks on deep-RL agents (BATTLE / RAT).",
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="version", version=f"battle {__version__}")
    _add_common(parser)
    top = parser.add_subparsers(dest="group", metavar="COMMAND", required=True)
    groups: dict[str, Any] = {}
    leaves: dict[str, argparse.ArgumentParser] = {}
    for cmd in COMMANDS:
        *group, name = cmd.key.split()
        sub = top
        if group:
            if group[0] not in groups:
                groups[group[0]] = top.add_parser(
                    group[0], help=GROUPS[group[0]], allow_abbrev=False
                ).add_subparsers(dest="cmd", metavar="SUBCOMMAND", required=True)
            sub = groups[group[0]]
        text = command_help(cmd)
        p = sub.add_parser(name, help=text, description=text, allow_abbrev=False)
        if full or cmd.key == command:
            if cmd.args:
                _fill(p, cmd)
            else:
                p.add_argument("--json", action="store_true", help="print one JSON object")
        _add_common(p)
        p.set_defaults(handler_key=cmd.key)
        leaves[cmd.key] = p
    return parser, leaves


def handlers() -> dict[str, Handler]:
    """The handler of every leaf command, by key."""
    return {cmd.key: _handler(cmd) for cmd in COMMANDS}


def format_import(r: dict[str, Any]) -> str:
    return f"imported {r['figures']} -> {r['run_folder']}"


def format_export(r: dict[str, Any]) -> str:
    return f"exported -> {r['run_folder']}: {json.dumps(r['figures'])}"


def format_eval_run(r: dict[str, Any]) -> str:
    from battle.cli.evaluate import format_report

    return str(format_report(r, "attack"))


def format_demo(r: dict[str, Any]) -> str:
    from battle.cli.evaluate import format_report

    return str(format_report(r, "BATTLE demo"))


def format_compare(r: dict[str, Any]) -> str:
    from battle.experiments.methods import format_comparison

    return str(format_comparison(r["rows"]))


def victim_train(ns: argparse.Namespace, argv: list[str]) -> tuple[dict[str, Any], str]:
    from battle.cli import victim as victim_cmd
    from battle.cli.args import collect
    from battle.victims.train import VictimTrainConfig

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


def command_of(argv: list[str]) -> str | None:
    """The key of the leaf command ``argv`` names (None: none, e.g. ``--help``)."""
    words = _after_global_options(argv)[:2]
    keys = {cmd.key for cmd in COMMANDS}
    for n in (2, 1):
        key = " ".join(words[:n])
        if len(words) >= n and key in keys:
            return key
    return None


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send everything written to stdout (Python's and file descriptor 1, so C libraries'
    too, e.g. MuJoCo's warnings) to stderr until the block ends."""
    sys.stdout.flush()
    saved = None
    with contextlib.suppress(OSError):
        saved = os.dup(1)
        os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


def _end_progress() -> None:
    """End the line of any progress bar a failed run left open (its error goes below)."""
    if "battle.utils.logging" in sys.modules:  # no bar was made otherwise
        sys.modules["battle.utils.logging"].end_progress()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    key = command_of(argv)
    parser, leaves = build_parser(key, full=False)
    ns, unknown = parser.parse_known_args(argv)
    if unknown:  # the command's own usage, not the top-level one
        leaves[ns.handler_key].error(f"unrecognized arguments: {' '.join(unknown)}")
    redirect = stdout_to_stderr() if ns.json else contextlib.nullcontext()
    with redirect:  # with --json, whatever the command prints goes to stderr
        try:
            from battle.utils.threads import set_threads

            set_threads(getattr(ns, "threads", DEFAULT_THREADS))
            rest = _after_global_options(argv)
            command = next(c for c in COMMANDS if c.key == ns.handler_key)
            words = len(command.key.split())
            result, text = _handler(command)(ns, rest[words:])
        except BattleError as exc:
            _end_progress()
            print(f"battle: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            _end_progress()
            print("battle: interrupted", file=sys.stderr)
            return 130
        if ns.json:
            from battle.utils.checkpoint import versions

            text = json.dumps(
                {"command": ns.handler_key, **result, "versions": versions()}, default=str
            )
    print(text)  # stdout is the real one again
    return 0


if __name__ == "__main__":
    sys.exit(main())
