"""Table 1 over seeds: the median agent (maths, errors, the CLI on written evaluations)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from battle.cli.main import main
from battle.errors import BattleError
from battle.robust.evaluate import format_table
from battle.robust.median import format_median, median_index, median_table

COMMITTED = Path(__file__).resolve().parents[1] / "benchmarks/robust/table1-cpu/faucet-open-seed0"


def test_median_index_golden() -> None:
    assert median_index([3.0]) == 0
    assert median_index([5.0, 1.0, 3.0]) == 2
    assert median_index([4.0, 1.0, 3.0, 2.0]) == 3  # even: the lower middle one (2.0)
    assert median_index([2.0, 2.0, 2.0]) == 1  # ties by position
    with pytest.raises(ValueError, match="no values"):
        median_index([])


def _result(worsts: dict[str, float], task: str = "faucet-open") -> dict[str, Any]:
    rows = []
    for model, worst in worsts.items():
        cell = {"reward_mean": worst, "reward_std": 1.0, "success": 0.0, "target_success": 0.5}
        none = {**cell, "reward_mean": 4000.0}
        rows.append(
            {
                "task": task,
                "model": model,
                "agent": model,
                "cells": {"battle": cell, "none": none},
                "average": worst,
                "worst": worst,
                "worst_attack": "battle",
                "worst_target_success": 0.5,
                "clean": 4000.0,
                "paper": None,
                "paper_average": None,
            }
        )
    return {"config": {"task": task, "methods": ["battle"]}, "rows": rows}


def test_each_model_gets_the_row_of_its_median_seed() -> None:
    seeds = [
        _result({"vanilla": 100, "BATTLE-ATLA": 900}),
        _result({"vanilla": 300, "BATTLE-ATLA": 700}),
        _result({"vanilla": 200, "BATTLE-ATLA": 500}),
    ]
    table = median_table(seeds, ["s0", "s1", "s2"])
    picked = {
        row["model"]: (row["worst"], row["source"], row["median_of"]) for row in table["rows"]
    }
    assert picked == {
        "vanilla": (200, "s2", [100, 300, 200]),
        "BATTLE-ATLA": (700, "s1", [900, 700, 500]),
    }
    text = format_median(table)
    assert "Median agent of 3 evaluations" in text and "| vanilla | s2 | 100, 300, 200 |" in text


def test_other_tasks_attacks_or_models_are_refused() -> None:
    base = _result({"vanilla": 1})
    with pytest.raises(BattleError, match="evaluates door-lock, not faucet-open"):
        median_table([base, _result({"vanilla": 1}, task="door-lock")], ["a", "b"])
    other = _result({"vanilla": 1})
    other["config"]["methods"] = ["pa-ad"]
    with pytest.raises(BattleError, match="has the attacks"):
        median_table([base, other], ["a", "b"])
    with pytest.raises(BattleError, match="other models than a"):
        median_table([base, _result({"SARL-ATLA": 1})], ["a", "b"])
    with pytest.raises(BattleError, match="one source per evaluation"):
        median_table([base], [])


def test_cli_on_the_committed_evaluation_keeps_its_rows(tmp_path: Path) -> None:
    committed = json.loads((COMMITTED / "eval" / "robust_eval.json").read_text())
    assert (
        main(["robust", "median", "--evals", str(COMMITTED / "eval"), "--out", str(tmp_path)]) == 0
    )
    written = json.loads((tmp_path / "robust_median.json").read_text())
    assert [r["worst"] for r in written["rows"]] == [r["worst"] for r in committed["rows"]]
    assert format_table(committed) in (tmp_path / "table1-median.md").read_text()


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robust", "median", "--evals", str(tmp_path), "--out", str(tmp_path)]) != 0
    assert "has no robust_eval.json" in capsys.readouterr().err
    assert main(["robust", "median", "--evals", str(COMMITTED / "eval")]) != 0
    assert "give --out" in capsys.readouterr().err


def test_the_target_column_is_blank_where_the_env_starts_in_the_target_state() -> None:
    door = format_table(_result({"vanilla": 100}, task="door-lock")).splitlines()
    faucet = format_table(_result({"vanilla": 100}, task="faucet-open")).splitlines()
    assert door[-1] == "| door-lock | vanilla | - (0%) | - (0%) |"
    assert faucet[-1] == "| faucet-open | vanilla | 50% (0%) | 50% (0%) |"
    assert "for door-lock: the agent's env starts" in "\n".join(door)
    assert "env starts" not in "\n".join(faucet)
