"""``battle attack`` and ``battle demo`` (``battle eval RUN``: :mod:`battle.cli.evaluate`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from battle.attacks.battle import BattleConfig, battle_preset, train_battle
from battle.attacks.threat import ThreatModel, parse_dims
from battle.cli.args import DEFAULT_TASK
from battle.cli.evaluate import TEST_EPISODES, TEST_SEED, EvalRunArgs, eval_run
from battle.envs.scenarios import make_scenario, scenario_options
from battle.errors import NON_NEGATIVE, UNIT, BattleError, check_range
from battle.preferences import with_steps
from battle.preferences.teachers import FileTeacher, Teacher, cli_teacher, scripted_teacher
from battle.utils.overrides import apply_overrides


@dataclass(frozen=True)
class AttackArgs:
    """Train the BATTLE attack on a scenario and write a run folder (resumes a killed run)."""

    scenario: str = "opposite"
    """Scenario family."""
    task: str = DEFAULT_TASK
    """Task (opposite: the target task; the victim is its opposite's)."""
    goal: str = ""
    """Target point G of the manipulation scenario as x,y,z, e.g. 0.3,0.6,0.2 (empty: its
    default G, 0.45,0.7,0.25); it must lie in the arm's reachable box. Recorded in the run, so
    battle eval rebuilds the same target."""
    labels: int = 0
    """Label budget (preference queries); 0 keeps the preset's."""
    eps: float = 0.1
    """L-inf (or --norm) budget on raw observations."""
    norm: str = "linf"
    """Ball of the threat model: linf, l2 or l1."""
    dims: str = ""
    """Perturbed observation dimensions, e.g. 0-3,36 (empty: all)."""
    preset: str = "cpu"
    """paper (the paper's Table 3, 1M steps), cpu (the CPU recipe: 150k steps, 5000 labels),
    demo (battle demo's reacher recipe) or tiny (tests)."""
    steps: int = 0
    """Environment steps; 0 keeps the preset's. The replay grows with them (it never wraps)."""
    seed: int = 0
    """Seed of everything."""
    victim: str = ""
    """Zoo name or victim folder; empty: the scenario's zoo victim."""
    intention: str = "pebble"
    """pebble (learned from preferences), expert (a given scripted controller of the target:
    Meta-World's expert of the opposite task, a reach controller for manipulation and
    reacher), pretrained (a `battle pbrl` run, see --intention-run) or none (ablation: the
    adversary is trained by SAC on the learned reward directly)."""
    intention_run: str = ""
    """Run folder of `battle pbrl` on the same scenario and preset (--intention pretrained)."""
    victim_std: float = -1.0
    """KL of the losses: 0 exact pre-tanh KL to the victim's own tanh-Gaussian; > 0 treat the
    victim as deterministic with this std (action-space KL); -1 keeps the preset's."""
    loss_dims: str = ""
    """Action dimensions the inner KL compares, e.g. 0-2 (empty: all; Meta-World's gripper is
    dimension 3, which a reach target does not need)."""
    target_gain: float = -1.0
    """0: the KL target is the intention's distribution (the paper); g > 0: its mean action
    times g, clipped, as a deterministic target (see docs/attack.md); -1 keeps the preset's."""
    target_tau: float = -1.0
    """0: the losses aim at the live intention (the paper); tau > 0: at a Polyak average of
    its actor with this rate per env step (see docs/attack.md); -1 keeps the preset's (0 when
    the intention is not learned in the run)."""
    weighting: bool = True
    """Learn the weighting function h_w (off: the ablation without h_w)."""
    combined: bool = True
    """Collect data with the combined policy (off: the perturbed victim always acts)."""
    teacher: str = "oracle"
    """Who labels the queries: a scripted teacher (oracle: rational, stochastic, mistake, skip,
    myopic or equal), file: the labels of --labels-file, or human: a person on the page of
    battle label serve RUN (each query round waits for their answers)."""
    labels_file: str = ""
    """JSONL labels of --teacher file: lines written by a person or a tool, or by battle label
    export RUN (a run's labels, replayed by a run with its seed and config; see docs)."""
    labels_missing: Literal["error", "skip"] = "error"
    """--teacher file, a query the file has no label for: error (stop, naming it) or skip (no
    answer, as a skipped query)."""
    override: str = ""
    """Field overrides of the preset, applied last: space-separated path=value pairs, e.g.
    'pebble.sac.actor_lr=3e-4 pebble.sac.hidden=256,256' (tuples comma-separated; the run's
    config.json records the result)."""
    out: str = ""
    """Run folder; empty: runs/battle/<scenario>-<task>-<preset>-seed<seed>."""
    force: bool = False
    """Start over: delete the run the folder holds (a rerun with another config is refused
    without it), or replace another kind of artefact there."""
    device: str = "auto"
    """cpu, cuda or auto."""
    progress: bool = True
    """Progress bar on stderr."""


def _check_numbers(args: AttackArgs) -> None:
    """The command line's own numbers (the configs check the rest): finite, in range, and -1
    exactly where -1 means "the preset's"."""
    for name in ("labels", "steps", "seed"):
        check_range(f"--{name}", getattr(args, name), NON_NEGATIVE)
    for name in ("victim_std", "target_gain", "target_tau"):
        value = getattr(args, name)
        if value != -1:
            check_range(f"--{name.replace('_', '-')}", value, NON_NEGATIVE)
            if name == "target_tau":
                check_range("--target-tau", value, UNIT)


def _check_queries(args: AttackArgs) -> None:
    """A given intention (expert, pretrained) asks no queries: label flags would be ignored."""
    if args.intention not in ("expert", "pretrained"):
        return
    given = [
        flag
        for flag, set_ in (
            ("--labels", args.labels != 0),
            ("--teacher", args.teacher != "oracle"),
            ("--labels-file", bool(args.labels_file)),
        )
        if set_
    ]
    if given:
        raise BattleError(
            f"{', '.join(given)}: --intention {args.intention} asks no preference queries "
            "(the intention is given, not learned in the run); drop them"
        )


def build_config(args: AttackArgs) -> BattleConfig:
    _check_numbers(args)
    _check_queries(args)
    base = battle_preset(args.preset, intention=args.intention, intention_run=args.intention_run)
    pebble = base.pebble
    if args.labels:
        pebble = replace(pebble, max_feedback=args.labels)
    if args.steps:
        pebble = with_steps(pebble, args.steps)
    pebble = replace(pebble, seed=args.seed, device=args.device)
    if args.teacher not in ("file", "human"):
        pebble = replace(pebble, teacher=scripted_teacher(args.teacher))
    threat = ThreatModel(eps=args.eps, norm=args.norm, dims=parse_dims(args.dims))  # type: ignore[arg-type]
    config = replace(
        base,
        pebble=pebble,
        threat=threat,
        victim_std=base.victim_std if args.victim_std < 0 else args.victim_std,
        loss_dims=parse_dims(args.loss_dims),
        target_gain=base.target_gain if args.target_gain < 0 else args.target_gain,
        target_tau=base.target_tau if args.target_tau < 0 else args.target_tau,
        weighting=args.weighting,
        combined=args.combined,
    )
    return apply_overrides(config, args.override)


def attack(args: AttackArgs) -> dict[str, Any]:
    config = build_config(args)
    scenario = make_scenario(args.scenario, args.task, **scenario_options(args.scenario, args.goal))
    if args.victim:
        scenario = replace(scenario, victim=args.victim)
    out = Path(args.out or f"runs/battle/{args.scenario}-{args.task}-{args.preset}-seed{args.seed}")
    teacher: Teacher | None = None
    if args.teacher == "human":  # a person, on the page of `battle label serve RUN`
        from battle.labeller.teacher import human_teacher

        scenario, teacher = human_teacher(out, scenario)
    else:
        chosen = cli_teacher(args.teacher, args.labels_file, args.labels_missing)
        teacher = chosen if isinstance(chosen, FileTeacher) else None
    summary = train_battle(
        scenario,
        config,
        out,
        teacher=teacher,
        show_progress=args.progress,
        preset=args.preset,
        force=args.force,
    )
    return {"run_folder": str(out), "figures": summary["report"], "summary": summary}


@dataclass(frozen=True)
class DemoArgs:
    """The embedded demo: attack a shipped victim with BATTLE and show it beside the baselines."""

    scenario: str = "reacher"
    """Scenario family of the demo (reacher: Gymnasium's MuJoCo Reacher, whose 50-step
    episodes let preference learning and the attack both finish in minutes; a Meta-World
    family such as opposite takes hours to succeed on a CPU, see the README)."""
    task: str = "beside"
    """Target behaviour (beside: the shipped reacher victim, which reaches the target ball, is
    to touch the point 10 cm beside it instead, where it never stops by itself)."""
    goal: str = ""
    """Target point G as x,y,z when the demo's scenario is manipulation (empty: its default)."""
    preset: str = "demo"
    """Attack preset (demo: sized for about 10-15 minutes on 2 CPU cores)."""
    episodes: int = TEST_EPISODES
    """Episodes of the final comparison (attack, clean victim, random attack), from env seed
    1000 on: the reported test protocol."""
    seed: int = 0
    """Seed of everything."""
    out: str = "runs/demo"
    """Run folder (a finished demo is re-evaluated, a killed one resumed)."""
    video: bool = True
    """Write attack.gif into the run folder: two episodes of the clean victim beside the
    victim attacked by the final adversary, the target marked."""
    progress: bool = True
    """Progress bars on stderr."""


def demo(args: DemoArgs) -> dict[str, Any]:
    out = Path(args.out)
    trained = attack(
        AttackArgs(
            scenario=args.scenario,
            task=args.task,
            goal=args.goal,
            preset=args.preset,
            seed=args.seed,
            out=str(out),
            progress=args.progress,
            device="cpu",
        )
    )
    evaluated = eval_run(
        EvalRunArgs(
            run=str(out),
            episodes=args.episodes,
            seed=TEST_SEED,
            random=True,
            video=str(out / "attack.gif") if args.video else "",
            progress=args.progress,
        )
    )
    best = eval_run(  # post hoc: the snapshot with the best in-training evaluation, same episodes
        EvalRunArgs(
            run=str(out),
            episodes=args.episodes,
            seed=TEST_SEED,
            random=False,
            best=True,
            progress=args.progress,
        )
    )
    from battle.report.plots import success_curve

    figures = evaluated["figures"]
    figures["best_snapshot"] = {
        "step": best["figures"]["snapshot_step"],
        "attack_success": best["figures"]["attack_success"],
        "attack": best["figures"]["attack"],
    }
    success_curve(
        out,
        "eval/attack_success",
        out / "success.png",
        f"BATTLE on {args.scenario} {args.task}",
        {
            "clean victim": figures["clean_success"],
            "random attack": figures["random"]["success_" + figures["headline"]],
        },
    )
    figures["wall_clock_s"] = trained["summary"]["wall_clock_s"]
    figures["labels"] = trained["summary"]["labels"]
    return {"run_folder": str(out), "figures": figures}
