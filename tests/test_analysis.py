"""Figure 7 analysis of a tiny BATTLE run: snapshots, weights, t-SNE, heat map, exploration."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from battle.attacks.battle import SNAPSHOTS, battle_preset, train_battle
from battle.cli.main import main
from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.report.weighting import analyse_weighting, trajectory_weights, visited_positions

SCENARIO = ("manipulation", "door-unlock")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("fig7")
    config = battle_preset("tiny")
    config = replace(config, pebble=replace(config.pebble, device="cpu"))
    scenario = make_scenario(*SCENARIO)
    train_battle(scenario, config, root / "battle")
    train_battle(scenario, replace(config, intention="none"), root / "none")
    return root / "battle", root / "none"


def test_snapshots_and_trajectory_weights(runs: tuple[Path, Path]) -> None:
    run, _ = runs
    snaps = sorted(p.name for p in (run / SNAPSHOTS).iterdir())
    assert snaps == ["step00000150", "step00000300"]  # one per in-training evaluation
    data = trajectory_weights(run, episodes=2, seed=0)
    assert len(data["weights"]) == 4 and list(data["steps"]) == [150, 150, 300, 300]
    for obs, w in zip(data["trajectories"], data["weights"], strict=True):
        assert w.shape == (len(obs),) and np.all(w > 0)
    assert visited_positions(run, data["scenario"]).shape[1] == 2


def test_analysis_writes_plots_and_table(runs: tuple[Path, Path], tmp_path: Path) -> None:
    run, none = runs
    summary = analyse_weighting(run, tmp_path, episodes=2, seed=0, compare=none)
    names = {Path(p).name for p in summary["plots"]}
    assert names == {"weights_tsne.png", "weights_heatmap.png", "exploration.png"}
    for p in summary["plots"]:
        assert Path(p).stat().st_size > 5_000  # a rendered figure, not an empty file
    assert [r["snapshot_step"] for r in summary["snapshots"]] == [150, 300]
    assert json.loads((tmp_path / "weighting.json").read_text())["episodes_per_snapshot"] == 2


def test_analyse_cli_and_errors(runs: tuple[Path, Path], tmp_path: Path) -> None:
    run, _ = runs
    code = main(["analyse", str(run), "--episodes", "2", "--out", str(tmp_path / "a"), "--json"])
    assert code == 0 and (tmp_path / "a" / "weights_tsne.png").is_file()
    with pytest.raises(BattleError, match="no adversary snapshots"):
        analyse_weighting(tmp_path, tmp_path / "b")
    with pytest.raises(BattleError, match="at least 3 trajectories"):
        analyse_weighting(run, tmp_path / "c", episodes=1)
