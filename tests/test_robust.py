"""Robust training (ATLA alternation of a SAC agent and an attacker) and the Table 1
evaluation, on the tiny presets; the bad-input errors."""

import contextlib
import io
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from safetensors.torch import load_file

from battle.attacks.registry import RunSettings
from battle.cli.main import main
from battle.errors import BattleError
from battle.robust.atla import RobustRun, round_dir, train_robust
from battle.robust.attackers import (
    attack_config,
    attack_scenario,
    ensure_intention,
    train_attacker,
)
from battle.robust.config import PAPER_TABLE1, eval_preset, robust_preset, table1_commands
from battle.robust.evaluate import evaluate_robust, format_table, resolve_agent, run_cell
from battle.utils.checkpoint import read_json
from battle.utils.logging import read_metrics
from battle.victims import load_victim

TASK = "door-lock"  # the attacks aim at door-unlock
CONFIG = robust_preset("tiny", task=TASK, attacker="battle")


@pytest.fixture(scope="module")
def battle_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    """A tiny BATTLE-ATLA run (2 rounds) killed in round 2's agent phase, then resumed by the
    same command line."""
    out = tmp_path_factory.mktemp("robust") / "run"
    original = RobustRun.agent_phase

    def dies_in_round_2(self: RobustRun, r: int, log: Any) -> dict[str, Any]:
        if r == 2:
            raise KeyboardInterrupt
        return original(self, r, log)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(RobustRun, "agent_phase", dies_in_round_2)
        with pytest.raises(KeyboardInterrupt):
            train_robust(CONFIG, out)
    state = read_json(out / "checkpoint" / "state.json")
    assert state["phases_done"] == 2 and state["agent_step"] == CONFIG.agent_steps
    assert (round_dir(out, 1) / "attacker" / "result.json").is_file()
    assert not (out / "agent").exists()  # the final agent comes only at the end
    argv = ["robust", "train", "--preset", "tiny", "--task", TASK, "--out", str(out)]
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        assert main([*argv, "--no-progress"]) == 0  # resumes at round 2's agent phase
    return out, read_json(out / "summary.json"), printed.getvalue()


def test_alternating_run_resumes_after_a_kill(battle_run: tuple[Path, dict[str, Any], str]) -> None:
    out, summary, text = battle_run
    config = CONFIG
    assert "BATTLE-ATLA on door-lock (attacks aim at door-unlock)" in text
    assert "round 2 agent: " in text and f"{out / 'agent'}" in text
    assert [(p["phase"], p["round"]) for p in summary["phases"]] == [
        ("agent", 1),
        ("attacker", 1),
        ("agent", 2),
    ]
    assert summary["model"] == "BATTLE-ATLA" and summary["target_task"] == "door-unlock"
    assert summary["agent_steps"] == config.rounds * config.agent_steps
    agent1, agent2 = summary["phases"][0], summary["phases"][2]
    assert agent1["attacked_share"] == 0.0 and agent2["attacked_share"] == 1.0  # attack_prob 1
    # the attacker was trained against round 1's frozen agent (recorded as its victim)
    held = read_json(round_dir(out, 1) / "attacker" / "scenario.json")
    assert held["name"] == "opposite" and held["task"] == "door-unlock"
    assert Path(held["victim"]).resolve() == (round_dir(out, 1) / "agent").resolve()
    # its intention was learned once, in the run folder, and is reused as a pretrained one
    attacker = read_json(round_dir(out, 1) / "attacker" / "config.json")
    assert attacker["intention"] == "pretrained"
    assert Path(attacker["intention_run"]) == out / "intention" == Path(summary["intention_run"])
    assert (out / "intention" / "summary.json").is_file()
    settings = RunSettings(seed=config.seed, steps=config.intention_steps)
    folder = out / "intention"  # reused as it is; one of another config is refused
    assert ensure_intention(attack_scenario(TASK), "tiny", settings, "", folder) == folder
    with pytest.raises(BattleError, match="holds a finished intention run of another config"):
        ensure_intention(attack_scenario(TASK), "tiny", replace(settings, steps=140), "", folder)
    # the replay holds what the agent saw: the goal dims (hidden, so 0 when clean) carry the
    # perturbation in round 2 only (demonstrations, then round 1, then round 2, oldest first)
    obs = load_file(str(out / "checkpoint" / "replay.safetensors"))["obs"].numpy()
    assert len(obs) == 100 + 2 * config.agent_steps
    assert np.abs(obs[: -config.agent_steps, 36:39]).max() == 0.0
    assert np.abs(obs[-config.agent_steps :, 36:39]).max() > 0.0
    # the log holds each agent step once, although round 2 ran after a restart
    steps = [r["step"] for r in read_metrics(out / "metrics.jsonl") if "train/round" in r]
    assert steps == sorted(set(steps))
    # the final agent is a victim folder, different from round 1's
    agent = load_victim(out / "agent")
    x = np.zeros((1, 39), dtype=np.float32)
    assert agent.act(x).shape == (1, 4)
    assert not np.allclose(agent.act(x), load_victim(round_dir(out, 1) / "agent").act(x))
    assert read_json(out / "config.json")["schema_version"] == 2
    # again: nothing left to do; another config: refused
    assert train_robust(config, out)["phases"] == summary["phases"]
    with pytest.raises(BattleError, match="cannot resume"):
        train_robust(replace(config, attack_prob=0.5), out)


def test_eval_trains_fresh_attacks_and_writes_the_table(
    battle_run: tuple[Path, dict[str, Any], str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run, _, _ = battle_run
    agents = f"{run},{TASK}"  # the robust agent and the zoo's vanilla one
    argv = ["robust", "eval", "--preset", "tiny", "--task", TASK, "--agents", agents]
    code = main([*argv, "--methods", "pa-ad,sa-rl", "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    result = read_json(tmp_path / "robust_eval.json")
    rows = {row["model"]: row for row in result["rows"]}
    assert list(rows) == ["BATTLE-ATLA", "vanilla"]
    for model, row in rows.items():
        cells = row["cells"]
        assert set(cells) == {"none", "pa-ad", "sa-rl"}
        assert all(c["episodes"] == 2 and np.isfinite(c["reward_std"]) for c in cells.values())
        means = {m: cells[m]["reward_mean"] for m in ("pa-ad", "sa-rl")}
        assert row["worst"] == min(means.values()) and row["clean"] == cells["none"]["reward_mean"]
        assert row["average"] == pytest.approx(np.mean(list(means.values())))
        for method in ("pa-ad", "sa-rl"):  # fresh attacks, trained against this agent
            folder = tmp_path / "attacks" / model.lower() / method
            assert Path(cells[method]["attack_run"]) == folder
            assert (folder / "result.json").is_file()
            victim = read_json(folder / "scenario.json")["victim"]
            expected = run / "agent" if model == "BATTLE-ATLA" else None
            assert expected is None or Path(victim).resolve() == expected.resolve()
    assert not (tmp_path / "intention").exists()  # no BATTLE attack: no intention learned
    assert rows["BATTLE-ATLA"]["paper"] == {
        m: list(v) for m, v in PAPER_TABLE1[TASK]["BATTLE-ATLA"].items()
    }
    table = (tmp_path / "table1.md").read_text()
    assert table == format_table(result) and table in printed
    lines = [line for line in table.splitlines() if line.startswith("| door-lock | BATTLE-ATLA")]
    assert len(lines) == 2 and "(628 ± 486)" in lines[0] and "(503 ± 120)" in lines[0]
    assert "| door-lock | vanilla |" in table and "(-)" in table
    assert "| PA-AD | SA-RL | Average Reward | Worst case | No attack |" in table
    # again: every cell is read back from cells/, none is scored anew and no attack is loaded
    # (committed records keep no checkpoint)
    config = eval_preset("tiny", task=TASK, methods=("pa-ad", "sa-rl"))
    agent_refs = agents.split(",")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("battle.robust.evaluate.run_cell", _must_not_score)
        mp.setattr("battle.robust.evaluate.train_attacker", _must_not_score)
        again = evaluate_robust(config, agent_refs, tmp_path)
        alone = evaluate_robust(config, agent_refs[1:], tmp_path)  # a split: the same folders
    assert [row["cells"] for row in again["rows"]] == [row["cells"] for row in result["rows"]]
    assert alone["rows"][0]["cells"] == rows["vanilla"]["cells"]
    assert (tmp_path / "cells" / "vanilla" / "none.json").is_file()
    # another test protocol scores anew
    fewer = evaluate_robust(replace(config, episodes=1), agent_refs, tmp_path)
    assert all(c["episodes"] == 1 for row in fewer["rows"] for c in row["cells"].values())
    # a finished attack folder is not reused against another agent
    settings = RunSettings(seed=config.seed, steps=config.attack_steps, labels=config.attack_labels)
    with pytest.raises(BattleError, match="finished pa-ad attack on another victim"):
        train_attacker(
            "pa-ad",
            attack_scenario(TASK, str(run / "agent")),
            attack_config("pa-ad", "tiny", settings, None),
            tmp_path / "attacks" / "vanilla" / "pa-ad",
            "tiny",
        )


def _must_not_score(*args: Any, **kwargs: Any) -> dict[str, Any]:
    raise AssertionError("a kept cell was scored (or its attack loaded) again")


def test_bad_input_is_one_line_error(
    battle_run: tuple[Path, dict[str, Any], str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    for argv, message in (
        (["--attacker", "ppo"], "unknown attacker 'ppo'; valid: battle, pa-ad, sa-rl"),
        (["--rounds", "0"], "rounds must be >= 1, got 0"),
        (["--attack-prob", "1.5"], "attack_prob must be in [0, 1]"),
    ):
        assert main(["robust", "train", "--preset", "tiny", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err
    run, _, _ = battle_run
    with pytest.raises(BattleError, match="trained on task 'door-lock', not 'faucet-open'"):
        resolve_agent(str(run), "faucet-open")
    with pytest.raises(BattleError, match="trained on task 'door-unlock', not 'door-lock'"):
        resolve_agent("door-unlock", TASK)  # the zoo's agent of another task
    agent_folder = str(run / "agent")
    assert main(["robust", "eval", "--task", "faucet-open", "--agents", agent_folder]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not 'faucet-open'" in err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "config.json").write_text(json.dumps({"attacker": "battle", "task": TASK}))
    with pytest.raises(BattleError, match="has no final agent yet"):
        resolve_agent(str(unfinished), TASK)
    with pytest.raises(BattleError, match="unknown attacker 'random'"):
        eval_preset("tiny", methods=("random",))
    assert resolve_agent(str(run), TASK) == ("BATTLE-ATLA", str(run / "agent"))
    assert resolve_agent(agent_folder, TASK) == ("BATTLE-ATLA", agent_folder)


def test_the_docs_give_the_table1_command_sequence() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "robust.md").read_text()
    commands = table1_commands(TASK, "cpu", 0)
    assert all(f"\n{line}\n" in doc for line in commands)
    assert len(commands) == 6 and commands[-1].startswith("battle robust eval")
    assert "--intention-run" not in "".join(c for c in commands if "--attacker sa-rl" in c)
    shared = "runs/table1-cpu/x-seed0/intention"
    later = table1_commands(TASK, "cpu", 1, intention_run=shared)
    assert len(later) == 5 and not any(c.startswith("battle attack") for c in later)
    assert [c for c in later if shared in c] == [later[1], later[-1]]  # BATTLE-ATLA and eval
    seed1 = table1_commands("faucet-open", "cpu", 1, "runs/table1-cpu/faucet-open-seed0/intention")
    assert all(f"\n{line}\n" in doc for line in seed1)


def test_learning_a_standalone_intention_warns_beyond_tiny(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import battle.robust.attackers as attackers

    learned: list[Path] = []
    monkeypatch.setattr(attackers, "train_intention", lambda s, c, f, **kw: learned.append(f))
    settings = RunSettings(seed=0, steps=30_000)
    with pytest.warns(UserWarning, match="no --intention-run: learning .* \\(30000 env steps\\)"):
        ensure_intention(attack_scenario(TASK), "cpu", settings, "", tmp_path / "a")
    assert learned == [tmp_path / "a"]
    given = ensure_intention(attack_scenario(TASK), "cpu", settings, str(tmp_path / "b"), tmp_path)
    assert given == tmp_path / "b" and learned == [tmp_path / "a"]  # a given run: no warning


def test_a_cell_does_not_depend_on_the_cells_before_it(capsys: pytest.CaptureFixture[str]) -> None:
    """Every cell sees the same layouts: one env reused across cells would go on drawing
    layouts where the cell before stopped (reset(seed=...) does not restart them)."""

    def still(obs: np.ndarray) -> np.ndarray:
        return np.zeros(4)

    def shove(obs: np.ndarray) -> np.ndarray:
        return np.ones(4)

    first = run_cell(TASK, still, episodes=3, seed=1000, max_steps=3)
    run_cell(TASK, shove, episodes=5, seed=1000, max_steps=3)
    assert run_cell(TASK, still, episodes=3, seed=1000, max_steps=3) == first
    assert run_cell(TASK, still, episodes=3, seed=1001, max_steps=3) != first
    shown = run_cell(TASK, still, 3, 1000, 3, desc="vanilla / battle", show_progress=True)
    assert shown == first and "vanilla / battle" in capsys.readouterr().err  # a named bar
