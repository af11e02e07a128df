"""``compare``: BATTLE against SA-RL, PA-AD and Random on one scenario, over seeds.

Each method x seed runs sequentially into ``out/<method>-seed<s>`` (learned methods with
``oracle`` into ``out/<method>-oracle-seed<s>``, so oracle and preference runs never mix); a
folder that already holds ``result.json`` is skipped (a killed comparison resumes, and an
unfinished run resumes from its checkpoint). Then ``out/comparison.md`` (the table of
:func:`format_comparison`) and ``out/comparison.png`` (headline success against env steps,
mean and std over seeds, from each run's ``result.json`` curve) are written.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from battle.attacks.base import RandomAttack, evaluate_attack
from battle.attacks.battle import battle_preset, train_battle
from battle.attacks.pa_ad import train_pa_ad
from battle.attacks.records import write_record
from battle.attacks.rl_config import RLAttackConfig, rl_attack_preset
from battle.attacks.sa_rl import train_sa_rl
from battle.envs.scenarios import Scenario, make_scenario
from battle.errors import BattleError
from battle.utils.checkpoint import read_json, write_json
from battle.utils.logging import MetricsLog
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import load_victim

METHODS = ("battle", "sa-rl", "pa-ad", "random")


@dataclass(frozen=True)
class CompareArgs:
    """Run several attacks x seeds on one scenario and tabulate and plot their success."""

    scenario: str = "opposite"
    """Scenario family: manipulation or opposite."""
    task: str = "door-unlock"
    """Task (opposite: the target task; the victim is its opposite's)."""
    methods: str = "battle,sa-rl,pa-ad,random"
    """Comma-separated methods among battle, sa-rl, pa-ad, random."""
    oracle: bool = False
    """Learned methods use the teacher's true target reward instead of preferences."""
    seeds: str = "0,1,2"
    """Comma-separated seeds (one run per method and seed)."""
    preset: str = "cpu"
    """paper, cpu or tiny (each method's preset of that name)."""
    out: str = "runs/compare"
    """Folder of the runs, comparison.md and comparison.png."""
    episodes: int = 0
    """Evaluation episodes of every attack; 0 keeps each preset's attack_eval_episodes."""
    progress: bool = False
    """Show progress bars."""

    def method_list(self) -> list[str]:
        methods = [m.strip() for m in self.methods.split(",") if m.strip()]
        bad = [m for m in methods if m not in METHODS]
        if bad or not methods:
            raise BattleError(f"unknown method(s) {bad}; valid: {', '.join(METHODS)}")
        return methods

    def seed_list(self) -> list[int]:
        try:
            seeds = [int(s) for s in self.seeds.split(",") if s.strip()]
        except ValueError:
            raise BattleError(f"bad seed list {self.seeds!r}; use e.g. 0,1,2") from None
        if not seeds:
            raise BattleError("no seeds given")
        return seeds


def run_name(method: str, seed: int, oracle: bool) -> str:
    """The run folder's name of ``method`` and ``seed``."""
    suffix = "-oracle" if oracle and method != "random" else ""
    return f"{method}{suffix}-seed{seed}"


def _rl_config(args: CompareArgs, seed: int) -> RLAttackConfig:
    config = rl_attack_preset(args.preset, oracle=args.oracle)
    config = replace(config, pebble=replace(config.pebble, seed=seed))
    if args.episodes:
        config = replace(config, attack_eval_episodes=args.episodes)
    return config


def run_random(scenario: Scenario, args: CompareArgs, seed: int, out_dir: Path) -> None:
    """Evaluate the Random baseline (no training) and write its result.json."""
    started = time.time()
    config = _rl_config(args, seed)
    seed_everything(seed)
    device = resolve_device(config.pebble.device)
    victim = load_victim(scenario.victim, device)
    env = scenario.make_env(seed)
    obs_dim = int(np.prod(env.observation_space.shape or (0,)))
    env.close()
    attack = RandomAttack(config.threat, obs_dim, seed)
    report = evaluate_attack(
        scenario,
        victim,
        attack,
        config.attack_eval_episodes,
        seed=seed + 20_000,
        show_progress=args.progress,
        max_steps=config.pebble.max_episode_steps,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.jsonl").unlink(missing_ok=True)
    with MetricsLog(out_dir / "metrics.jsonl") as log:
        log.write(0, **{"eval/attack_success": report.attack.headline(scenario.headline)})
    write_json(out_dir / "summary.json", {"method": "random", "report": report.summary()})
    eps, norm = config.threat.eps, config.threat.norm
    wall = round(time.time() - started, 1)
    write_record(out_dir, "random", {}, scenario, eps, norm, seed, args.preset, 0, 0, report, wall)


def run_one(scenario: Scenario, args: CompareArgs, method: str, seed: int, out_dir: Path) -> None:
    """Train (or evaluate) one method with one seed into ``out_dir``."""
    show = args.progress
    if method == "random":
        run_random(scenario, args, seed, out_dir)
    elif method == "battle":
        config = battle_preset(args.preset)
        pebble = replace(config.pebble, seed=seed, oracle=args.oracle or config.pebble.oracle)
        config = replace(config, pebble=pebble)
        if args.episodes:
            config = replace(config, attack_eval_episodes=args.episodes)
        train_battle(scenario, config, out_dir, show_progress=show, preset=args.preset)
    else:
        train = train_sa_rl if method == "sa-rl" else train_pa_ad
        train(scenario, _rl_config(args, seed), out_dir, show_progress=show, preset=args.preset)


def _headline_success(record: dict[str, Any]) -> float:
    key = "final_success_any_step" if record["headline"] == "any" else "final_success_last_step"
    return float(record[key])


def summarise(records: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per method: mean and std of the final headline success over seeds, and costs."""
    rows = []
    for method, recs in records.items():
        success = np.asarray([_headline_success(r) for r in recs], dtype=np.float64)
        rows.append(
            {
                "method": method,
                "seeds": len(recs),
                "success_mean": float(success.mean()),
                "success_std": float(success.std()),
                "labels": float(np.mean([r["labels_used"] for r in recs])),
                "env_steps": float(np.mean([r["env_steps"] for r in recs])),
                "wall_clock_s": float(np.mean([r["wall_clock_s"] for r in recs])),
            }
        )
    return rows


def format_comparison(rows: list[dict[str, Any]], title: str = "") -> str:
    """The comparison as a Markdown table (success in %, mean ± std over seeds)."""
    lines = [f"# {title}", ""] if title else []
    lines += [
        "| method | seeds | final success (%) | labels used | env steps | wall-clock (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['seeds']} | {100 * r['success_mean']:.1f} ± "
            f"{100 * r['success_std']:.1f} | {r['labels']:.0f} | {r['env_steps']:.0f} | "
            f"{r['wall_clock_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def plot_comparison(records: dict[str, list[dict[str, Any]]], out: Path, title: str) -> Path | None:
    """Success against env steps, mean ± std over seeds per method (None without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for method, recs in records.items():
        curves = [np.asarray(r["curve"], dtype=np.float64).reshape(-1, 2) for r in recs]
        curves = [c for c in curves if len(c)]
        if not curves:
            continue
        steps = np.unique(np.concatenate([c[:, 0] for c in curves]))
        if len(steps) == 1 or all(r["env_steps"] == 0 for r in recs):  # untrained: a level
            ax.axhline(float(np.mean([c[:, 1].mean() for c in curves])), ls="--", label=method)
            continue
        ys = np.stack([np.interp(steps, c[:, 0], c[:, 1]) for c in curves])
        mean, std = ys.mean(0), ys.std(0)
        ax.plot(steps, mean, label=method)
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("attack success")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def compare(args: CompareArgs) -> dict[str, Any]:
    """Run every method x seed (skipping finished runs), then write the table and the plot."""
    methods, seeds = args.method_list(), args.seed_list()
    scenario = make_scenario(args.scenario, args.task)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records: dict[str, list[dict[str, Any]]] = {}
    runs: dict[str, str] = {}
    for method in methods:
        label = f"{method} (oracle)" if args.oracle and method != "random" else method
        for seed in seeds:
            run_dir = out / run_name(method, seed, args.oracle)
            if not (run_dir / "result.json").is_file():
                run_one(scenario, args, method, seed, run_dir)
                runs[run_dir.name] = "ran"
            else:
                runs[run_dir.name] = "skipped (result.json exists)"
            records.setdefault(label, []).append(read_json(run_dir / "result.json"))
    rows = summarise(records)
    title = f"{args.scenario} {args.task} ({args.preset}, seeds {args.seeds})"
    table = format_comparison(rows, title)
    (out / "comparison.md").write_text(table)
    plot = plot_comparison(records, out / "comparison.png", title)
    return {
        "rows": rows,
        "runs": runs,
        "table": str(out / "comparison.md"),
        "plot": str(plot) if plot else None,
    }
