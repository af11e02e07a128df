"""Sweep specs, the sweep executor (skip, failure, lock) and the sweep report."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from battle.attacks.registry import build_config
from battle.cli.sweep import ReportArgs, SweepArgs, format_sweep, report, sweep
from battle.envs import TASKS
from battle.errors import BattleError
from battle.experiments import executor as ex
from battle.experiments import expand, load_spec, run_sweep, shipped_specs, spec_from_dict
from battle.experiments.spec import RunSpec
from battle.report.report import build_report
from battle.utils.checkpoint import read_json, write_json

TINY = {
    "name": "tiny",
    "scenarios": ["opposite"],
    "tasks": ["door-unlock"],
    "methods": ["random", "sa-rl"],
    "seeds": [0],
    "preset": "tiny",
}


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_load_and_expand(tmp_path: Path) -> None:
    spec = load_spec(
        _write(
            tmp_path / "s.toml",
            'name = "s"\nscenarios = ["opposite", "manipulation"]\ntasks = "all"\n'
            'methods = ["battle", "random"]\nseeds = [0, 1]\nlabels = [0, 32]\n'
            'eps = [0.05, 0.1]\npreset = "tiny"\noracle = true\n',
        )
    )
    assert spec.tasks == TASKS and spec.seeds == (0, 1)
    runs = expand(spec)
    # battle: 2 scen x 8 tasks x 2 labels x 2 eps x 2 seeds; random ignores labels and oracle
    assert len(runs) == 2 * 8 * (2 * 2 * 2 + 2 * 2)
    names = [r.name for r in runs]
    assert len(set(names)) == len(names)
    assert "opposite-door-lock-battle-oracle-eps0.05-labels32-seed1" in names
    assert "opposite-door-lock-random-eps0.1-labels0-seed0" in names
    assert expand(spec) == runs  # stable


def test_tasks_are_checked_per_scenario() -> None:
    reacher = {**TINY, "scenarios": ["reacher"], "min_victim_success": 0.75}  # its card: 78%
    spec = spec_from_dict({**reacher, "tasks": ["reach", "beside"]})
    assert [r.task for r in expand(spec)] == ["reach", "reach", "beside", "beside"]
    with pytest.raises(BattleError, match="unknown reacher task 'door-unlock'"):
        spec_from_dict(reacher)


def test_a_spec_victim_replaces_each_scenarios_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    victims = Path(__file__).resolve().parents[1] / "benchmarks" / "victims"
    mani = {**TINY, "scenarios": ["manipulation"], "tasks": ["drawer-open"]}
    spec = spec_from_dict({**mani, "victim": str(victims / "sac300k-{task}-seed1")})
    runs = expand(spec)
    assert {r.victim for r in runs} == {str(victims / "sac300k-drawer-open-seed1")}
    assert {r.victim for r in expand(spec_from_dict(mani))} == {""}  # the zoo's, as before
    seen: list[Any] = []
    monkeypatch.setattr(ex, "train_method", lambda m, scenario, *a: seen.append(scenario.victim))
    ex.run_method(runs[0], tmp_path)
    assert seen == [runs[0].victim]
    with pytest.raises(BattleError, match="solves its own task in 42% of 50 episodes"):
        spec_from_dict({**mani, "victim": str(victims / "sac300k-{task}-seed2")})
    with pytest.raises(BattleError, match="must contain {task}: the spec has 2 tasks"):
        spec_from_dict({**TINY, "tasks": ["door-unlock", "door-lock"], "victim": "door-unlock"})
    with pytest.raises(BattleError, match="spec key 'victim' for task 'door-unlock'"):
        spec_from_dict({**TINY, "victim": str(tmp_path / "nothing-{task}")})


def test_scalar_grid_values() -> None:
    spec = spec_from_dict({**TINY, "seeds": 3, "eps": 0.2})
    assert spec.seeds == (3,) and spec.eps == (0.2,)


@pytest.mark.parametrize(
    ("change", "offender"),
    [
        ({"seed": [0]}, "seed"),
        ({"methods": ["battle", "bogus"]}, "bogus"),
        ({"tasks": ["door-opn"]}, "door-opn"),
        ({"scenarios": ["sideways"]}, "sideways"),
        ({"scenarios": ["opposite", "reacher"]}, "door-unlock' of scenario 'reacher"),
        ({"preset": "huge"}, "huge"),
        ({"seeds": []}, "seeds"),
        ({"methods": []}, "methods"),
        ({"labels": [4]}, "[4]"),
        ({"eps": [-0.1]}, "eps"),
    ],
)
def test_bad_spec_names_offender(change: dict[str, Any], offender: str) -> None:
    with pytest.raises(BattleError, match=offender.replace("[", r"\[").replace("]", r"\]")):
        spec_from_dict({**TINY, **change})


def test_bad_file(tmp_path: Path) -> None:
    with pytest.raises(BattleError, match="no sweep spec"):
        load_spec(tmp_path / "missing.toml")
    with pytest.raises(BattleError, match="invalid TOML"):
        load_spec(_write(tmp_path / "bad.toml", "name = \n"))
    with pytest.raises(BattleError, match="colour"):
        load_spec(_write(tmp_path / "k.toml", 'name = "k"\ncolour = "red"\n'))


def test_shipped_specs_load_and_expand() -> None:
    paths = shipped_specs()
    names = {p.stem for p in paths}
    for base in (
        "figure4_manipulation",
        "figure5_opposite",
        "table2_ablations_manipulation",
        "table2_ablations_opposite",
        "table6_labels_manipulation",
        "table6_labels_opposite",
        "figure8_budgets_manipulation",
        "figure8_budgets_opposite",
    ):
        assert {base, f"{base}_cpu"} <= names
    for path in paths:
        spec = load_spec(path)
        assert spec.name == path.stem
        suffix = path.stem.rsplit("_", 1)[-1]
        assert spec.preset == (suffix if suffix in ("cpu", "demo") else "paper")
        assert expand(spec)
    assert load_spec(paths[0]).tasks  # figure4: all eight tasks
    assert len(load_spec(next(p for p in paths if p.stem == "figure5_opposite")).tasks) == 8


def _config(run: RunSpec) -> Any:
    return build_config(run.method, run.preset, ex.run_settings(run))


def test_run_configs() -> None:
    run = RunSpec("opposite", "door-unlock", "battle-no-weighting", 3, 64, 0.05, "tiny", True)
    config = _config(run)
    assert not config.weighting and config.combined
    assert config.pebble.seed == 3 and config.pebble.max_feedback == 64 and config.pebble.oracle
    assert config.threat.eps == 0.05
    assert not _config(replace(run, method="battle-no-combined")).combined
    assert _config(replace(run, method="battle-no-intention")).intention == "none"
    rl = _config(replace(run, method="sa-rl"))
    assert rl.oracle and rl.pebble.max_feedback == 64 and rl.threat.eps == 0.05
    default = _config(RunSpec("opposite", "door-unlock", "sa-rl", 0, 0, 0.1, "tiny", False))
    assert default.pebble.max_feedback == 32  # the tiny preset's
    cpu = RunSpec("opposite", "faucet-close", "battle", 1, 0, 0.1, "cpu", False)
    assert _config(cpu).target_tau == 1e-4
    ablated = _config(replace(cpu, method="battle-no-intention"))
    assert ablated.intention == "none" and ablated.target_tau == 0.0
    control = _config(replace(run, method="random", labels=0, oracle=False))
    assert control.pebble.seed == 3 and control.threat.eps == 0.05


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("sweep")
    return out, run_sweep(spec_from_dict(TINY), out, workers=1)


def test_tiny_sweep_runs_and_resumes(tiny_sweep: tuple[Path, dict[str, Any]]) -> None:
    out, result = tiny_sweep
    assert result["failed"] == {}
    names = [r.name for r in expand(spec_from_dict(TINY))]
    assert result["runs"] == dict.fromkeys(names, "ran")
    for name in names:
        record = read_json(out / name / "result.json")
        assert record["task"] == "door-unlock" and record["preset"] == "tiny"
    assert not (out / ".sweep.lock").exists()
    again = run_sweep(spec_from_dict(TINY), out, workers=1)
    assert again["runs"] == dict.fromkeys(names, "skipped")


def _fake_run(run: RunSpec, run_dir: Path, progress: bool = False) -> None:
    if run.method == "sa-rl":
        raise RuntimeError("boom in sa-rl")
    write_json(
        run_dir / "result.json",
        {
            "method": run.method,
            "switches": {},
            "scenario": run.scenario,
            "task": run.task,
            "eps": run.eps,
            "seed": run.seed,
            "preset": run.preset,
            "env_steps": 0,
            "labels_used": 0,
            "headline": "last",
            "final_success_any_step": 0.5,
            "final_success_last_step": 0.5,
            "clean_success_any_step": 0.0,
            "clean_success_last_step": 0.0,
            "curve": [[0, 0.5]],
            "wall_clock_s": 0.1,
        },
    )


def test_crashing_run_is_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ex, "run_method", _fake_run)
    spec = spec_from_dict({**TINY, "seeds": [0, 1]})
    result = run_sweep(spec, tmp_path, workers=1)
    failed = [n for n, s in result["runs"].items() if s == "failed"]
    assert len(failed) == 2 and all("sa-rl" in n for n in failed)
    assert sum(s == "ran" for s in result["runs"].values()) == 2
    info = read_json(tmp_path / failed[0] / "failed.json")
    assert "boom in sa-rl" in info["error"] and "Traceback" in info["traceback"]
    md = build_report(tmp_path).read_text()
    assert "Failed runs" in md and "boom in sa-rl" in md
    # a later sweep retries the failed runs only
    monkeypatch.setattr(ex, "run_method", lambda run, run_dir, progress=False: None)
    again = run_sweep(spec, tmp_path, workers=1)
    assert sorted(n for n, s in again["runs"].items() if s == "failed") == sorted(failed)
    assert "without writing result.json" in again["failed"][failed[0]]


def test_every_call_into_a_folder_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ex, "run_method", _fake_run)
    spec = spec_from_dict({**TINY, "methods": ["random"]})
    run_sweep(spec, tmp_path, command="battle sweep tiny.toml --only-seeds 0")
    md = build_report(tmp_path).read_text()
    assert "Command:\n\n    battle sweep tiny.toml --only-seeds 0\n" in md
    run_sweep(spec, tmp_path, command="battle sweep tiny.toml --only-seeds 1")
    run_sweep(spec, tmp_path, command="battle sweep tiny.toml --only-seeds 1")  # a repeat: once
    info = read_json(tmp_path / "sweep.json")
    assert info["commands"] == [
        "battle sweep tiny.toml --only-seeds 0",
        "battle sweep tiny.toml --only-seeds 1",
    ]
    assert info["command"] == "battle sweep tiny.toml --only-seeds 1"
    md = build_report(tmp_path).read_text()
    assert "Commands (every call into this folder, oldest first):" in md
    assert md.index("--only-seeds 0") < md.index("--only-seeds 1")


def test_lock_refuses_second_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ex, "run_method", _fake_run)
    spec = spec_from_dict({**TINY, "methods": ["random"]})
    lock = tmp_path / ".sweep.lock"
    lock.write_text(str(os.getpid()))  # a live owner
    with pytest.raises(BattleError, match="another sweep"):
        run_sweep(spec, tmp_path)
    assert not list(tmp_path.glob("*/result.json"))
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    lock.write_text(dead.stdout.strip())  # stale: its owner has exited
    result = run_sweep(spec, tmp_path)
    assert set(result["runs"].values()) == {"ran"}
    assert not lock.exists()


def test_bad_executor_and_ray(tmp_path: Path) -> None:
    spec = spec_from_dict(TINY)
    with pytest.raises(BattleError, match="unknown executor"):
        run_sweep(spec, tmp_path, executor="slurm")
    with pytest.raises(BattleError, match="num_cpus must be > 0"):
        run_sweep(spec, tmp_path, executor="ray", num_cpus=0)
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(BattleError, match=r"pip install 'battle\[ray\]'"):
            run_sweep(spec, tmp_path, executor="ray")


def test_ray_executor_runs_the_spec_end_to_end(
    tiny_sweep: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    """One run of the tiny spec as a ray task: the same record as by hand, then skipped.

    A one-CPU ray instance started here (the executor keeps a running instance), with the
    executor's worker niceness: at ray's default (nice 15) the run beside the other test
    worker took minutes. Ray's own start-up, not the run, is most of this test's time.
    """
    ray = pytest.importorskip("ray")
    local_out, _ = tiny_sweep
    spec = spec_from_dict({**TINY, "methods": ["sa-rl"]})
    names = [r.name for r in expand(spec)]
    ray.init(
        num_cpus=1,
        include_dashboard=False,
        log_to_driver=False,
        _system_config=ex.RAY_SYSTEM_CONFIG,
    )
    try:
        result = run_sweep(spec, tmp_path, executor="ray", num_cpus=1)
        assert ray.is_initialized()  # a running instance is left to its owner

        def niceness() -> int:  # nested: ray ships it by value (tests are no package)
            return os.nice(0)

        assert ray.get(ray.remote(num_cpus=1)(niceness).remote()) == 0  # RAY_SYSTEM_CONFIG's
    finally:
        ray.shutdown()
    assert result["failed"] == {} and result["runs"] == dict.fromkeys(names, "ran")
    for name in names:
        by_ray, by_hand = (
            read_json(tmp_path / name / "result.json"),
            read_json(local_out / name / "result.json"),
        )
        assert by_ray["labels_used"] == by_hand["labels_used"]
        assert by_ray["curve"] == by_hand["curve"]  # same seeds, same run, other process
    again = run_sweep(spec, tmp_path, executor="ray")
    assert again["runs"] == dict.fromkeys(names, "skipped")


def test_report(tiny_sweep: tuple[Path, dict[str, Any]]) -> None:
    out, _ = tiny_sweep
    md_path = build_report(out)
    md = md_path.read_text()
    assert "# Sweep report: tiny" in md and "Preset: tiny; seeds: 0" in md
    assert "## opposite / door-unlock" in md
    assert "| random | 0.1 | - | 1 |" in md and "| sa-rl | 0.1 | preset | 1 |" in md
    png = out / "curve-opposite-door-unlock.png"
    assert png.is_file() and png.stat().st_size > 0 and f"]({png.name})" in md
    page = (out / "report.html").read_text()
    assert "<table>" in page and "<td>sa-rl</td>" in page and png.name in page
    # the paper's layout: one row per scenario x task, one column per method
    assert "| scenario | task | random | sa-rl |" in md
    assert "| opposite | door-unlock | " in md
    # Figure 9 from the sa-rl run's saved reward model and query pool
    assert "labels0-seed0/reward_vs_true.png), r = " in md
    assert any(out.rglob("reward_vs_true.png"))


def test_cli_functions(tiny_sweep: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    out, _ = tiny_sweep
    spec = _write(
        tmp_path / "tiny.toml", "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in TINY.items())
    )
    plan = sweep(SweepArgs(spec=str(spec), out=str(out), dry_run=True))
    assert set(plan["runs"].values()) == {"planned"}
    r = sweep(SweepArgs(spec=str(spec), out=str(out)))
    assert set(r["runs"].values()) == {"skipped"} and r["report"]
    assert "2 skipped" in format_sweep(r)
    assert report(ReportArgs(sweep_dir=str(out)))["report"].endswith("report.md")
    part = sweep(SweepArgs(spec=str(spec), out=str(out), only_methods="random", only_seeds="0"))
    assert list(part["runs"].values()) == ["skipped"] and "random" in next(iter(part["runs"]))
    with pytest.raises(BattleError, match="not in the spec"):
        sweep(SweepArgs(spec=str(spec), out=str(out), only_methods="pa-ad", dry_run=True))
    with pytest.raises(BattleError, match="not in the spec"):
        sweep(SweepArgs(spec=str(spec), out=str(out), only_seeds="7", dry_run=True))
