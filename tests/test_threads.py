"""Torch threads: one per battle process by default, --threads N, cores // workers in pools."""

import pytest
import torch

from battle.cli.main import _after_global_options, main
from battle.errors import BattleError
from battle.utils.threads import check_threads, cpu_cores, set_threads, worker_threads


def test_workers_share_the_cores() -> None:
    assert worker_threads(1, cores=2) == 2
    assert worker_threads(2, cores=2) == 1
    assert worker_threads(3, cores=4) == 1  # never zero
    assert worker_threads(2, cores=16) == 8
    with pytest.raises(BattleError, match="workers must be >= 1"):
        worker_threads(0, cores=2)
    with pytest.raises(BattleError, match="--workers 3 is more than the 2 cores here"):
        worker_threads(3, cores=2)


def test_more_workers_than_cores_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    many = str(cpu_cores() + 1)
    argv = ["--scenario", "reacher", "--task", "beside", "--preset", "tiny", "--workers", many]
    assert main(["compare", "--methods", "random", "--seeds", "0", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"--workers {many} is more than" in err


def test_set_threads_sets_torch_and_rejects_zero() -> None:
    assert set_threads(2) == 2 and torch.get_num_threads() == 2
    assert set_threads() == 1 and torch.get_num_threads() == 1
    with pytest.raises(BattleError, match="--threads must be >= 1, got 0"):
        check_threads(0)


def test_every_command_defaults_to_one_thread_and_takes_threads(
    capsys: pytest.CaptureFixture[str],
) -> None:
    torch.set_num_threads(2)
    assert main(["scenario", "list"]) == 0
    assert torch.get_num_threads() == 1
    assert main(["scenario", "list", "--threads", "2"]) == 0
    assert torch.get_num_threads() == 2
    assert main(["--threads", "3", "scenario", "list"]) == 0  # before the command too
    assert torch.get_num_threads() == 3
    capsys.readouterr()
    for value, bad in (
        ("0", ["--threads", "0", "scenario", "list"]),
        ("-1", ["scenario", "list", "--threads", "-1"]),
    ):
        assert main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"battle: error: --threads must be >= 1, got {value}"]
    torch.set_num_threads(1)


def test_global_threads_option_is_not_part_of_the_commands_arguments() -> None:
    assert _after_global_options(["--threads", "2", "victim", "train", "--x"]) == [
        "victim", "train", "--x"
    ]  # fmt: skip
    assert _after_global_options(["--threads=2", "victim"]) == ["victim"]
    assert _after_global_options(["victim", "train", "--threads", "2"]) == [
        "victim", "train", "--threads", "2"
    ]  # fmt: skip
