"""``battle bench``: the tiny preset's iteration timed by phase, with bare ops and the peer."""

import json

import pytest

from battle.cli.main import main
from battle.errors import BattleError
from battle.experiments.bench import LOOP, SCHEDULED, BenchConfig
from battle.experiments.bench_ops import bare_mlp, schedule


def test_bench_tiny_reports_every_phase_and_the_peer(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stable_baselines3")
    argv = ["bench", "--preset", "tiny", "--iterations", "20", "--blocks", "2", "--json"]
    argv += ["--thread-counts", "1"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["command"] == "bench" and out["iterations"] == 20
    assert set(out["threads"]) == {"1"}
    for row in out["threads"].values():
        phases = row["phases"]
        assert set(phases) == {*LOOP, "inner", "other_python", *SCHEDULED}
        for name in ("env_step", "intention_sac", "inner", "outer", "reward_training"):
            assert phases[name]["ms"] > 0, name
        for name in ("intention_sac", "inner", "outer", "reward_training", "relabel"):
            assert phases[name]["bare_ms"] > 0 and phases[name]["ratio_to_bare"] > 0, name
        assert row["attack_step_ms"] == pytest.approx(
            sum(p["ms"] for p in phases.values()), rel=1e-3
        )
        peer = row["peer"]
        assert peer["sb3_step_ms"] > 0 and peer["sb3_updates_ms"] > 0
        assert peer["intention_sac_alone_ms"] > 0
        assert peer["attack_to_sb3_step"] == pytest.approx(
            row["attack_step_ms"] / peer["sb3_step_ms"], rel=1e-2
        )


def test_bench_table_and_schedule(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--preset", "tiny", "--iterations", "10", "--blocks", "1"]
    assert main([*argv, "--thread-counts", "2", "--no-peer"]) == 0
    text = capsys.readouterr().out
    for name in (*LOOP, "inner", *SCHEDULED, "attack step", "bare step"):
        assert f"| {name} |" in text or f"**{name}**" in text, name
    assert "SB3" not in text  # no peer asked
    assert bare_mlp([8, 16, 1], 4, True) > 0


def test_bench_applies_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--preset", "tiny", "--iterations", "8", "--blocks", "1", "--no-peer"]
    argv += ["--thread-counts", "1", "--json"]
    assert main([*argv, "--override", "adversary_batch=8 inner_every=4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["override"] == "adversary_batch=8 inner_every=4"
    assert out["threads"]["1"]["phases"]["inner"]["ms"] > 0
    assert main([*argv, "--override", "no_such_field=1"]) == 2
    assert "no_such_field" in capsys.readouterr().err


def test_bench_versus_times_a_second_variant_beside_the_first(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["bench", "--preset", "tiny", "--iterations", "8", "--blocks", "2", "--no-peer"]
    argv += ["--thread-counts", "1", "--override", "inner_every=4"]
    assert main([*argv, "--json", "--versus", "inner_every=8 pebble.reward.max_epochs=1"]) == 0
    out = json.loads(capsys.readouterr().out)
    versus = out["versus"]
    assert versus["override"] == "inner_every=4 inner_every=8 pebble.reward.max_epochs=1"
    # the second variant's own schedule: one epoch a round prices reward training lower
    assert versus["schedule"] != out["schedule"]
    base, other = out["threads"]["1"], versus["threads"]["1"]
    assert other["phases"]["reward_training"]["ms"] < base["phases"]["reward_training"]["ms"]
    assert versus["speedup"]["1"] == pytest.approx(
        base["attack_step_ms"] / other["attack_step_ms"], rel=1e-2
    )
    assert main([*argv, "--versus", "inner_every=8"]) == 0
    assert "versus is" in capsys.readouterr().out


def test_bench_versus_prices_both_variants_against_the_same_peer(
    capsys: pytest.CaptureFixture[str],
) -> None:
    pytest.importorskip("stable_baselines3")
    argv = ["bench", "--preset", "tiny", "--iterations", "8", "--blocks", "1", "--json"]
    assert main([*argv, "--thread-counts", "1", "--versus", "inner_every=8"]) == 0
    out = json.loads(capsys.readouterr().out)
    base, other = out["threads"]["1"]["peer"], out["versus"]["threads"]["1"]["peer"]
    assert base["sb3_step_ms"] == other["sb3_step_ms"]  # one peer, timed once per block
    ratio = out["versus"]["threads"]["1"]["attack_step_ms"] / other["sb3_step_ms"]
    assert other["attack_to_sb3_step"] == pytest.approx(ratio, rel=1e-2)


def test_bench_refuses_bad_settings(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(BattleError):
        BenchConfig(threads=(0,))
    with pytest.raises(BattleError):
        BenchConfig(iterations=0)
    assert main(["bench", "--preset", "long"]) == 2
    assert main(["bench", "--thread-counts", "one"]) == 2
    assert "thread-counts" in capsys.readouterr().err


def test_schedule_counts_the_cpu_recipe_rounds() -> None:
    from types import SimpleNamespace

    from battle.attacks.config import battle_preset

    cfg = battle_preset("cpu")
    fake = SimpleNamespace(
        config=cfg, learner=SimpleNamespace(buffer=SimpleNamespace(capacity=150_000))
    )
    plan = schedule(fake)  # type: ignore[arg-type]
    assert plan["rounds"] == 25  # 5000 labels in rounds of 200, every 2000 steps from step 2000
    held = [200 * (i + 1) for i in range(25)]
    assert plan["minibatches"] == 30 * sum(-(-h // 128) for h in held)
    assert plan["rows"] == sum(2000 + 2000 * i for i in range(25))
