"""``compare``: BATTLE against SA-RL, PA-AD and Random on one scenario, over seeds.

Each method x seed runs into ``out/<method>-seed<s>`` (learned methods with the oracle reward,
``sa-rl:oracle`` or all of them with ``--oracle``, into ``out/<method>-oracle-seed<s>``, so
oracle and preference runs never mix), sequentially or ``workers`` at a time in separate
processes (one thread each); a folder that already holds ``result.json`` is skipped (a killed
comparison resumes, and an unfinished run resumes from its checkpoint). Every finished run's
final adversary is then scored on the reported test protocol (``RUN/test.json``, as ``battle
eval RUN --no-random``; kept once written), and ``out/comparison.md`` (the table of
:func:`format_comparison`: test success and the clean victim's beside each run's own final
evaluation) and ``out/comparison.png`` (headline success against env steps, mean and std
over seeds, from each run's ``result.json`` curve) are written.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from battle.attacks.registry import get_method, method_names, report_label, unknown_method
from battle.cli.args import DEFAULT_TASK
from battle.cli.evaluate import TEST_EPISODES, TEST_SEED, EvalRunArgs, eval_run
from battle.envs.scenarios import Scenario, make_scenario, scenario_options, space_dims
from battle.errors import BattleError
from battle.experiments.methods import (
    format_comparison,
    learned_config,
    run_name,
    run_one,
    summarise,
)
from battle.report.plots import plot_comparison
from battle.utils.artefacts import claim_folder
from battle.utils.checkpoint import read_json, write_json, write_text
from battle.utils.threads import check_workers, set_worker_threads
from battle.victims import check_fits, load_victim

TEST_FILE = "test.json"
"""A compared run's test-protocol evaluation (``battle eval RUN --json --no-random``)."""


@dataclass(frozen=True)
class CompareArgs:
    """Run several attacks x seeds on one scenario and tabulate and plot their success."""

    scenario: str = "opposite"
    """Scenario family."""
    task: str = DEFAULT_TASK
    """Task (opposite: the target task; the victim is its opposite's)."""
    goal: str = ""
    """Target point G of the manipulation scenario as x,y,z, e.g. 0.3,0.6,0.2 (empty: its
    default G, 0.45,0.7,0.25); it must lie in the arm's reachable box. Recorded in each run, so
    battle eval rebuilds the same target."""
    victim: str = ""
    """Zoo name or victim folder every method attacks (an imported victim, a Decision
    Transformer); empty: the scenario's zoo victim. Recorded in each run."""
    methods: str = "battle,sa-rl,pa-ad,random"
    """Comma-separated methods of battle.attacks.registry (battle and its ablations
    battle-no-weighting, battle-no-combined, battle-no-intention; sa-rl, pa-ad; the untrained
    controls random and random-net, an untrained adversary network's mean: a fixed
    state-dependent perturbation); a learned method with the suffix :oracle (e.g.
    sa-rl:oracle) uses the teacher's true reward."""
    oracle: bool = False
    """The true-reward baseline for every learned method: it trains on the scenario's true
    target reward instead of preferences (no labels; see :oracle for one method)."""
    workers: int = 1
    """Runs at a time, each in its own single-threaded process (1: one after another here)."""
    seeds: str = "0,1,2"
    """Comma-separated seeds (one run per method and seed)."""
    preset: str = "cpu"
    """paper, cpu, demo or tiny (each method's preset of that name)."""
    out: str = "runs/compare"
    """Folder of the runs, comparison.md and comparison.png."""
    episodes: int = 0
    """Evaluation episodes of every attack; 0 keeps each preset's attack_eval_episodes."""
    steps: int = 0
    """Env steps of every learned method; 0 keeps the preset's (the replay grows with them)."""
    labels: int = 0
    """Label budget of every learned method (preference methods); 0 keeps the preset's."""
    eps: float = 0.0
    """L-inf budget of every method's threat model on raw observations; 0 keeps the
    presets' (0.1)."""
    override: str = ""
    """Field overrides of every learned method's preset, applied last: space-separated
    path=value pairs, e.g. 'pebble.sac.actor_lr=3e-4' (each path must exist in every learned
    method's config; pebble.* does)."""
    test_episodes: int = TEST_EPISODES
    """Score every finished run's final adversary on the reported test protocol: this many
    episodes from env seed 1000, the clean victim on the same episodes, into RUN/test.json
    (as battle eval RUN --no-random), and tabulate it beside each run's own final evaluation;
    0: off."""
    progress: bool = False
    """Show progress bars."""

    def method_list(self) -> list[tuple[str, bool]]:
        """``(method, oracle)`` pairs in the order given."""
        tokens = [m.strip() for m in self.methods.split(",") if m.strip()]
        pairs = []
        for token in tokens:
            method, _, flag = token.partition(":")
            if flag not in ("", "oracle"):
                raise unknown_method(token, " (a learned one may end in :oracle)")
            entry = get_method(method)
            pairs.append((method, entry.oracle and (self.oracle or flag == "oracle")))
        if not pairs:
            raise BattleError(f"no methods given; valid: {', '.join(method_names())}")
        check_workers(self.workers)
        return pairs

    def seed_list(self) -> list[int]:
        try:
            seeds = [int(s) for s in self.seeds.split(",") if s.strip()]
        except ValueError:
            raise BattleError(f"bad seed list {self.seeds!r}; use e.g. 0,1,2") from None
        if not seeds:
            raise BattleError("no seeds given")
        return seeds


def _scenario(args: CompareArgs) -> Scenario:
    """The comparison's scenario, with ``--victim`` as its victim when given."""
    scenario = make_scenario(args.scenario, args.task, **scenario_options(args.scenario, args.goal))
    return replace(scenario, victim=args.victim) if args.victim else scenario


def _run(
    args: CompareArgs, method: str, oracle: bool, seed: int, run_dir: Path, show: bool
) -> None:
    """One run of the comparison, with the comparison's budget and overrides."""
    scenario = _scenario(args)
    episodes, steps, labels = _budget(args)
    run_one(
        scenario, method, oracle, seed, args.preset, run_dir, episodes, show, steps, labels,
        args.override, args.eps or None,
    )  # fmt: skip


def _tested(run_dir: Path, episodes: int, progress: bool) -> dict[str, Any]:
    """The run's test-protocol figures: RUN/test.json if it holds these episodes, else
    evaluated now (final adversary, env seed 1000 on, clean victim beside) and written there."""
    path = run_dir / TEST_FILE
    if path.is_file():
        figures: dict[str, Any] = read_json(path)["figures"]
        if figures["attack"]["episodes"] == episodes and figures["eval_seed"] == TEST_SEED:
            return figures
    result = eval_run(EvalRunArgs(run=str(run_dir), episodes=episodes, random=False,
                                  progress=progress))  # fmt: skip
    write_json(path, result)
    return dict(result["figures"])


def _one_job(args: CompareArgs, method: str, oracle: bool, seed: int, run_dir: str) -> str:
    """A worker process's job: one run with its share of the cores."""
    set_worker_threads(args.workers)
    _run(args, method, oracle, seed, Path(run_dir), False)
    return run_dir


def _budget(args: CompareArgs) -> tuple[int, int, int]:
    """Evaluation episodes, env steps and labels of every run (0: each preset's)."""
    if min(args.episodes, args.steps, args.labels, args.eps, args.test_episodes) < 0:
        raise BattleError(
            "episodes, steps, labels, eps and test episodes must be >= 0 (0: the preset's; "
            "test episodes 0: no test)"
        )
    return args.episodes, args.steps, args.labels


def compare(args: CompareArgs) -> dict[str, Any]:
    """Run every method x seed (skipping finished runs), then write the table and the plot."""
    methods, seeds = args.method_list(), args.seed_list()
    episodes, steps, labels = _budget(args)
    scenario = _scenario(args)  # a bad scenario, task or victim fails here, and
    if scenario.victim is None:
        raise BattleError(f"scenario {args.scenario!r} has no zoo victim: give --victim")
    probe = scenario.make_env(0)
    check_fits(load_victim(scenario.victim), *space_dims(probe), where=scenario.description)
    probe.close()
    for method, oracle in methods:  # a bad override here, before any run starts
        if get_method(method).learns:
            learned_config(method, oracle, 0, args.preset, episodes, steps, labels, args.override)
    out = Path(args.out)
    claim_folder(out, "comparison", has_force=False)  # never over a run, victim or sweep
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, str] = {}
    todo = []
    for method, oracle in methods:
        for seed in seeds:
            run_dir = out / run_name(method, seed, oracle)
            if (run_dir / "result.json").is_file():
                runs[run_dir.name] = "skipped (result.json exists)"
            else:
                todo.append((method, oracle, seed, run_dir))
                runs[run_dir.name] = "ran"
    if args.workers == 1:
        for method, oracle, seed, run_dir in todo:
            _run(args, method, oracle, seed, run_dir, args.progress)
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            jobs = [pool.submit(_one_job, args, m, o, s, str(d)) for m, o, s, d in todo]
            for job in as_completed(jobs):
                job.result()  # a failed run stops the comparison with its error
    records: dict[str, list[dict[str, Any]]] = {}
    for method, oracle in methods:
        label = report_label(method, oracle)
        for seed in seeds:
            run_dir = out / run_name(method, seed, oracle)
            record = read_json(run_dir / "result.json")
            if args.test_episodes:
                record["test"] = _tested(run_dir, args.test_episodes, args.progress)
            records.setdefault(label, []).append(record)
    rows = summarise(records)
    extra = "".join(f", {n} {v}" for n, v in (("steps", args.steps), ("labels", args.labels)) if v)
    extra += f", {args.override}" if args.override else ""
    extra += f", eps {args.eps:g}" if args.eps else ""
    extra += f", victim {args.victim}" if args.victim else ""
    title = f"{args.scenario} {args.task} ({args.preset}{extra}, seeds {args.seeds})"
    table = format_comparison(rows, title)
    write_text(out / "comparison.md", table)
    plot = plot_comparison(records, out / "comparison.png", title)
    return {
        "rows": rows,
        "runs": runs,
        "table": str(out / "comparison.md"),
        "plot": str(plot) if plot else None,
    }
