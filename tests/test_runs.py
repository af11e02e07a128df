"""Run folders: one process trains into a folder at a time."""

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
