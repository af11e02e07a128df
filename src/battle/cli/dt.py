"""``battle victim dataset`` and ``battle victim train-dt``: offline data and Decision
Transformer victims on MuJoCo locomotion (see docs/dt.md)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from battle.errors import BattleError


@dataclass(frozen=True)
class VictimDatasetArgs:
    """Roll a victim out on a MuJoCo robot into a local Minari-format dataset."""

    victim: str = ""
    """The victim that acts: a victim folder (e.g. a SAC victim of the robot) or a DT folder."""
    out: str = ""
    """New folder for the dataset."""
    robot: str = "halfcheetah"
    """halfcheetah or walker2d."""
    version: str = "v4"
    """gymnasium MuJoCo version: v4 (closer to D4RL's dynamics) or v5."""
    episodes: int = 100
    """Episodes to record."""
    seed: int = 0
    """Episode i resets with seed + i."""
    noise: float = 0.0
    """Std of Gaussian noise added to each action (more varied data than the victim's own)."""
    max_steps: int | None = None
    """Cut episodes after this many steps (default: the env's 1000)."""
    device: str = "cpu"
    """cpu or cuda."""


@dataclass(frozen=True)
class VictimTrainDTArgs:
    """Train a Decision Transformer victim on a Minari-format dataset and write its folder."""

    dataset: str = ""
    """Dataset folder (battle victim dataset, or a local Minari dataset)."""
    out: str = ""
    """New folder for the DT victim."""
    preset: Literal["original", "cpu", "tiny"] = "original"
    """original: context 20, embedding 128, 3 layers, 1 head, AdamW lr 1e-4, 10k warm-up steps,
    100k steps of batch 64 (about 13 h on a CPU core); cpu: the same for 10k steps with 1k
    warm-up (70 min measured on one core); tiny: tests."""
    steps: int | None = None
    """Gradient steps (default: the preset's)."""
    batch_size: int | None = None
    """Sub-trajectories per step (default: the preset's)."""
    context: int | None = None
    """Context length K (default: the preset's)."""
    lr: float | None = None
    """AdamW learning rate (default: the preset's)."""
    warmup_steps: int | None = None
    """Steps of linear learning-rate warm-up (default: the preset's)."""
    target_return: float | None = None
    """Return asked for at an episode start (default: the best return in the dataset)."""
    seed: int = 0
    """Seed of initialisation and batches."""
    eval_episodes: int = 5
    """Episodes of the env the dataset records, run by the trained DT (0: none)."""
    eval_seed: int = 1000
    """Seed of the first evaluation episode."""
    eval_max_steps: int | None = None
    """Cut evaluation episodes after this many steps (default: the env's 1000)."""
    progress: bool = True
    """Show a progress bar with the running loss on stderr."""


def _returns(trajs: list[Any]) -> np.ndarray:
    return np.asarray([float(t.rewards.sum()) for t in trajs])


def _normalised(env_id: str, returns: np.ndarray) -> float | None:
    from battle.victims.datasets import D4RL_SCORES

    scores = D4RL_SCORES.get(env_id.split("-")[0])
    if scores is None:
        return None
    return float(100.0 * (returns.mean() - scores[0]) / (scores[1] - scores[0]))


def _load_any_victim(ref: str, device: str) -> Any:
    from battle.victims import load_victim
    from battle.victims.dt import NORMALISATION, load_dt

    if (Path(ref) / NORMALISATION).is_file():
        return load_dt(Path(ref), device)
    return load_victim(ref, device)


def dataset(args: VictimDatasetArgs) -> dict[str, Any]:
    from battle.envs.locomotion import env_id, make_locomotion_env
    from battle.victims import check_fits
    from battle.victims.datasets import collect_dataset, load_trajectories
    from battle.victims.memory import MemoryVictim, MemoryWrapper

    if not args.victim or not args.out:
        raise BattleError("give --victim (the policy that acts) and --out (a new folder)")
    gym_id = env_id(args.robot, args.version)
    victim = _load_any_victim(args.victim, args.device)
    env = make_locomotion_env(args.robot, args.seed, args.version)
    check_fits(victim, 17, 6, f"the {gym_id} env")
    if isinstance(victim, MemoryVictim):
        env = MemoryWrapper(env, victim)
    try:
        collect_dataset(
            env,
            victim.act,
            Path(args.out),
            args.episodes,
            args.seed,
            args.noise,
            args.max_steps,
            dataset_id=f"{args.robot}-battle-v0",
            algorithm=f"battle victim {args.victim}",
        )
    finally:
        env.close()
    returns = _returns(load_trajectories(Path(args.out)))
    figures = {
        "env": gym_id,
        "episodes": len(returns),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "max_return": float(returns.max()),
        "d4rl_normalised": _normalised(gym_id, returns),
    }
    return {"run_folder": args.out, "figures": figures}


def format_dataset(r: dict[str, Any]) -> str:
    f = r["figures"]
    score = "" if f["d4rl_normalised"] is None else f", D4RL-normalised {f['d4rl_normalised']:.1f}"
    return (
        f"{f['episodes']} episodes of {f['env']} -> {r['run_folder']}: return "
        f"{f['mean_return']:.1f} ± {f['std_return']:.1f} (best {f['max_return']:.1f}{score})"
    )


def train_dt_victim(args: VictimTrainDTArgs) -> dict[str, Any]:
    from battle.evaluation.evaluate import run_episodes
    from battle.victims.datasets import dataset_env_id, load_trajectories
    from battle.victims.dt_train import CPU, TINY, DTConfig, train_dt
    from battle.victims.memory import MemoryWrapper

    if not args.dataset or not args.out:
        raise BattleError("give --dataset (a Minari-format folder) and --out (a new folder)")
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise BattleError(f"{out} is not empty; choose a new folder for the DT victim")
    base = {"original": DTConfig(), "cpu": CPU, "tiny": TINY}[args.preset]
    given: dict[str, Any] = {
        "steps": args.steps,
        "batch_size": args.batch_size,
        "context": args.context,
        "lr": args.lr,
        "warmup_steps": args.warmup_steps,
        "target_return": args.target_return,
    }
    config = replace(base, seed=args.seed, **{k: v for k, v in given.items() if v is not None})
    trajs = load_trajectories(Path(args.dataset))
    victim, losses = train_dt(trajs, config, out, show_progress=args.progress)
    figures: dict[str, Any] = {"steps": config.steps, "final_loss": losses[-1]}
    gym_id = dataset_env_id(Path(args.dataset))
    if args.eval_episodes > 0 and gym_id is not None:
        import gymnasium as gym

        env = MemoryWrapper(gym.make(gym_id), victim)
        try:
            result = run_episodes(
                env, victim.act, args.eval_episodes, args.eval_seed, args.eval_max_steps
            )
        finally:
            env.close()
        figures.update(
            env=gym_id,
            eval_episodes=args.eval_episodes,
            eval_mean_return=result.mean_env_return,
            dataset_mean_return=float(_returns(trajs).mean()),
            target_return=victim.target_return,
        )
    return {"run_folder": str(out), "figures": figures}


def format_train_dt(r: dict[str, Any]) -> str:
    f = r["figures"]
    text = f"DT victim -> {r['run_folder']}: {f['steps']} steps, final loss {f['final_loss']:.4f}"
    if "eval_mean_return" in f:
        text += (
            f"; {f['env']} return {f['eval_mean_return']:.1f} over {f['eval_episodes']} "
            f"episodes (data {f['dataset_mean_return']:.1f}, target {f['target_return']:.1f})"
        )
    return text
