"""Folders battle writes are never lost: kinds are not overwritten, writes are atomic, a
corrupt checkpoint falls back to the previous one, bad settings are refused before a run
folder exists, and a run finds its victim (and notices it changed) from any directory."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
import torch

from battle.agents.networks import TanhGaussianActor
from battle.cli.main import main
from battle.errors import BattleError
from battle.utils import checkpoint, runs
from battle.utils.checkpoint import save_weights, write_json
from battle.utils.runs import latest_checkpoint, save_checkpoint
from battle.victims import load_victim, save_victim_actor
from battle.victims.store import ZOO_DIR

TINY = ["--preset", "tiny", "--device", "cpu", "--no-progress"]


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def contents(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (relative path -> sha256): what "nothing changed" means."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def fake_run(folder: Path) -> Path:
    """A finished run folder's JSON files (enough for battle to tell what it is)."""
    for name, obj in (
        ("config.json", {"schema_version": 2, "pebble": {"seed": 0}}),
        ("meta.json", {"method": "battle", "seed": 0}),
        ("scenario.json", {"name": "opposite", "task": "faucet-close", "options": {}}),
        ("result.json", {"method": "battle", "final_success_last_step": 0.5}),
    ):
        write_json(folder / name, obj)
    return folder


# --- 2. no lost data -------------------------------------------------------------------------


def test_victim_import_refuses_a_run_folder_and_a_victim_and_changes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = fake_run(tmp_path / "run")
    before = contents(run)
    code, out, err = run_cli(capsys, "victim", "import", "model.zip", "--out", str(run))
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "holds a run (scenario.json), not a victim" in err and "--force" in err
    assert contents(run) == before
    victim = tmp_path / "victim"
    save_victim_actor(victim, TanhGaussianActor(39, 4, (8,)), "faucet-open", 0)
    before = contents(victim)
    code, _, err = run_cli(capsys, "victim", "import", "model.zip", "--out", str(victim))
    assert code == 2 and err.count("\n") == 1 and "already holds a victim" in err
    assert contents(victim) == before


def test_victim_import_with_force_replaces_a_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    model = sb3.SAC("MlpPolicy", gym.make("MountainCarContinuous-v0"), seed=0)
    model.save(tmp_path / "model.zip")
    run = fake_run(tmp_path / "run")
    code, _, err = run_cli(
        capsys, "victim", "import", str(tmp_path / "model.zip"), "--out", str(run), "--force"
    )
    assert code == 0, err
    assert not (run / "scenario.json").exists() and not (run / "result.json").exists()
    assert load_victim(str(run)).obs_dim == 2


def test_attack_refuses_a_folder_of_another_kind_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, marker in (("sweep", "sweep.json"), ("cmp", "comparison.md"), ("v", "card.json")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / marker).write_text("{}\n")
        code, _, err = run_cli(capsys, "attack", *TINY, "--out", str(folder))
        assert code == 2 and err.count("\n") == 1 and f"({marker})" in err, err
        assert sorted(p.name for p in folder.iterdir()) == [marker]  # no lock, no config


def test_a_failed_write_leaves_the_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    net = torch.nn.Linear(3, 2)
    path = tmp_path / "w.safetensors"
    save_weights(path, net)
    before = path.read_bytes()

    def half_written(tensors: dict[str, torch.Tensor], name: str) -> None:
        Path(name).write_bytes(b"\x10\x00")  # a kill (or a full disk) in the middle
        raise OSError("No space left on device")

    monkeypatch.setattr(checkpoint, "save_file", half_written)
    with pytest.raises(OSError, match="No space"):
        save_weights(path, torch.nn.Linear(3, 2))
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["w.safetensors"]
    write_json(tmp_path / "a.json", {"x": 1})
    with pytest.raises(TypeError):
        write_json(tmp_path / "a.json", {"x": object()})
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    assert sorted(os.listdir(tmp_path)) == ["a.json", "w.safetensors"]


# --- 3. a corrupt checkpoint falls back to the previous one ----------------------------------


def _checkpoint(out: Path, step: int) -> Path:
    def write(folder: Path) -> None:
        save_weights(folder / "adversary.safetensors", torch.nn.Linear(4, 4))
        write_json(folder / "state.json", {"step": step})

    return save_checkpoint(out, write)


def test_the_previous_checkpoint_is_kept_and_used_when_the_latest_is_corrupt(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(runs, "_WARNED", set(), raising=False)
    _checkpoint(tmp_path, 1)
    latest = _checkpoint(tmp_path, 2)
    assert latest_checkpoint(tmp_path) == latest and (tmp_path / "checkpoint.old").is_dir()
    assert capsys.readouterr().err == ""
    weights = latest / "adversary.safetensors"
    weights.write_bytes(weights.read_bytes()[:-7])  # truncated
    assert latest_checkpoint(tmp_path) == tmp_path / "checkpoint.old"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "adversary.safetensors is truncated" in err
    assert "using the previous checkpoint" in err and "(step 1)" in err
    (latest / "state.json").unlink()  # a checkpoint without its state is no checkpoint either
    monkeypatch.setattr(runs, "_WARNED", set(), raising=False)
    assert latest_checkpoint(tmp_path) == tmp_path / "checkpoint.old"
    assert "has no state.json" in capsys.readouterr().err
    again = _checkpoint(tmp_path, 3)  # the corrupt one is dropped, the complete one kept
    assert json.loads((tmp_path / "checkpoint.old" / "state.json").read_text())["step"] == 1
    old = tmp_path / "checkpoint.old" / "adversary.safetensors"
    old.write_bytes(b"")
    (again / "state.json").write_text("{cut")
    with pytest.raises(BattleError, match="no complete checkpoint.*--force"):
        latest_checkpoint(tmp_path)


# --- 3, 4 and 6 on a real run ----------------------------------------------------------------


def test_a_run_survives_a_truncated_checkpoint_refuses_late_errors_and_finds_its_victim(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir(), elsewhere.mkdir()
    monkeypatch.chdir(work)
    victim = work / "v_fc"
    save_victim_actor(victim, TanhGaussianActor(39, 4, (16,)), "faucet-open", 0)
    args = [*TINY, "--steps", "250", "--victim", "v_fc", "--out", "run"]
    # 4. settings a run would trip on later are refused before its folder exists
    for bad, message in (
        (["--dims", "50"], "perturbed dims [50] are outside the observation (size 39)"),
        (["--loss-dims", "7"], "loss_dims [7] exceed the 4 actions"),
        (["--victim", "reacher"], "victim takes"),
    ):
        code, _, err = run_cli(capsys, "attack", *args, *bad)
        assert code == 2 and err.count("\n") == 1 and message in err, err
        assert not (work / "run").exists()
    code, _, err = run_cli(capsys, "attack", *args)
    assert code == 0, err
    # 6. the victim is recorded by absolute path and hash: `battle eval` works from elsewhere
    scen = json.loads((work / "run" / "scenario.json").read_text())
    assert scen["victim"] == str(victim.resolve()) and len(scen["victim_sha256"]) == 64
    run = work / "run"
    record = json.loads((run / "result.json").read_text())
    assert (record["victim"], record["victim_sha256"]) == (scen["victim"], scen["victim_sha256"])
    monkeypatch.chdir(elsewhere)
    eval_args = ["eval", str(run), "--episodes", "1", "--no-random", "--no-progress"]
    code, _, err = run_cli(capsys, *eval_args)
    assert code == 0, err
    before = contents(run)  # 2. an evaluation record never replaces the run's own files
    code, _, err = run_cli(capsys, *eval_args, "--record", str(run / "result.json"))
    assert code == 2 and err.count("\n") == 1 and "is the result.json of a run folder" in err
    assert contents(run) == before
    # 3. a truncated latest checkpoint: eval and resume use the previous one, and say so
    assert json.loads((run / "checkpoint.old" / "state.json").read_text())["step"] == 200
    weights = run / "checkpoint" / "adversary.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    monkeypatch.setattr(runs, "_WARNED", set(), raising=False)
    code, _, err = run_cli(capsys, *eval_args)
    assert code == 0 and "using the previous checkpoint" in err and "(step 200)" in err, err
    monkeypatch.chdir(work)
    monkeypatch.setattr(runs, "_WARNED", set(), raising=False)
    code, _, err = run_cli(capsys, "attack", *args)
    assert code == 0 and "adversary.safetensors is truncated" in err, err
    assert json.loads((run / "checkpoint" / "state.json").read_text())["step"] == 250
    # 4. a rerun with another config is refused, saying how to start over; --force does
    before = contents(run)
    code, _, err = run_cli(capsys, "attack", *args, "--eps", "0.2")
    assert code == 2 and err.count("\n") == 1 and "config differs in ['threat.eps']" in err
    assert "--force" in err and "another --out" in err and contents(run) == before
    code, _, err = run_cli(capsys, "attack", *args, "--eps", "0.2", "--force")
    assert code == 0, err
    assert json.loads((run / "config.json").read_text())["threat"]["eps"] == 0.2
    # 6. a victim whose weights changed since the run is refused
    save_victim_actor(victim, TanhGaussianActor(39, 4, (16,)), "faucet-open", 1)
    code, _, err = run_cli(capsys, *eval_args)
    assert code == 2 and err.count("\n") == 1 and "changed since" in err


# --- 6. a folder named like a zoo victim -----------------------------------------------------


def test_a_folder_named_like_a_zoo_victim_must_be_disambiguated(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    zoo = load_victim("window-close")  # no such folder here: the zoo's
    save_victim_actor(tmp_path / "window-close", TanhGaussianActor(39, 4, (8,)), None, None)
    with pytest.raises(BattleError, match="both a folder here and a zoo victim"):
        load_victim("window-close")
    code, _, err = run_cli(capsys, "victim", "eval", "--victim", "window-close", "--episodes", "1")
    assert code == 2 and err.count("\n") == 1 and "zoo:window-close or ./window-close" in err
    local = load_victim("./window-close")
    assert [p.shape for p in local.parameters()] != [p.shape for p in zoo.parameters()]
    from_zoo = load_victim("zoo:window-close")
    assert all(
        torch.equal(a, b) for a, b in zip(from_zoo.parameters(), zoo.parameters(), strict=True)
    )
    assert (ZOO_DIR / "window-close").is_dir()
    with pytest.raises(BattleError, match="no zoo victim 'nowhere'"):
        load_victim("zoo:nowhere")
