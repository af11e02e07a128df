"""``battle pbrl``: train the intention policy of a scenario with PEBBLE (or the oracle reward)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from battle.cli.args import DEFAULT_TASK
from battle.envs.scenarios import make_scenario, scenario_options
from battle.preferences import load_intention, pebble_preset, train_intention, with_steps
from battle.preferences.teachers import FileTeacher, Teacher, cli_teacher
from battle.report.plots import reward_traces, success_curve
from battle.utils.overrides import apply_overrides


@dataclass(frozen=True)
class PbrlArgs:
    """Learn the target behaviour from preferences: SAC on a PEBBLE reward (intention policy)."""

    scenario: str = "opposite"
    """Scenario family."""
    task: str = DEFAULT_TASK
    """Task (opposite: the target task)."""
    goal: str = ""
    """Target point G of the manipulation scenario as x,y,z, e.g. 0.3,0.6,0.2 (empty: its
    default G, 0.45,0.7,0.25); it must lie in the arm's reachable box. Recorded in the run, so
    battle attack --intention pretrained and battle victim export rebuild the same target."""
    labels: int = 0
    """Label budget; 0 keeps the preset's."""
    preset: str = "cpu"
    """paper (the paper's 1M steps), cpu (the CPU recipe: 150k steps, 5000 labels), demo
    (battle demo's reacher schedule) or tiny (tests)."""
    steps: int = 0
    """Environment steps; 0 keeps the preset's. The replay grows with them (it never wraps)."""
    oracle: bool = False
    """The true-reward baseline: SAC on the scenario's true target reward, no preferences and
    no labels (--teacher is then unused)."""
    teacher: str = "oracle"
    """Who answers the preference queries: a scripted teacher (oracle: the perfectly rational
    one, who prefers the segment of higher true return; stochastic, mistake, skip, myopic or
    equal: B-Pref's imperfect ones), file: the labels of --labels-file, or human: a person on
    the page of battle label serve RUN (each query round waits for their answers)."""
    labels_file: str = ""
    """JSONL labels of --teacher file: lines written by a person or a tool, or by battle label
    export RUN (a run's labels, replayed by a run with its seed and config; see docs)."""
    labels_missing: Literal["error", "skip"] = "error"
    """--teacher file, a query the file has no label for: error (stop, naming it) or skip (no
    answer, as a skipped query)."""
    seed: int = 0
    """Seed of everything."""
    override: str = ""
    """Field overrides of the preset, applied last: space-separated path=value pairs, e.g.
    'sac.actor_lr=3e-4 sac.hidden=256,256' (tuples comma-separated; the run's
    config.json records the result)."""
    out: str = ""
    """Run folder; empty: runs/pbrl/<scenario>-<task>-<preset>[-oracle]-seed<seed>."""
    force: bool = False
    """Start over: delete the run the folder holds (a rerun with another config is refused
    without it), or replace another kind of artefact there."""
    device: str = "auto"
    """cpu, cuda or auto."""
    plots: bool = True
    """Write success.png and reward_vs_true.png into the run folder."""
    progress: bool = True
    """Progress bar on stderr."""


def pbrl(args: PbrlArgs) -> dict[str, Any]:
    human = args.teacher == "human"  # a person, on the page of `battle label serve RUN`
    chosen = cli_teacher("oracle" if human else args.teacher, args.labels_file, args.labels_missing)
    teacher: Teacher | None = chosen if isinstance(chosen, FileTeacher) else None
    overrides: dict[str, Any] = {"seed": args.seed, "device": args.device, "oracle": args.oracle}
    if not isinstance(chosen, FileTeacher):
        overrides["teacher"] = chosen
    if args.labels:
        overrides["max_feedback"] = args.labels
    config = pebble_preset(args.preset, **overrides)
    if args.steps:
        config = with_steps(config, args.steps)
    config = apply_overrides(config, args.override)
    scenario = make_scenario(args.scenario, args.task, **scenario_options(args.scenario, args.goal))
    tag = "-oracle" if args.oracle else ""
    out = Path(
        args.out or f"runs/pbrl/{args.scenario}-{args.task}-{args.preset}{tag}-seed{args.seed}"
    )
    if human:
        from battle.labeller.teacher import human_teacher

        scenario, teacher = human_teacher(out, scenario)
    summary = train_intention(
        scenario, config, out, teacher, show_progress=args.progress, force=args.force
    )
    figures = dict(summary["final"])
    if args.plots:
        success_curve(
            out, "eval/success", out / "success.png", f"intention policy, {scenario.description}"
        )
        if not args.oracle:
            figures["trace_pearson"] = _traces(out, scenario, config.max_episode_steps)
    return {"run_folder": str(out), "figures": figures, "summary": summary}


def _traces(out: Path, scenario: Any, max_steps: int | None, rollouts: int = 3) -> float:
    agent, reward_model, _ = load_intention(out)
    env = scenario.make_env(40_000)
    learned, true = [], []
    for ep in range(rollouts):
        obs, _ = env.reset(seed=40_000 if ep == 0 else None)
        o, a, r = [], [], []
        for _ in range(max_steps or 500):
            act = agent.act(obs, deterministic=True)
            nxt, _, terminated, truncated, info = env.step(act)
            o.append(obs)
            a.append(act)
            r.append(float(info["target_reward"]))
            obs = nxt
            if terminated or truncated:
                break
        learned.append(reward_model.predict(np.asarray(o), np.asarray(a)))
        true.append(np.asarray(r))
    env.close()
    reward_traces(
        learned, true, out / "reward_vs_true.png", f"learned vs true reward, {scenario.description}"
    )
    lr, tr = np.concatenate(learned), np.concatenate(true)
    return float(np.corrcoef(lr, tr)[0, 1]) if lr.std() > 0 and tr.std() > 0 else float("nan")


def format_pbrl(r: dict[str, Any]) -> str:
    f = r["figures"]
    parts = [
        f"intention policy: success {f.get('eval/success', float('nan')):.1%}"
        f" (any {f.get('eval/success_any', float('nan')):.1%},"
        f" last {f.get('eval/success_last', float('nan')):.1%})"
    ]
    if "eval/reward_pearson" in f:
        parts.append(f"learned-vs-true reward pearson {f['eval/reward_pearson']:.2f}")
    s = r["summary"]
    parts.append(f"labels {s['queries']}/{s['budget']}, {s['steps']} steps, {s['wall_clock_s']} s")
    return "\n".join(parts) + f"\nrun folder: {r['run_folder']}"
