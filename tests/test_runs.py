"""Run folders: one process trains into a folder at a time; a resumed log drops stale lines."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from battle.attacks.battle import battle_preset, train_battle
from battle.envs import make_scenario
from battle.errors import BattleError
from battle.experiments.methods import run_one
from battle.preferences import pebble_preset, train_intention
from battle.utils.logging import MetricsLog, read_metrics, trim_after
from battle.utils.runs import LOCK_FILE, run_lock

HOLD = """
import sys, time
from pathlib import Path
from battle.utils.runs import run_lock
with run_lock(Path(sys.argv[1])):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_second_lock_on_a_folder_is_refused_until_the_first_is_released(tmp_path: Path) -> None:
    with run_lock(tmp_path / "run"):
        assert (tmp_path / "run" / LOCK_FILE).read_text() == str(os.getpid())
        with pytest.raises(BattleError, match=f"another process \\(pid {os.getpid()}\\)"):
            with run_lock(tmp_path / "run"):
                pass
    with run_lock(tmp_path / "run"):  # released
        pass


def test_training_refuses_a_folder_another_process_trains(tmp_path: Path) -> None:
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        scenario = make_scenario("opposite", "door-unlock")
        match = f"being trained by another process \\(pid {holder.pid}\\)"
        with pytest.raises(BattleError, match=match):
            train_battle(scenario, battle_preset("tiny"), run)
        with pytest.raises(BattleError, match=match):
            train_intention(scenario, pebble_preset("tiny"), run)
        with pytest.raises(BattleError, match=match):
            run_one(scenario, "random", False, 0, "tiny", run)
        assert not (run / "config.json").exists()  # refused before writing anything
    finally:
        holder.kill()
        holder.wait()
    with run_lock(run):  # the lock died with its process
        pass


def test_a_resumed_log_drops_the_lines_after_its_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "metrics.jsonl"
    with MetricsLog(path) as log:
        for step in (0, 5, 10, 15):
            log.write(step, loss=float(step))
    with path.open("a") as f:
        f.write('{"step": 20, "lo')  # the line a kill cut short
    with MetricsLog(path, resume_from=10) as log:  # the checkpoint was at step 10
        log.write(15, loss=-1.0)
    assert [(r["step"], r["loss"]) for r in read_metrics(path)] == [
        (0, 0.0),
        (5, 5.0),
        (10, 10.0),
        (15, -1.0),
    ]
    stamps = [r["time"] for r in read_metrics(path)]
    assert all(isinstance(t, float) and t > 1.7e9 for t in stamps) and stamps == sorted(stamps)
    assert trim_after(path, 15) == 0 and trim_after(path, 4) == 3
    assert [r["step"] for r in read_metrics(path)] == [0]
