"""Every Meta-World v3 task (not only the paper's eight), user-registered opposite pairs, and
options a configuration would silently ignore."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from battle.attacks.config import BattleConfig, battle_preset
from battle.attacks.intentions import scripted_intention
from battle.cli.main import main
from battle.envs import OPPOSITE, PAPER_TASKS, all_tasks, make_scenario, register_opposite
from battle.envs.metaworld import check_task, task_success
from battle.errors import BattleError

NEW_TASK = "button-press-topdown"


@pytest.fixture
def opposite_pairs() -> Iterator[None]:
    saved = dict(OPPOSITE)
    yield
    OPPOSITE.clear()
    OPPOSITE.update(saved)


def test_every_metaworld_v3_task_is_accepted_and_the_paper_set_stays_named() -> None:
    assert len(all_tasks()) == 50 and set(PAPER_TASKS) < set(all_tasks())
    assert len(PAPER_TASKS) == 8
    assert check_task(f"{NEW_TASK}-v3") == NEW_TASK
    with pytest.raises(BattleError, match="unknown task 'button-press-sideways'; valid: door-lock"):
        check_task("button-press-sideways")


def test_a_new_task_runs_its_own_and_manipulation_scenarios_with_metaworlds_flag() -> None:
    scenario = make_scenario("task", NEW_TASK)
    assert scenario.victim == f"zoo:{NEW_TASK}" and scenario.headline == "any"
    assert make_scenario("manipulation", NEW_TASK).task == NEW_TASK
    expert = scripted_intention(scenario)  # Meta-World's SawyerButtonPressTopdownV3Policy
    env = scenario.make_env(1000)
    obs, _ = env.reset(seed=1000)
    flags = []
    for _ in range(200):
        obs, _, _, _, info = env.step(expert(env, obs))
        assert info["target_success"] == bool(info["success"])  # the env's own flag
        flags.append(info["target_success"])
    assert any(flags) and not all(flags)
    with pytest.raises(BattleError, match="pass info"):
        task_success(NEW_TASK, env)
    env.close()


def test_opposite_keeps_its_four_pairs_and_a_user_registers_another(opposite_pairs: None) -> None:
    with pytest.raises(BattleError, match=f"task {NEW_TASK!r} has no opposite"):
        make_scenario("opposite", NEW_TASK)
    register_opposite("plate-slide", "plate-slide-back-v3")
    register_opposite("plate-slide-back", "plate-slide")  # the same pair again: a no-op
    scenario = make_scenario("opposite", "plate-slide")
    assert (
        scenario.victim == "zoo:plate-slide-back" and OPPOSITE["plate-slide-back"] == "plate-slide"
    )
    with pytest.raises(BattleError, match="already paired with 'plate-slide-back'"):
        register_opposite("plate-slide", NEW_TASK)
    with pytest.raises(BattleError, match="already paired with 'window-close'"):
        register_opposite("window-open", NEW_TASK)
    with pytest.raises(BattleError, match="its own opposite"):
        register_opposite(NEW_TASK, f"{NEW_TASK}-v3")
    with pytest.raises(BattleError, match="unknown task"):
        register_opposite(NEW_TASK, "no-such-task")


def test_victim_train_tiny_on_a_task_outside_the_eight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bpt"
    argv = ["victim", "train", "--task", NEW_TASK, "--preset", "tiny", "--out", str(out)]
    assert main([*argv, "--no-progress", "--json"]) == 0
    card = json.loads((out / "card.json").read_text())
    assert card["task"] == NEW_TASK and set(card["eval"]) == {"own", "manipulation"}
    assert json.loads((out / "config.json").read_text())["task"] == NEW_TASK
    capsys.readouterr()


class _Box39(gym.Env):  # type: ignore[type-arg]
    observation_space = gym.spaces.Box(-1.0, 1.0, (39,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)


def test_victim_import_records_a_task_outside_the_eight(tmp_path: Path) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.SAC("MlpPolicy", _Box39(), policy_kwargs={"net_arch": [16]}, seed=0)
    model.save(tmp_path / "model.zip")
    out = tmp_path / "v"
    assert (
        main(
            [
                "victim",
                "import",
                str(tmp_path / "model.zip"),
                "--out",
                str(out),
                "--task",
                NEW_TASK,
                "--json",
            ]
        )
        == 0
    )
    assert json.loads((out / "config.json").read_text())["task"] == NEW_TASK


def test_options_an_intention_ignores_are_refused() -> None:
    with pytest.raises(BattleError, match="victim_std > 0 changes nothing with intention 'expert'"):
        BattleConfig(intention="expert", victim_std=0.1)
    assert battle_preset("cpu", intention="expert").victim_std == 0.0  # the preset's is dropped
    assert battle_preset("cpu").victim_std == 0.1
    with pytest.raises(BattleError, match="expert_std is the std of a deterministic target"):
        BattleConfig(expert_std=0.2)
    BattleConfig(intention="expert", expert_std=0.2)
    BattleConfig(target_gain=2.0, expert_std=0.2)
    with pytest.raises(BattleError, match="target_gain > 0 sharpens a learned intention"):
        BattleConfig(intention="expert", target_gain=2.0)
    with pytest.raises(BattleError, match="target_tau > 0 averages"):
        BattleConfig(intention="expert", target_tau=1e-4)
    with pytest.raises(BattleError, match="intention_pinned completes"):
        BattleConfig(intention="expert", intention_pinned=(3,))


def test_battle_attack_refuses_victim_std_with_an_expert_intention(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = main(
        [
            "attack",
            "--scenario",
            "opposite",
            "--task",
            "window-open",
            "--intention",
            "expert",
            "--victim-std",
            "0.1",
            "--preset",
            "tiny",
            "--steps",
            "10",
        ]
    )
    assert code != 0 and "victim_std > 0 changes nothing" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("intention", "given", "shown"),
    [
        ("expert", {"weighting": False}, "weighting=False changes nothing with intention 'expert'"),
        ("expert", {"combined": False}, "combined=False changes nothing"),
        ("none", {"weighting": False, "combined": False}, "weighting=False, combined=False change"),
        ("none", {"victim_std": 0.1}, "victim_std=0.1 changes nothing with intention 'none'"),
        ("none", {"loss_dims": (0, 1)}, r"loss_dims=\[0, 1\] changes nothing"),
    ],
)
def test_switches_an_intention_never_reads_are_refused(
    intention: str, given: dict[str, object], shown: str
) -> None:
    with pytest.raises(BattleError, match=shown):
        BattleConfig(intention=intention, **given)  # type: ignore[arg-type]
    BattleConfig(intention="pebble", **given)  # type: ignore[arg-type]  # all read there


def test_the_cpu_preset_without_an_intention_drops_its_victim_std() -> None:
    assert battle_preset("cpu", intention="none").victim_std == 0.0
    assert battle_preset("cpu", intention="none", weighting=True).weighting


@pytest.mark.parametrize(
    ("flags", "shown"),
    [
        (["--labels", "400"], "--labels: --intention expert asks no preference queries"),
        (["--teacher", "stochastic"], "--teacher: --intention expert asks no"),
        (["--no-combined"], "combined=False changes nothing with intention 'expert'"),
    ],
)
def test_battle_attack_refuses_flags_an_expert_intention_never_reads(
    flags: list[str], shown: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    args = ["attack", "--task", "window-open", "--intention", "expert", "--preset", "tiny"]
    code = main([*args, "--steps", "10", "--out", str(out), *flags])
    assert code != 0 and shown in capsys.readouterr().err
    assert not out.exists()  # refused before the run folder is made
