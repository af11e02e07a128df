"""What the command line prints around a run: errors below the progress bar, a resumed run
saying so, a refused pickle in one line."""

import argparse
import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import pytest
import torch

from battle.cli.main import main
from battle.errors import BattleError
from battle.utils.logging import progress, say

TINY = ["--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock", "--device", "cpu"]


def test_an_error_mid_run_starts_a_line_of_its_own(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import battle.cli.attack

    def fails_mid_run(args: Any) -> dict[str, Any]:
        bar = progress(100, "battle")
        bar.update(40)
        say("battle: a note while the bar runs")
        raise BattleError("it broke at step 40")

    monkeypatch.setattr(battle.cli.attack, "attack", fails_mid_run)
    code = main(["attack", "--preset", "tiny"])
    err = capsys.readouterr().err
    lines = [line.rsplit("\r", 1)[-1] for line in err.split("\n")]  # what a terminal shows
    assert code == 2 and lines[-2] == "battle: error: it broke at step 40" and lines[-1] == ""
    assert "battle: a note while the bar runs" in lines  # a line of its own too


def test_a_resumed_attack_says_from_which_step_and_records_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from battle.preferences.pebble import Pebble

    original = Pebble.query_round

    def dies_at_the_fourth_round(self: Pebble, step: int) -> bool:
        if self.labels.rounds == 3:  # after the checkpoint of step 200
            raise KeyboardInterrupt
        return original(self, step)

    run = tmp_path / "run"
    argv = ["attack", *TINY, "--out", str(run), "--no-progress", "--json"]
    monkeypatch.setattr(Pebble, "query_round", dies_at_the_fourth_round)
    assert main(argv) == 130
    monkeypatch.setattr(Pebble, "query_round", original)
    capsys.readouterr()
    assert main(argv) == 0
    out, err = capsys.readouterr()
    found = re.search(r"^battle: resuming from step (\d+) ", err, re.M)
    assert found and int(found.group(1)) > 0, err
    summary = json.loads(out)["summary"]
    assert summary["resumed_from_step"] == int(found.group(1))
    assert (
        json.loads((run / "summary.json").read_text())["resumed_from_step"]
        == summary["resumed_from_step"]
    )
    # once finished, the same command leaves the run's records as they are
    records = {name: (run / name).read_bytes() for name in ("result.json", "summary.json")}
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert f"battle: {run} is finished with this config; its records stand" in err
    assert json.loads(out)["summary"] == summary
    assert records == {name: (run / name).read_bytes() for name in records}


def sb3_zip(path: Path, policy: object) -> Path:
    buffer = io.BytesIO()
    torch.save(policy, buffer)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("policy.pth", buffer.getvalue())
    return path


def test_a_pickle_that_holds_code_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    evil = {"actor.mu.weight": torch.zeros(2, 2), "hook": argparse.Namespace(run="code")}
    model = sb3_zip(tmp_path / "model.zip", evil)
    out = tmp_path / "victim"
    code = main(["victim", "import", str(model), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "holds code" in err and "argparse.Namespace" in err and "refused" in err
    assert "weights_only" not in err and not out.exists()
    with zipfile.ZipFile(model, "w") as zf:  # not a torch file at all: one line too
        zf.writestr("policy.pth", b"not a torch file")
    code = main(["victim", "import", str(model), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "not a plain weights file" in err, err
