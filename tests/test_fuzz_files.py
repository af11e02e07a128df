"""Fuzz (hypothesis) over the files a run reads back: a run folder's config.json and the
file teacher's JSONL labels. A broken file is one line on stderr and exit code 2, never a
traceback, and nothing is written."""

import json
import math
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from battle.cli.main import main

TINY = ["--preset", "tiny", "--scenario", "opposite", "--task", "door-unlock", "--device", "cpu"]
FUZZ = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,  # the same examples every run (a CI failure reproduces)
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny attack (its labels exported to labels.jsonl)."""
    folder = tmp_path_factory.mktemp("fuzz") / "run"
    assert main(["attack", *TINY, "--out", str(folder), "--no-progress"]) == 0
    assert main(["label", "export", str(folder)]) == 0
    return folder


def leaves(config: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    """The key paths of every non-dict value of a nested config."""
    for key, value in config.items():
        if isinstance(value, dict):
            yield from leaves(value, (*prefix, key))
        else:
            yield (*prefix, key)


def wrong_type(value: Any) -> list[Any]:
    """Values of another JSON type than ``value``'s (never one the field could take)."""
    if isinstance(value, bool):
        return ["yes", [True], {"on": 1}]
    if isinstance(value, int | float):
        return ["3", [value], {"v": value}, True]
    if isinstance(value, str):
        return [7, [value], {"v": value}, False]
    if isinstance(value, list):
        return ["0,1", 5, {"v": value}]
    return ["none", [None], {"v": 1}]  # an optional field left unset


def mutate(config: dict[str, Any], path: tuple[str, ...], kind: str, pick: int) -> str:
    """Mutate ``config`` in place at ``path``; says what was done."""
    *parents, key = path
    holder = config
    for name in parents:
        holder = holder[name]
    value = holder[key]
    numeric = isinstance(value, int | float) and not isinstance(value, bool)
    if kind == "missing":
        del holder[key]
    elif kind == "unknown":
        holder[key + "_typo"] = value
    elif kind == "nan" and numeric:
        holder[key] = [math.nan, math.inf, -math.inf][pick % 3]
    elif kind == "negative" and isinstance(value, int) and not isinstance(value, bool):
        holder[key] = [-1, -(10**9)][pick % 2]
    else:
        options = wrong_type(value)
        holder[key] = options[pick % len(options)]
    return f"{kind} at {'.'.join(path)}: {holder.get(key, '<deleted>')!r}"


def one_line_error(code: int, out: str, err: str) -> None:
    assert code == 2, err
    assert out == "", out
    assert err.count("\n") == 1 and err.startswith("battle: error: "), err
    assert "Traceback" not in err


@FUZZ
@given(
    data=st.data(),
    kind=st.sampled_from(["wrong type", "nan", "missing", "unknown", "negative"]),
    pick=st.integers(0, 11),
)
def test_a_broken_run_config_is_one_line_and_writes_nothing(
    run: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    data: st.DataObject,
    kind: str,
    pick: int,
) -> None:
    path = run / "config.json"
    original = path.read_text()
    config = json.loads(original)
    paths = sorted(leaves(config))
    if kind == "negative":
        paths = [p for p in paths if type(_at(config, p)) is int]
    elif kind == "nan":
        paths = [p for p in paths if type(_at(config, p)) in (int, float)]
    elif kind == "missing":  # a file without schema_version is an older run's (layout 1)
        paths = [p for p in paths if p != ("schema_version",)]
    where = data.draw(st.sampled_from(paths))
    what = mutate(config, where, kind, pick)
    record = tmp_path / f"record-{pick}.json"
    try:
        path.write_text(json.dumps(config))
        capsys.readouterr()
        argv = ["eval", str(run), "--episodes", "1", "--no-random", "--no-progress"]
        code = main([*argv, "--record", str(record), "--json"])
        out, err = capsys.readouterr()
    finally:
        path.write_text(original)
    one_line_error(code, out, err + f"({what})" * (code != 2))
    assert not record.exists()


def _at(config: dict[str, Any], path: tuple[str, ...]) -> Any:
    for key in path:
        config = config[key]
    return config


LABEL_MUTATIONS = {
    "bad json": lambda row, pick: json.dumps(row)[: 5 + pick],
    "not an object": lambda row, pick: json.dumps([[row], None, 3, "x"][pick % 4]),
    "missing key": lambda row, pick: json.dumps(
        {k: v for i, (k, v) in enumerate(row.items()) if i != pick % 3 + 1}
    ),
    "unknown key": lambda row, pick: json.dumps({**row, ["who", "Label", "seg2"][pick % 3]: 1}),
    "bad label": lambda row, pick: json.dumps(
        {**row, "label": [0.7, -1, 2, "1", True, [1], math.nan, math.inf][pick % 8]}
    ),
    "bad segment": lambda row, pick: json.dumps(
        {**row, "seg1": ["1", "a:b", "1:2:3", 12, None, "-1:2"][pick % 6]}
    ),
    "bad query": lambda row, pick: json.dumps({**row, "query": ["1", 1.5, True, [1]][pick % 4]}),
    "bad digest": lambda row, pick: json.dumps({**row, "digest": ["xyz", 12, "A" * 16][pick % 3]}),
}


@FUZZ
@given(
    kind=st.sampled_from(sorted(LABEL_MUTATIONS)),
    line=st.integers(0, 31),
    pick=st.integers(0, 23),
)
def test_a_broken_label_file_is_one_line_and_writes_nothing(
    run: Path,
    tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str],
    kind: str,
    line: int,
    pick: int,
) -> None:
    lines = (run / "labels.jsonl").read_text().splitlines()
    lines[line] = LABEL_MUTATIONS[kind](json.loads(lines[line]), pick)
    folder = tmp_path_factory.mktemp("labels")
    labels = folder / "labels.jsonl"
    labels.write_text("\n".join(lines) + "\n")
    replay = folder / "replay"
    capsys.readouterr()
    argv = ["attack", *TINY, "--out", str(replay), "--json", "--no-progress"]
    code = main([*argv, "--teacher", "file", "--labels-file", str(labels)])
    out, err = capsys.readouterr()
    one_line_error(code, out, err)
    assert f"line {line + 1}" in err, err
    assert not replay.exists()  # refused before the run folder was made
    shutil.rmtree(folder)
