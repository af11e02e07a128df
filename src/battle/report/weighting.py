"""What the weighting function h_w learned (the paper's Figure 7) for one BATTLE run folder.

1. *Trajectory weights* (7a, 7b): for each adversary snapshot (saved at every in-training
   evaluation), roll out episodes of the perturbed victim and score every visited state with
   the run's final h_w. A trajectory's weight vector is its per-step raw weights h_w(s_t)
   (raw: the softplus output before the batch normalisation the inner loss applies, so
   weights are comparable across trajectories; short episodes are padded with their last
   weight). The vectors are embedded with t-SNE (scikit-learn) and coloured by snapshot and
   by success, and the mean weight per snapshot is tabulated against success.
2. *Heat map* (7c): weights over the effector's planar positions of all rollouts, with the
   final snapshot's first trajectory drawn from its start (red) and the scenario's marks
   (for manipulation the target point G; yellow stars).
3. *Exploration* (7d, optional): the effector positions of the data each run collected (its
   PEBBLE query pool: the last 100 episodes), for this run and a second one (typically the
   ablation without intention policy), start (green) and marks.

Positions come from the scenario (:meth:`Scenario.effector`): Meta-World's gripper (x, y)
(observation dims 0-1); for reacher the fingertip in the aim point's frame, so episodes with
different targets share one figure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from battle.attacks.base import attacked_policy
from battle.attacks.battle import SNAPSHOTS
from battle.attacks.config import BattleConfig
from battle.attacks.saved import load_attack
from battle.attacks.weighting import WeightNet
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.evaluation.evaluate import run_episodes
from battle.report.plots import pyplot
from battle.utils.checkpoint import config_from_dict, load_weights, read_json, write_json
from battle.utils.runs import latest_checkpoint


def _snapshots(run: Path) -> list[Path]:
    found = sorted((run / SNAPSHOTS).glob("step*")) if (run / SNAPSHOTS).is_dir() else []
    if not found:
        raise BattleError(f"{run} has no adversary snapshots ({SNAPSHOTS}/): rerun it with evals")
    return found


def _weight_net(run: Path, obs_dim: int) -> WeightNet:
    config = config_from_dict(BattleConfig, read_json(run / "config.json"), f"{run}/config.json")
    ckpt = latest_checkpoint(run)
    if ckpt is None:
        raise BattleError(f"{run} has no checkpoint yet")
    net = WeightNet(obs_dim, config.weight_hidden)
    load_weights(ckpt / "weighting.safetensors", net)
    return net.eval()


def _padded(rows: list[np.ndarray]) -> np.ndarray:
    length = max(len(r) for r in rows)
    return np.stack([np.concatenate([r, np.full(length - len(r), r[-1])]) for r in rows])


def trajectory_weights(run: Path, episodes: int, seed: int) -> dict[str, Any]:
    """Roll out every snapshot's perturbed victim; per-trajectory weights, success, positions."""
    trajectories: list[np.ndarray] = []
    weights: list[np.ndarray] = []
    steps: list[int] = []
    success: list[bool] = []
    net: WeightNet | None = None
    for snap in _snapshots(run):
        scenario, victim, adversary = load_attack(run, checkpoint=snap)
        net = net or _weight_net(run, victim.obs_dim)
        observed: list[np.ndarray] = []
        env = scenario.make_env(seed)
        try:
            result = run_episodes(
                env, attacked_policy(victim, adversary), episodes, seed, observations=observed
            )
        finally:
            env.close()
        with torch.no_grad():
            for obs in observed:
                weights.append(net(torch.as_tensor(obs)).numpy())
        trajectories += observed
        steps += [int(snap.name.removeprefix("step"))] * episodes
        success += [bool(r[scenario.headline]) for r in result.per_episode]
    return {
        "scenario": scenario,
        "trajectories": trajectories,
        "weights": weights,
        "steps": np.array(steps),
        "success": np.array(success),
    }


def _tsne(matrix: np.ndarray, seed: int) -> np.ndarray:
    try:
        from sklearn.manifold import TSNE
    except ImportError:
        raise BattleError(
            "the t-SNE plot needs scikit-learn: pip install 'battle[analysis]'"
        ) from None
    if len(matrix) < 3:
        raise BattleError("t-SNE needs at least 3 trajectories: raise --episodes")
    perplexity = float(min(10, len(matrix) - 1))
    return TSNE(2, perplexity=perplexity, random_state=seed, init="pca").fit_transform(matrix)


def _mark(ax: Any, scenario: Scenario) -> None:
    """The scenario's fixed points (yellow stars, each labelled) and its axis labels."""
    for (label, (x, y)), marker in zip(scenario.marks.items(), ("*", "P", "X"), strict=False):
        ax.scatter(x, y, marker=marker, color="yellow", edgecolor="k", s=160, zorder=3, label=label)
    ax.set_xlabel(scenario.effector_axes[0])
    ax.set_ylabel(scenario.effector_axes[1])


def plot_weights(data: dict[str, Any], out: Path, seed: int) -> list[Path]:
    """The t-SNE panels (7b) and the heat map of weights over gripper positions (7c)."""
    plt = pyplot()
    matrix = _padded(data["weights"])
    emb = _tsne(matrix, seed)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    sc = axes[0].scatter(emb[:, 0], emb[:, 1], c=data["steps"], cmap="viridis", s=25)
    fig.colorbar(sc, ax=axes[0], label="snapshot (env steps)")
    axes[0].set_title("trajectory weights (t-SNE) by snapshot", fontsize=9)
    ok = data["success"]
    axes[1].scatter(emb[~ok, 0], emb[~ok, 1], c="C0", s=25, label="attack failed")
    axes[1].scatter(emb[ok, 0], emb[ok, 1], c="C3", s=25, label="attack succeeded")
    axes[1].set_title("by success", fontsize=9)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    tsne_png = out / "weights_tsne.png"
    fig.savefig(tsne_png, dpi=120)
    plt.close(fig)

    scenario = data["scenario"]
    paths = [scenario.effector(t) for t in data["trajectories"]]
    xy = np.concatenate(paths)
    w = np.concatenate(data["weights"])
    fig, ax = plt.subplots(figsize=(5, 4.2))
    hb = ax.hexbin(xy[:, 0], xy[:, 1], C=w, gridsize=30, reduce_C_function=np.mean, cmap="magma")
    fig.colorbar(hb, ax=ax, label="mean h_w(s)")
    last = paths[int(np.argmax(data["steps"]))]  # the final snapshot's first episode
    ax.plot(last[:, 0], last[:, 1], color="cyan", linewidth=1, label="a final-snapshot episode")
    ax.scatter(last[0, 0], last[0, 1], color="red", s=40, zorder=3, label="start")
    _mark(ax, scenario)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    heat_png = out / "weights_heatmap.png"
    fig.savefig(heat_png, dpi=120)
    plt.close(fig)
    return [tsne_png, heat_png]


def visited_positions(run: Path, scenario: Scenario) -> np.ndarray:
    """Effector positions of the episodes a run collected (its saved PEBBLE query pool)."""
    from safetensors.numpy import load_file

    ckpt = latest_checkpoint(run)
    if ckpt is None or not (ckpt / "episodes.safetensors").is_file():
        raise BattleError(f"{run} has no saved query pool (checkpoint/episodes.safetensors)")
    obs = load_file(str(ckpt / "episodes.safetensors")).get("obs")
    if obs is None or len(obs) == 0:
        raise BattleError(f"{run}'s query pool is empty")
    return scenario.effector(np.asarray(obs, dtype=float).reshape(-1, obs.shape[-1]))


def plot_exploration(runs: dict[str, Path], scenario: Scenario, out: Path) -> Path:
    """Figure 7d: the effector positions each run's data covered."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4.2))
    for (label, run), color in zip(runs.items(), ("C3", "C0", "C2"), strict=False):
        xy = visited_positions(run, scenario)
        ax.scatter(xy[:, 0], xy[:, 1], s=2, alpha=0.3, color=color, label=label)
    start = visited_positions(next(iter(runs.values())), scenario)[0]
    ax.scatter(start[0], start[1], color="green", s=50, zorder=3, label="start")
    _mark(ax, scenario)
    legend = ax.legend(fontsize=7)
    for handle in legend.legend_handles[: len(runs)]:  # the point clouds' tiny markers
        handle.set_sizes([20])
        handle.set_alpha(1.0)
    fig.tight_layout()
    path = out / "exploration.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def analyse_weighting(
    run: Path, out: Path, episodes: int = 4, seed: int = 0, compare: Path | None = None
) -> dict[str, Any]:
    """Write the Figure 7 plots and ``weighting.json`` (mean weights by snapshot) into ``out``."""
    if episodes < 1:
        raise BattleError(f"episodes must be >= 1, got {episodes}")
    out.mkdir(parents=True, exist_ok=True)
    data = trajectory_weights(run, episodes, seed)
    plots = plot_weights(data, out, seed)
    if compare is not None:
        plots.append(plot_exploration({"BATTLE": run, "compared": compare}, data["scenario"], out))
    means = np.array([w.mean() for w in data["weights"]])
    table = []
    for step in sorted(set(data["steps"].tolist())):
        mask = data["steps"] == step
        table.append(
            {
                "snapshot_step": step,
                "success": float(data["success"][mask].mean()),
                "mean_weight": float(means[mask].mean()),
            }
        )
    ok = data["success"]
    summary = {
        "run": str(run),
        "episodes_per_snapshot": episodes,
        "snapshots": table,
        "mean_weight_successful": float(means[ok].mean()) if ok.any() else None,
        "mean_weight_failed": float(means[~ok].mean()) if (~ok).any() else None,
        "plots": [str(p) for p in plots],
    }
    write_json(out / "weighting.json", summary)
    return summary
