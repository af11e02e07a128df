"""``battle robust train`` and ``battle robust eval``: ATLA-style robust training and the
paper's Table 1 evaluation (see docs/robust.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.errors import BattleError


@dataclass(frozen=True)
class RobustTrainArgs:
    """Train a SAC agent alternately with an attacker (ATLA): BATTLE-, SARL- or PAAD-ATLA."""

    attacker: str = "battle"
    """The attack the agent is trained against: battle, sa-rl or pa-ad."""
    task: str = "door-lock"
    """The agent's own Meta-World task; the attacks aim at its opposite."""
    preset: str = "cpu"
    """tiny (tests), cpu (a Table 1 task's sequence measured at 8.9 core-hours, docs/robust.md)
    or paper."""
    rounds: int | None = None
    """Rounds (agent phase, then attacker phase; the last round has no attacker phase);
    unset: the preset's."""
    agent_steps: int | None = None
    """Env steps of SAC per agent phase; unset: the preset's."""
    attacker_steps: int | None = None
    """Env steps per attacker phase; unset: the preset's."""
    attacker_labels: int | None = None
    """Label budget per attacker phase (0: the attack preset's); unset: the preset's."""
    attack_prob: float | None = None
    """Probability that an agent-phase episode is attacked; unset: the preset's (1.0)."""
    attack_episodes: int | None = None
    """Episodes of each attacker phase's own evaluation; unset: the preset's."""
    intention_run: str = ""
    """battle: a finished `battle pbrl` or `battle attack` run of the opposite scenario whose
    intention every round reuses; empty: learned once in the run folder."""
    intention_steps: int | None = None
    """battle: env steps of the intention learned here (0: the attack preset's); unset: the
    preset's."""
    oracle: bool = False
    """Attackers learn from the target's true reward instead of preferences."""
    seed: int = 0
    """Seed of the agent and the attackers."""
    device: str = "cpu"
    """cpu, cuda or auto (the agent)."""
    out: str = ""
    """Run folder; empty: runs/robust/<task>-<attacker>-<preset>-seed<seed>. The same command
    again resumes it."""
    progress: bool = True
    """Progress bars on stderr."""


_PRESET_FIELDS = (
    "rounds",
    "agent_steps",
    "attacker_steps",
    "attacker_labels",
    "attack_prob",
    "attack_episodes",
    "intention_steps",
)


def robust_train(args: RobustTrainArgs) -> dict[str, Any]:
    from battle.robust.atla import AGENT_DIR, train_robust
    from battle.robust.config import check_attacker, robust_preset

    check_attacker(args.attacker)
    overrides = {k: getattr(args, k) for k in _PRESET_FIELDS if getattr(args, k) is not None}
    config = robust_preset(
        args.preset,
        task=args.task,
        attacker=args.attacker,
        intention_run=args.intention_run,
        oracle=args.oracle,
        seed=args.seed,
        device=args.device,
        **overrides,
    )
    out = Path(args.out or f"runs/robust/{args.task}-{args.attacker}-{args.preset}-seed{args.seed}")
    summary = train_robust(config, out, show_progress=args.progress)
    return {"run_folder": str(out), "agent": str(out / AGENT_DIR), "summary": summary}


def format_train(r: dict[str, Any]) -> str:
    s = r["summary"]
    lines = [f"{s['model']} on {s['task']} (attacks aim at {s['target_task']}):"]
    for p in s["phases"]:
        if p["phase"] == "agent":
            success = "n/a" if p["success"] is None else f"{p['success']:.0%}"
            lines.append(
                f"  round {p['round']} agent: {p['episodes']} episodes, "
                f"{p['attacked_share']:.0%} attacked, train success {success}"
            )
        else:
            lines.append(
                f"  round {p['round']} attacker: target success {p['attack_success']:.0%} "
                f"(clean {p['clean_success']:.0%})"
            )
    lines.append(f"agent (a victim folder): {r['agent']}; {s['wall_clock_s']} s")
    return "\n".join(lines)


@dataclass(frozen=True)
class RobustEvalArgs:
    """Every agent against every attack trained fresh against it, plus none (Table 1)."""

    agents: str = ""
    """Comma-separated agents: `battle robust train` run folders, victim folders or zoo names
    (a vanilla agent; all of --task)."""
    task: str = "door-lock"
    """The agents' own task; the attacks aim at its opposite."""
    preset: str = "cpu"
    """tiny (tests), cpu or paper: the fresh attacks' preset and the evaluation's defaults."""
    methods: str = "battle,pa-ad,sa-rl"
    """Comma-separated attacks every agent meets, each trained fresh against it."""
    attack_steps: int | None = None
    """Env steps of each fresh attack (0: the attack preset's); unset: the preset's."""
    attack_labels: int | None = None
    """Label budget of each fresh attack (0: the attack preset's); unset: the preset's."""
    episodes: int | None = None
    """Deterministic test episodes per cell; unset: the preset's (100, as the paper)."""
    eval_seed: int | None = None
    """Env seed of the first test episode; unset: the preset's (1000)."""
    max_steps: int | None = None
    """Steps per test episode (0: Meta-World's 500); unset: the preset's."""
    intention_run: str = ""
    """A finished `battle pbrl` or `battle attack` run of the opposite scenario whose intention
    every fresh BATTLE attack reuses; empty: learned once in the output folder."""
    intention_steps: int | None = None
    """Env steps of the intention learned here (0: the attack preset's); unset: the preset's."""
    oracle: bool = False
    """Fresh attacks learn from the target's true reward instead of preferences."""
    seed: int = 0
    """Seed of the fresh attacks."""
    out: str = ""
    """Output folder; empty: runs/robust-eval/<task>-<preset>-seed<seed>."""
    progress: bool = True
    """Progress bars on stderr."""


_EVAL_FIELDS = (
    "attack_steps",
    "attack_labels",
    "episodes",
    "eval_seed",
    "max_steps",
    "intention_steps",
)


def robust_eval(args: RobustEvalArgs) -> dict[str, Any]:
    from battle.robust.config import eval_preset
    from battle.robust.evaluate import evaluate_robust

    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    if not agents:
        raise BattleError("give --agents: comma-separated robust runs, victim folders or zoo names")
    overrides = {k: getattr(args, k) for k in _EVAL_FIELDS if getattr(args, k) is not None}
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    config = eval_preset(
        args.preset,
        task=args.task,
        methods=methods,
        intention_run=args.intention_run,
        oracle=args.oracle,
        seed=args.seed,
        **overrides,
    )
    out = Path(args.out or f"runs/robust-eval/{args.task}-{args.preset}-seed{args.seed}")
    result = evaluate_robust(config, agents, out, show_progress=args.progress)
    return {"run_folder": str(out), **result}


def format_eval(r: dict[str, Any]) -> str:
    from battle.robust.evaluate import format_table

    folder = r["run_folder"]
    return f"{format_table(r)}\nwrote {folder}/robust_eval.json and {folder}/table1.md"


@dataclass(frozen=True)
class RobustMedianArgs:
    """Table 1 over seeds: each model's median agent by worst-case reward (ATLA's report)."""

    evals: str = ""
    """Comma-separated `battle robust eval` output folders (one per seed) of the same task,
    attacks and models."""
    out: str = ""
    """Folder for robust_median.json and table1-median.md (required)."""


def robust_median(args: RobustMedianArgs) -> dict[str, Any]:
    from battle.robust.median import format_median, median_table
    from battle.utils.checkpoint import read_json, write_json

    folders = [Path(f.strip()) for f in args.evals.split(",") if f.strip()]
    if not folders:
        raise BattleError("give --evals: comma-separated battle robust eval folders")
    if not args.out:
        raise BattleError("give --out: the folder for the median table")
    out = Path(args.out)
    for f in folders:
        if not (f / "robust_eval.json").is_file():
            raise BattleError(f"{f} has no robust_eval.json (not a finished battle robust eval)")
    result = median_table(
        [read_json(f / "robust_eval.json") for f in folders], [str(f) for f in folders]
    )
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "robust_median.json", result)
    (out / "table1-median.md").write_text(format_median(result))
    return {"run_folder": str(out), **result}


def format_median_result(r: dict[str, Any]) -> str:
    from battle.robust.median import format_median

    folder = r["run_folder"]
    return f"{format_median(r)}\nwrote {folder}/robust_median.json and {folder}/table1-median.md"
