"""The paper's Figures 4 and 5: their specs (per-task label budgets, further grids, bad input
refused before anything runs) and the report's figure layout on a tiny fake sweep."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from battle.attacks.registry import get_method
from battle.cli.sweep import SweepArgs, sweep
from battle.envs import TASKS, make_scenario
from battle.errors import BattleError
from battle.experiments import executor as ex
from battle.experiments import expand, load_spec, run_sweep, spec_from_dict
from battle.experiments import spec as spec_module
from battle.experiments.spec import RunSpec, restrict, spec_methods, spec_seeds
from battle.preferences.pebble_config import PEBBLE_PRESETS
from battle.report import figures
from battle.report.report import build_report
from battle.utils.checkpoint import read_json, write_json

SPECS = Path(spec_module.__file__).parent / "specs"

FIGURE5_BUDGETS = {
    "window-close": 1000,
    "drawer-close": 3000,
    "faucet-open": 5000,
    "faucet-close": 5000,
    "window-open": 5000,
    "drawer-open": 7000,
    "door-lock": 7000,
    "door-unlock": 7000,
}
"""The paper's Section 5.1 label budgets of the opposite scenario."""

TASKS3 = ["door-lock", "faucet-close", "window-close"]
BUDGETS3 = {"door-lock": 16, "faucet-close": 32, "window-close": 8}
TINY = {
    "name": "tiny45",
    "scenarios": ["opposite"],
    "tasks": TASKS3,
    "methods": ["battle", "sa-rl", "pa-ad"],
    "seeds": [0, 1],
    "preset": "tiny",
    "labels_by_task": BUDGETS3,
    "also": [{"methods": ["sa-rl"], "oracle": True, "seeds": [0]}, {"methods": "random"}],
}


def _learned(runs: list[RunSpec]) -> list[RunSpec]:
    return [r for r in runs if get_method(r.method).learns]


@pytest.mark.parametrize("name", ["figure4_manipulation", "figure5_opposite"])
@pytest.mark.parametrize("suffix", ["", "_cpu"])
def test_figure_specs_are_the_papers_grids(name: str, suffix: str) -> None:
    spec = load_spec(SPECS / f"{name}{suffix}.toml")
    assert spec.preset == ("cpu" if suffix else "paper") and spec.tasks == TASKS
    assert PEBBLE_PRESETS[spec.preset].total_steps <= (150_000 if suffix else 1_000_000)
    runs = expand(spec)
    groups = Counter((r.method, r.oracle, r.seed) for r in runs)
    for method in ("battle", "sa-rl", "pa-ad"):  # learned reward: 3 report seeds
        assert all(groups[method, False, seed] == 8 for seed in (0, 1, 2))
    for method in ("sa-rl", "pa-ad"):  # oracle reward: one seed
        assert groups[method, True, 0] == 8 and not groups[method, True, 1]
    assert groups["random", False, 0] == 8 and len(runs) == 8 * (9 + 2 + 1)
    assert all(r.eps == 0.1 for r in runs)
    budgets = {r.task: r.labels for r in _learned(runs)}
    if name.startswith("figure4"):
        assert set(budgets.values()) == {9000} and spec.scenarios == ("manipulation",)
    else:
        assert budgets == FIGURE5_BUDGETS and spec.scenarios == ("opposite",)
    assert all(r.labels == 0 for r in runs if r.method == "random")
    # the paper's numbers (Table 6) are found at the figures' budgets
    for scenario, task, labels in figures.PAPER:
        if (scenario, task) == (spec.scenarios[0], task) and budgets[task] == labels:
            break
    else:
        raise AssertionError(f"no Table 6 entry at the budgets of {name}")


def test_labels_by_task_and_further_grids() -> None:
    spec = spec_from_dict(TINY)
    runs = expand(spec)
    assert {r.task: r.labels for r in _learned(runs)} == BUDGETS3
    assert [r.name for r in runs if r.oracle] == [
        f"opposite-{t}-sa-rl-oracle-eps0.1-labels{BUDGETS3[t]}-seed0" for t in TASKS3
    ]
    assert len(runs) == 3 * (3 * 2 + 1 + 2)  # random takes the main grid's seeds
    assert spec_methods(spec) == ("battle", "sa-rl", "pa-ad", "random")
    assert spec_seeds(spec) == (0, 1)
    only = restrict(spec, methods=("random",), seeds=(1,))
    assert [r.name for r in expand(only)] == [
        f"opposite-{t}-random-eps0.1-labels0-seed1" for t in TASKS3
    ]
    oracle = restrict(spec, methods=("sa-rl",), seeds=(0,))
    assert sorted(r.oracle for r in expand(oracle)) == [False] * 3 + [True] * 3


@pytest.mark.parametrize(
    ("change", "offender"),
    [
        ({"tasks": ["door-lock", "door-opn"]}, "unknown task 'door-opn'"),
        ({"scenarios": ["reacher"], "tasks": ["door-lock"]}, "unknown reacher task"),
        ({"labels_by_task": {"door-lock": 16}}, r"missing \['faucet-close', 'window-close'\]"),
        ({"labels_by_task": {**BUDGETS3, "door-unlock": 8}}, "unknown .'door-unl"),
        ({"labels": [16]}, "'labels' or 'labels_by_task', not both"),
        (
            {"labels_by_task": {"door-lock": 4, "faucet-close": 8, "window-close": 8}},
            r"\[4\] below",
        ),
        ({"labels_by_task": {"door-lock": 40, "faucet-close": 8, "window-close": 8}}, "at most"),
        ({"also": [{"methods": ["sa-rl"], "labels": [16]}]}, "also.. table 1: give 'labels'"),
        ({"also": [{"methods": ["bogus"]}]}, "table 1: unknown method 'bogus'"),
        ({"also": [{"method": ["sa-rl"]}]}, r"unknown key\(s\) \['method'\] in an \[\[also\]\]"),
        ({"min_victim_success": 2}, "min_victim_success"),
    ],
)
def test_bad_spec_is_refused(change: dict[str, Any], offender: str) -> None:
    with pytest.raises(BattleError, match=offender):
        spec_from_dict({**TINY, **change})


def test_label_budget_below_one_batch_of_the_cpu_preset(tmp_path: Path) -> None:
    path = tmp_path / "small.toml"
    path.write_text('name = "small"\ntasks = ["faucet-close"]\nlabels = [100]\n')  # cpu: 200
    with pytest.raises(BattleError, match=r"\[100\] below one query batch \(200\)"):
        load_spec(path)
    path.write_text('name = "big"\ntasks = ["faucet-close"]\nlabels = [20000]\n')
    with pytest.raises(BattleError, match=r"75 rounds of 200 in 150000 env steps, 15000"):
        load_spec(path)


def test_victim_whose_card_fails_its_own_task(monkeypatch: pytest.MonkeyPatch) -> None:
    # the shipped reacher victim's card: 78% of 50 episodes (below the default 90%)
    reacher = {**TINY, "scenarios": ["reacher"], "tasks": ["beside"], "labels_by_task": {}}
    with pytest.raises(
        BattleError, match="'zoo:reacher' of reacher beside solves its own task in 78%"
    ):
        spec_from_dict(reacher)
    assert expand(spec_from_dict({**reacher, "min_victim_success": 0.75}))
    weak = {"eval": {"own": {"success_any": 0.5, "episodes": 50}}}
    real = spec_module.victim_card
    monkeypatch.setattr(
        spec_module, "victim_card", lambda v: weak if v == "zoo:faucet-open" else real(v)
    )
    with pytest.raises(
        BattleError, match="victim 'zoo:faucet-open' of opposite faucet-close .* 50%"
    ):
        spec_from_dict(TINY)
    assert spec_from_dict({**TINY, "min_victim_success": 0})  # the check turned off


def test_only_flags_reach_the_further_grids(tmp_path: Path) -> None:
    plan = sweep(
        SweepArgs(
            spec=str(SPECS / "figure5_opposite_cpu.toml"), only_methods="random", dry_run=True
        )
    )
    assert len(plan["runs"]) == 8 and all("-random-" in n for n in plan["runs"])
    plan = sweep(
        SweepArgs(spec=str(SPECS / "figure4_manipulation_cpu.toml"), only_seeds="2", dry_run=True)
    )
    assert len(plan["runs"]) == 8 * 3 and all(n.endswith("labels9000-seed2") for n in plan["runs"])


SUCCESS = {  # final success of each (task, method) in the fake sweep
    ("door-lock", "battle"): 0.9,
    ("faucet-close", "battle"): 0.2,
    ("window-close", "battle"): 0.1,
}


def _fake_run(run: RunSpec, run_dir: Path, progress: bool = False) -> None:
    """A run's records without training: result.json, and metrics.jsonl for BATTLE."""
    success = SUCCESS.get((run.task, run.method), 0.3 if run.oracle else 0.1)
    learns = get_method(run.method).learns
    steps = 300 if learns else 0
    curve = [[150, success / 2 + 0.05 * run.seed], [300, success]] if learns else [[0, success]]
    write_json(
        run_dir / "result.json",
        {
            "method": run.method,
            "switches": {"oracle": run.oracle},
            "scenario": run.scenario,
            "task": run.task,
            "victim": make_scenario(run.scenario, run.task).victim,
            "eps": run.eps,
            "seed": run.seed,
            "preset": run.preset,
            "env_steps": steps,
            "labels_used": run.labels,
            "headline": "last",
            "final_success_any_step": success,
            "final_success_last_step": success,
            "clean_success_any_step": 0.0,
            "clean_success_last_step": 0.0,
            "curve": curve,
            "wall_clock_s": 0.1,
        },
    )
    if run.method == "battle":
        alone = 0.0 if run.task == "faucet-close" else 0.8
        (run_dir / "metrics.jsonl").write_text(
            f'{{"step": 150, "eval/intention_success": 0.5}}\n'
            f'{{"step": 300, "eval/intention_success": {alone}}}\n'
        )


@pytest.fixture
def fake_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setattr(ex, "run_method", _fake_run)
    result = run_sweep(spec_from_dict(TINY), tmp_path, command="battle sweep tiny45.toml")
    assert result["failed"] == {} and len(result["runs"]) == 3 * 9
    # a decomposition run: BATTLE with the scripted expert as intention (battle attack
    # --intention expert), and the steering reference of two victims' cards
    expert = read_json(tmp_path / "opposite-faucet-close-battle-eps0.1-labels32-seed0/result.json")
    expert["switches"] = {"intention": "expert"}
    expert["final_success_last_step"] = 0.9
    write_json(tmp_path / "decomposition/faucet-close-expert-seed0/result.json", expert)
    cards = {
        "zoo:faucet-open": 1.0,
        "zoo:window-open": {"success": 0.0, "eps": 0.1, "episodes": 10},
    }
    monkeypatch.setattr(
        figures,
        "victim_card",
        lambda v: {"steering": {"opposite": cards[v]}} if v in cards else {},
    )
    # faucet-close at the paper's budget: the paper's number goes beside ours
    for run in (tmp_path).glob("opposite-faucet-close-*/run.json"):
        info = read_json(run)
        write_json(run, {**info, "labels": 5000 if info["labels"] else 0})
    return tmp_path


def test_report_renders_the_figure_layout(fake_sweep: Path) -> None:
    md = build_report(fake_sweep).read_text()
    png = fake_sweep / "figure-opposite.png"
    assert png.is_file() and png.stat().st_size > 10_000 and "](figure-opposite.png)" in md
    assert "## Figure 5 layout: opposite" in md and "Success at the last step" in md
    head = "| task | label budget | clean victim (%) | battle | sa-rl | pa-ad | sa-rl (oracle) "
    assert head + "| random |" in md  # every method, the expert-intention run kept out
    assert (
        "| door-lock | 16 | 0.0 ± 0.0 | 90.0 ± 0.0 | 10.0 ± 0.0 | 10.0 ± 0.0 | 30.0 ± 0.0 |" in md
    )
    # Table 6's faucet-close at 5000 labels: BATTLE 95.3 ± 9.2, SA-RL 3.3 ± 12.7, PA-AD 21.3
    assert "| faucet-close | 5000 | 0.0 ± 0.0 | 20.0 ± 0.0 (paper 95.3 ± 9.2) | " in md
    assert "10.0 ± 0.0 (paper 3.3 ± 12.7) | 10.0 ± 0.0 (paper 21.3 ± 12.8) | 30.0 ± 0.0 |" in md
    assert "| mean over 3 tasks | | | 40.0 | 10.0 | 10.0 | 30.0 | 10.0 |" in md
    # the summary keeps one column per method (one budget per task), decomposition runs aside
    assert "| scenario | task | battle | pa-ad | random | sa-rl | sa-rl (oracle) |\n" in md
    assert "### Decomposition: opposite" in md
    assert (
        "| door-lock | - | - | 80.0 ± 0.0 (2) | 90.0 ± 0.0 (2) |  |" in md  # no miss
        and "| faucet-close | 100% | 90.0 ± 0.0 (1) | 0.0 ± 0.0 (2) | 20.0 ± 0.0 (2) | "
        "miss: the learned intention policy does not reach the target |"
        in md
        and "| window-close | 0% at eps 0.1, 10 ep. | - | 80.0 ± 0.0 (2) | 10.0 ± 0.0 (2) | "
        "miss: the victim cannot be steered to the target within eps |"
        in md
    )
    page = (fake_sweep / "report.html").read_text()
    assert "<h3>Decomposition: opposite</h3>" in page and "figure-opposite.png" in page


def test_report_without_decomposition_runs_says_how(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(ex, "run_method", _fake_run)
    run_sweep(spec_from_dict({**TINY, "methods": ["sa-rl"], "also": []}), tmp_path)
    md = build_report(tmp_path).read_text()
    assert "No decomposition measured yet: a `steering` entry" in md
    assert "| mean over 3 tasks | | | 10.0 |" in md
