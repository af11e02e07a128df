"""Bad input to the command line: range checks of every numeric setting, a clean ``--json``
stdout, ``--goal``, no prefix matching, defaults that agree, help text and start-up time."""

import dataclasses
import json
import math
import os
import subprocess
import sys
import typing
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import battle.cli.attack as attack_cmd
from battle.agents.ppo import PPOConfig
from battle.agents.sac import SACConfig
from battle.attacks.config import BattleConfig
from battle.attacks.refit import RefitConfig
from battle.attacks.rl_config import PAADActorConfig, RLAttackConfig
from battle.attacks.threat import ThreatModel
from battle.cli.args import DEFAULT_TASK, DEFAULT_VICTIM_TASK
from battle.cli.main import COMMANDS, build_parser, main
from battle.cli.victim import victim_task
from battle.envs.metaworld import OPPOSITE
from battle.envs.scenarios import available_scenarios
from battle.errors import BattleError
from battle.preferences.pebble_config import PebbleConfig
from battle.preferences.reward_model import RewardModelConfig
from battle.preferences.teachers import TeacherConfig
from battle.victims.train import VictimTrainConfig

CONFIGS = (
    ThreatModel, BattleConfig, RLAttackConfig, PAADActorConfig, PebbleConfig,
    RewardModelConfig, TeacherConfig, SACConfig, PPOConfig, VictimTrainConfig, RefitConfig,
)  # fmt: skip


def _numeric_fields() -> list[tuple[type, str]]:
    out = []
    for cls in CONFIGS:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if hints[f.name] in (float, int, float | None, int | None):
                out.append((cls, f.name))
    return out


@pytest.mark.parametrize(
    ("cls", "name"), _numeric_fields(), ids=lambda x: getattr(x, "__name__", x)
)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_every_numeric_config_field_refuses_nan_and_inf(cls: type, name: str, value: float) -> None:
    with pytest.raises(BattleError, match=name):
        cls(**{name: value})


def _one_error_line(err: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("battle: error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize("eps", ["inf", "nan", "-inf", "0", "-0.1", "1e9"])
def test_attack_with_a_bad_eps_exits_2_with_one_line_and_writes_nothing(
    eps: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code = main(["attack", "--preset", "tiny", f"--eps={eps}", "--out", str(out), "--json"])
    stdout, err = capsys.readouterr()
    assert code == 2 and stdout == "" and not out.exists()
    _one_error_line(err)
    assert "eps must be in (0, 10] and finite, got" in err


def test_json_stdout_is_one_object_whatever_a_library_prints(
    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    def noisy() -> dict[str, Any]:
        print("a Python library's chatter")
        sys.stdout.flush()
        os.write(1, b"WARNING: Nan, Inf or huge value in CTRL (a C library's)\n")
        return {"scenarios": ["x"]}

    monkeypatch.setattr("battle.cli.scenario.scenario_list", noisy)
    assert main(["scenario", "list", "--json"]) == 0
    out, err = capfd.readouterr()
    assert json.loads(out)["scenarios"] == ["x"] and out.count("\n") == 1
    assert "chatter" in err and "CTRL" in err


# --goal


@pytest.mark.parametrize(
    ("goal", "message"),
    [
        ("5,5,5", "outside the arm's reachable box"),
        ("0.1,0.6", "--goal must be 3 finite numbers"),
        ("nan,0.6,0.2", "--goal must be 3 finite numbers"),
        ("a,b,c", "--goal must be 3 finite numbers"),
    ],
)
@pytest.mark.parametrize(
    "command",
    [["attack"], ["pbrl"], ["compare"], ["demo"], ["scenario", "eval"], ["victim", "eval"]],
)
def test_a_bad_goal_is_refused_by_every_command_with_a_scenario(
    goal: str, message: str, command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = [*command, "--goal", goal]
    if command != ["victim", "eval"]:
        argv += ["--scenario", "manipulation"]
    if command[0] != "scenario" and command[0] != "victim":
        argv += ["--preset", "tiny", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert message in err and not out.exists()


def test_goal_on_a_scenario_without_a_target_point_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["scenario", "eval", "--scenario", "opposite", "--goal", "0.3,0.6,0.2"]) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert "--goal sets the target point of manipulation" in err


def test_attack_records_the_goal_so_eval_rebuilds_the_same_target(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    argv = ["attack", "--scenario", "manipulation", "--goal", "0.3,0.6,0.2", "--preset", "tiny"]
    assert main([*argv, "--out", str(run), "--no-progress"]) == 0
    assert json.loads((run / "scenario.json").read_text())["options"]["goal"] == [0.3, 0.6, 0.2]
    from battle.attacks.saved import load_attack

    scenario, _, _ = load_attack(run)
    assert "[0.3, 0.6, 0.2]" in scenario.description
    capsys.readouterr()


# no prefix matching; the subcommand's usage


@pytest.mark.parametrize(
    "argv",
    [["attack", "--step", "-5"], ["attack", "--target", "5,5,5"], ["eval", "RUN", "--epi", "3"]],
)
def test_prefixes_of_flags_are_unknown_flags_with_the_subcommands_usage(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith(f"usage: battle {argv[0]} ") and "unrecognized arguments" in err


# defaults that agree; help text


def _default(key: str, field: str) -> Any:
    cmd = next(c for c in COMMANDS if c.key == key)
    module, _, name = cmd.args.partition(":")
    cls = getattr(__import__(module, fromlist=[name]), name)
    return {f.name: f.default for f in dataclasses.fields(cls)}[field]


def test_every_command_defaults_to_the_same_task() -> None:
    for key in ("attack", "pbrl", "compare", "scenario eval"):
        assert _default(key, "task") == DEFAULT_TASK, key
    assert VictimTrainConfig().task == DEFAULT_VICTIM_TASK == OPPOSITE[DEFAULT_TASK]


def test_victim_eval_without_task_takes_the_victim_folders_task(tmp_path: Path) -> None:
    folder = tmp_path / "v"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"task": "window-close"}))
    assert victim_task("", str(folder)) == "window-close"
    assert victim_task("door-lock", str(folder)) == "door-lock"
    assert victim_task("", "zoo:drawer-open") == "drawer-open"
    assert victim_task("", "") == DEFAULT_VICTIM_TASK
    (folder / "config.json").write_text(json.dumps({"task": None}))
    with pytest.raises(BattleError, match="records no task"):
        victim_task("", str(folder))


def test_loss_dims_take_the_same_format_in_attack_and_refit() -> None:
    parser, _ = build_parser()
    ns = parser.parse_args(["refit", "RUN", "--loss-dims", "0-2"])
    assert tuple(ns.loss_dims) == ((0, 1, 2),)
    from battle.cli.args import collect

    assert collect(RefitConfig, ns)["loss_dims"] == (0, 1, 2)
    assert collect(RefitConfig, parser.parse_args(["refit", "R", "--loss-dims", "0", "1"]))[
        "loss_dims"
    ] == (0, 1)
    args = attack_cmd.AttackArgs(loss_dims="0-2", preset="tiny")
    assert attack_cmd.build_config(args).loss_dims == (0, 1, 2)


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return capsys.readouterr().out


def test_help_is_plain_text_without_empty_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in COMMANDS:
        text = _help(capsys, *cmd.key.split())
        assert "`" not in text and "(default: )" not in text, cmd.key
    assert "`" not in _help(capsys)


def test_attack_help_lists_every_registered_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    text = " ".join(_help(capsys, "attack").split())
    assert f"Registered: {', '.join(available_scenarios())}." in text
    assert len(available_scenarios()) >= 4


def test_oracle_and_teacher_oracle_say_what_each_is(capsys: pytest.CaptureFixture[str]) -> None:
    text = " ".join(_help(capsys, "pbrl").split())
    assert "--oracle, --no-oracle The true-reward baseline" in text
    assert "oracle: the perfectly rational one" in text


# start-up


def test_help_and_version_import_no_torch() -> None:
    for flag in ("--help", "--version"):
        code = (
            "import sys; from battle.cli.main import main\n"
            f"try:\n    main([{flag!r}])\nexcept SystemExit:\n    pass\n"
            "assert 'torch' not in sys.modules, 'torch imported'\n"
        )
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


# fuzz: the numeric settings of battle attack


class _Reached(Exception):
    """Raised by the stand-in of train_battle: every check passed, training would start."""


INVALID_FLOAT = st.sampled_from([math.nan, math.inf, -math.inf, -5.0, -1e-9, 1e300, -1e300])
_INT_FLAGS = ("labels", "steps", "seed")
_FLOAT_FLAGS = ("eps", "victim_std", "target_gain", "target_tau")


def _valid(name: str, value: float) -> bool:
    """What the test expects of each setting, independently of the code's checks."""
    if not math.isfinite(value):
        return False
    if name == "eps":
        return 0 < value <= 10
    if name in _INT_FLAGS:
        return value >= 0
    if value == -1:  # "the preset's"
        return True
    return 0 <= value <= (1 if name == "target_tau" else math.inf)


DRAWS = st.one_of(
    st.tuples(
        st.sampled_from(_INT_FLAGS),
        st.one_of(st.sampled_from([-1, -(10**12), 0, 2000]), st.integers(-(10**6), 10**6)),
    ),
    st.tuples(
        st.sampled_from(_FLOAT_FLAGS),
        st.one_of(
            INVALID_FLOAT, st.sampled_from([-1.0, 0.0, 0.05, 0.5, 1.0, 2.0, 10.0]), st.floats()
        ),
    ),
)


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    derandomize=True,
)
@given(draws=st.lists(DRAWS, min_size=1, max_size=3, unique_by=lambda d: d[0]))
def test_fuzz_numeric_settings_of_attack(
    draws: list[tuple[str, float]],
    tmp_path_factory: pytest.TempPathFactory,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    def stand_in(scenario: Any, config: BattleConfig, *args: Any, **kwargs: Any) -> None:
        numbers = [v for v in dataclasses.astuple(config) if isinstance(v, float)]
        assert all(math.isfinite(v) for v in numbers)
        raise _Reached

    monkeypatch.setattr(attack_cmd, "train_battle", stand_in)
    out = tmp_path_factory.mktemp("fuzz") / "run"
    argv = ["attack", "--preset", "tiny", "--out", str(out), "--no-progress"]
    for name, value in draws:
        argv.append(f"--{name.replace('_', '-')}={value!r}")
    capsys.readouterr()
    try:
        code = main(argv)
    except _Reached:  # every check passed: only a valid draw may get here
        assert all(_valid(name, value) for name, value in draws), argv
        return
    stdout, err = capsys.readouterr()
    # an invalid draw, or a valid one the preset's schedule cannot take (e.g. 1 label, fewer
    # than one query batch): refused in one line before anything is written
    assert code == 2 and stdout == "" and not out.exists(), (argv, err)
    _one_error_line(err)


@pytest.mark.parametrize(
    "flags",
    [["--eps=10"], ["--eps=0.05", "--target-tau=1", "--victim-std=0"], ["--target-gain=-1"]],
)
def test_valid_numeric_settings_reach_training(
    flags: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def stand_in(*args: Any, **kwargs: Any) -> None:
        raise _Reached

    monkeypatch.setattr(attack_cmd, "train_battle", stand_in)
    with pytest.raises(_Reached):
        main(["attack", "--preset", "tiny", "--out", str(tmp_path / "run"), *flags])


def test_the_parsers_thread_default_is_the_libraries() -> None:
    from battle.cli import main as main_module
    from battle.utils import threads

    assert main_module.DEFAULT_THREADS == threads.DEFAULT_THREADS


def test_the_import_free_help_of_each_command_is_its_dataclass_docstring() -> None:
    from battle.cli.main import command_help
    from battle.utils.parsing import plain

    for cmd in COMMANDS:
        if cmd.args:
            module, _, name = cmd.args.partition(":")
            cls = getattr(__import__(module, fromlist=[name]), name)
            assert command_help(cmd) == plain(" ".join(cls.__doc__.split())), cmd.key


def test_eval_without_a_run_folder_says_what_it_needs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval"]) == 2
    assert "which run? battle eval RUN" in capsys.readouterr().err
    assert main(["eval", str(tmp_path)]) == 2
    assert "is not a run folder of battle attack" in capsys.readouterr().err
