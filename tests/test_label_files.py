"""Labels from a file on the command line: export a run's labels, replay them, and say where a
replay goes another way."""

import json
import sqlite3
from pathlib import Path

import pytest

from battle.cli.main import main

TINY = ["--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock", "--device", "cpu"]


def queries(run: Path) -> list[tuple[object, ...]]:
    """Every row of a run's label store (states, actions, returns and labels included)."""
    db = sqlite3.connect(run / "labels.sqlite")
    try:
        return db.execute("SELECT * FROM queries ORDER BY id").fetchall()
    finally:
        db.close()


@pytest.fixture(scope="module")
def labelled_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny attack labelled by the scripted teacher."""
    run = tmp_path_factory.mktemp("labels") / "scripted"
    assert main(["attack", *TINY, "--out", str(run), "--no-progress"]) == 0
    return run


def test_a_replay_of_exported_labels_asks_and_gets_the_same_labels(
    labelled_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    export = tmp_path / "labels.jsonl"
    code = main(["label", "export", str(labelled_run), "--out", str(export), "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["figures"]["queries"] == len(queries(labelled_run)) == 32
    lines = [json.loads(line) for line in export.read_text().splitlines()]
    assert [line["query"] for line in lines] == list(range(1, 33))
    assert set(lines[0]) == {"query", "seg0", "seg1", "label", "digest"}
    # refused without --force: the export is not written over
    code = main(["label", "export", str(labelled_run), "--out", str(export)])
    assert code == 2 and "pass --force" in capsys.readouterr().err
    config = labelled_run / "config.json"
    code = main(["label", "export", str(labelled_run), "--out", str(config), "--force"])
    assert code == 2 and "write to another file name" in capsys.readouterr().err
    assert json.loads(config.read_text())["pebble"]  # the run's config is intact
    replay = tmp_path / "replay"
    argv = ["attack", *TINY, "--out", str(replay), "--no-progress"]
    code = main([*argv, "--teacher", "file", "--labels-file", str(export)])
    assert code == 0, capsys.readouterr().err
    assert queries(replay) == queries(labelled_run)  # same queries, same labels, same order
    assert json.loads((replay / "summary.json").read_text())["resumed_from_step"] is None


def test_a_replay_that_goes_another_way_names_the_query_without_a_label(
    labelled_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    export = tmp_path / "labels.jsonl"
    assert main(["label", "export", str(labelled_run), "--out", str(export)]) == 0
    capsys.readouterr()
    run = tmp_path / "other-seed"
    argv = ["attack", *TINY, "--seed", "1", "--out", str(run), "--json"]
    code = main([*argv, "--teacher", "file", "--labels-file", str(export)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.split("\n") if "battle: error" in line]
    assert len(errors) == 1 and errors[0].startswith("battle: error: label file")  # own line
    assert "no label for the query" in errors[0] and "first unused line is line 1" in errors[0]
    assert not (run / "result.json").exists()
    # skip: the unlabelled queries go unanswered, as skipped ones
    skipping = tmp_path / "skipping"
    argv = ["attack", *TINY, "--seed", "1", "--out", str(skipping), "--no-progress"]
    code = main([*argv, "--teacher", "file", "--labels-file", str(export), "--labels-missing",
                 "skip"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert queries(skipping) and all(row[-1] is None for row in queries(skipping))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--teacher", "file"], "--teacher file needs --labels-file"),
        (["--labels-file", "x.jsonl"], "--labels-file needs --teacher file"),
        (["--teacher", "file", "--labels-file", "none.jsonl"], "does not exist"),
        (["--teacher", "grumpy"], "unknown teacher 'grumpy'"),
    ],
)
@pytest.mark.parametrize("command", ["attack", "pbrl"])
def test_teacher_options_are_checked_before_anything_is_written(
    command: str,
    options: list[str],
    message: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = tmp_path / "run"
    code = main([command, *TINY, "--out", str(run), *options])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
    assert not run.exists()


def test_label_export_of_a_folder_without_labels_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["label", "export", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "holds no labels.sqlite" in err
