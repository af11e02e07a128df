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


OLD_CONFIGS = Path(__file__).parent / "data" / "schema_v1"
"""``config.json`` files of committed run folders written before ``schema_version`` existed
(copied from benchmarks/: the run folder's name, ``-onpolicy`` a refit folder inside it,
``pbrl-`` a ``battle pbrl`` run), each holding keys version 2 retired."""


@pytest.mark.parametrize(
    ("name", "retired"),
    [
        ("lnv-faucet-close-seed4", {"critic_weight": 0.0}),
        ("follow-faucet-close-seed22", {"intention_follow": 0.003}),
        ("late1000-faucet-close-seed3", {"pebble.late_labels": 1000}),
        ("init-victim-faucet-close-60k-seed12", {"intention_init": "victim"}),
        ("pre-wc-vstd0.1-cw300-s1", {"critic_weight": 300.0}),
    ],
)
def test_old_battle_run_configs_load_without_their_retired_keys(
    name: str, retired: dict[str, object]
) -> None:
    import json

    from battle.attacks.config import BattleConfig
    from battle.utils.checkpoint import RETIRED_IN_V2, config_from_dict, config_to_dict

    data = json.loads((OLD_CONFIGS / f"{name}.json").read_text())
    assert "schema_version" not in data
    for path, value in retired.items():  # the file holds the retired option...
        *parents, key = path.split(".")
        assert (data[parents[0]] if parents else data)[key] == value
    config = config_from_dict(BattleConfig, data, name)  # ...which loading drops
    loaded = config_to_dict(config)
    assert not set(loaded) & set(RETIRED_IN_V2["BattleConfig"])
    assert not set(loaded["pebble"]) & set(RETIRED_IN_V2["PebbleConfig"])
    kept = {k: v for k, v in data.items() if k not in RETIRED_IN_V2["BattleConfig"]}
    assert json.loads(json.dumps({k: loaded[k] for k in kept if k != "pebble"})) == {
        k: v for k, v in kept.items() if k != "pebble"
    }  # every other field as written
    assert config.pebble.total_steps == data["pebble"]["total_steps"]


def test_the_cpu_preset_rebuilds_the_committed_run_it_was_chosen_on() -> None:
    import json

    from battle.attacks.config import BattleConfig
    from battle.utils.checkpoint import config_from_dict

    data = json.loads((OLD_CONFIGS / "lnv-faucet-close-seed4.json").read_text())
    config = config_from_dict(BattleConfig, data)
    pebble = pebble_preset("cpu", seed=4, device="cpu")
    assert config == battle_preset("cpu", pebble=pebble)


def test_old_refit_and_pbrl_configs_load_without_their_retired_keys() -> None:
    import json

    from battle.attacks.refit import RefitConfig
    from battle.preferences import PebbleConfig
    from battle.utils.checkpoint import config_from_dict

    data = json.loads((OLD_CONFIGS / "t120-faucet-close-seed16-onpolicy.json").read_text())
    assert data["intention"] == "target" and data["rollout_steps"] == 30_000
    refit = config_from_dict(RefitConfig, data)
    assert (refit.snapshot, refit.states_until, refit.steps) == (120_000, 120_000, 10_000)
    data = json.loads(
        (OLD_CONFIGS / "pbrl-opposite-faucet-close-oracle-150k-seed1.json").read_text()
    )
    pbrl = config_from_dict(PebbleConfig, data)
    assert pbrl.oracle and pbrl.total_steps == data["total_steps"] == 150_000


def test_configs_are_written_with_a_schema_version_and_a_newer_one_is_refused(
    tmp_path: Path,
) -> None:
    import json

    from battle.attacks.config import BattleConfig
    from battle.utils.checkpoint import SCHEMA_VERSION, config_from_dict, config_to_dict

    run, scenario = tmp_path / "run", make_scenario("opposite", "door-unlock")
    config = battle_preset("tiny", pebble=pebble_preset("tiny", device="cpu"))
    train_battle(scenario, config, run)
    written = json.loads((run / "config.json").read_text())
    assert written["schema_version"] == SCHEMA_VERSION == 2
    assert config_from_dict(BattleConfig, written) == config
    # the same folder as an older battle wrote it: no version, the retired keys; it resumes
    old = {k: v for k, v in written.items() if k != "schema_version"}
    old["critic_weight"], old["pebble"] = 0.0, {**old["pebble"], "late_labels": 0}
    (run / "config.json").write_text(json.dumps(old))
    train_battle(scenario, config, run)
    assert json.loads((run / "config.json").read_text()) == written  # rewritten at version 2
    with pytest.raises(BattleError, match="schema_version 3 is not one this battle reads"):
        config_from_dict(BattleConfig, {**config_to_dict(config), "schema_version": 3})
    with pytest.raises(BattleError, match="unknown key"):  # a version-2 file keeps no retired key
        config_from_dict(BattleConfig, {**written, "critic_weight": 0.0})
