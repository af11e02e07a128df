"""CLI smoke tests on tiny settings, machine-readable output and one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from battle.cli.main import main


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_documents_fields(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["victim", "eval", "--help"])
    out = capsys.readouterr().out
    assert "Episodes per evaluation" in out and "--episodes" in out


def test_unknown_task_is_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capsys, "victim", "eval", "--task", "door-smash", "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "unknown task 'door-smash'" in err and "window-close" in err


def test_invalid_value_is_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capsys, "victim", "eval", "--episodes", "0")
    assert code == 2 and "--episodes must be >= 1" in err


def test_victim_train_tiny_then_eval_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_dir = tmp_path / "v"
    code, out, err = run_cli(
        capsys,
        "victim",
        "train",
        "--preset",
        "tiny",
        "--task",
        "drawer-close",
        "--out",
        str(out_dir),
        "--no-progress",
        "--json",
    )
    assert code == 0, err
    result = json.loads(out)
    assert result["run_folder"] == str(out_dir)
    for name in ("config.json", "meta.json", "actor.safetensors", "card.json", "metrics.jsonl"):
        assert (out_dir / name).is_file(), name
    card = json.loads((out_dir / "card.json").read_text())
    assert card["task"] == "drawer-close" and "--victim" in card["eval_command"]
    assert 0.0 <= card["eval"]["own"]["success_any"] <= 1.0
    code, out, _ = run_cli(
        capsys,
        "victim",
        "eval",
        "--task",
        "drawer-close",
        "--victim",
        str(out_dir),
        "--episodes",
        "1",
        "--no-targets",
        "--no-progress",
        "--json",
    )
    assert code == 0
    figures = json.loads(out)["figures"]
    assert set(figures) == {"own"} and figures["own"]["episodes"] == 1


def test_victim_list_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, "victim", "list", "--json")
    assert code == 0
    result = json.loads(out)
    assert "versions" in result and isinstance(result["victims"], list)


def test_victim_import_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(
        capsys, "victim", "import", str(tmp_path / "none.zip"), "--out", str(tmp_path / "o")
    )
    assert code == 2 and "no such model file" in err


def test_console_script_entry_point() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "battle.cli.main", "scenario", "list", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["opposite"]["window-open"] == "window-close"


def test_pbrl_tiny_writes_plots_and_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_dir = tmp_path / "pbrl"
    code, out, err = run_cli(
        capsys,
        "pbrl",
        "--preset",
        "tiny",
        "--scenario",
        "opposite",
        "--task",
        "door-unlock",
        "--device",
        "cpu",
        "--out",
        str(out_dir),
        "--no-progress",
        "--json",
    )
    assert code == 0, err
    result = json.loads(out)
    assert 0.0 <= result["figures"]["eval/success"] <= 1.0
    assert result["summary"]["queries"] == 32
    assert (out_dir / "success.png").stat().st_size > 1000
    assert (out_dir / "reward_vs_true.png").stat().st_size > 1000
    code, _, err = run_cli(capsys, "pbrl", "--preset", "tiny", "--teacher", "grumpy")
    assert code == 2 and "unknown teacher" in err


def test_defaults_are_the_cpu_recipe_and_the_reported_test_protocol(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from battle.cli.attack import AttackArgs
    from battle.cli.evaluate import EvalRunArgs
    from battle.cli.pbrl import PbrlArgs

    assert AttackArgs().preset == PbrlArgs().preset == "cpu"
    assert (EvalRunArgs().episodes, EvalRunArgs().seed) == (30, 1000)
    code, _, err = run_cli(capsys, "pbrl", "--preset", "long")
    assert code == 2 and err.strip().endswith("preset 'long' is now called 'cpu'")
