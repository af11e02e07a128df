"""Plots from run folders (matplotlib, Agg backend): success curves and learned-vs-true reward."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from battle.errors import BattleError
from battle.utils.logging import read_metrics


def pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise BattleError("plots need matplotlib: pip install 'battle[plots]'") from None
    return plt


def success_curve(
    run_dir: Path, key: str, out: Path, title: str, baselines: dict[str, float] | None = None
) -> Path:
    """Plot ``key`` (a success rate in [0, 1]) of a run's metrics log against env steps."""
    rows = [r for r in read_metrics(run_dir / "metrics.jsonl") if r.get(key) is not None]
    if not rows:
        raise BattleError(f"{run_dir}/metrics.jsonl has no {key!r} rows to plot")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(
        [r["step"] for r in rows],
        [100 * r[key] for r in rows],
        marker="o",
        label=key.split("/")[-1],
    )
    styles = [("C1", "--"), ("C2", ":"), ("C3", "-.")]
    for (name, value), (color, style) in zip((baselines or {}).items(), styles, strict=False):
        ax.axhline(100 * value, color=color, linestyle=style, linewidth=1.2, label=name)
    ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def reward_traces(
    learned: Sequence[np.ndarray], true: Sequence[np.ndarray], out: Path, title: str
) -> Path:
    """Figure 9 style: learned and true reward over time for a few rollouts (min-max scaled)."""
    plt = pyplot()
    n = len(learned)
    fig, axes = plt.subplots(n, 1, figsize=(6, 1.9 * n), sharex=True, squeeze=False)

    def scale(x: np.ndarray) -> np.ndarray:
        span = float(np.ptp(x))
        return (x - x.min()) / span if span > 0 else np.zeros_like(x)

    for ax, lr, tr in zip(axes[:, 0], learned, true, strict=True):
        corr = (
            float(np.corrcoef(lr, tr)[0, 1]) if np.std(lr) > 0 and np.std(tr) > 0 else float("nan")
        )
        ax.plot(scale(np.asarray(tr)), label="true (teacher)", linewidth=1.2)
        ax.plot(scale(np.asarray(lr)), label="learned", linewidth=1.2)
        ax.set_ylabel("scaled r")
        ax.set_title(f"pearson {corr:.2f}", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("time step")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def draw_curves(
    ax: Any, records: dict[str, list[dict[str, Any]]], colors: dict[str, str] | None = None
) -> None:
    """Success against env steps on ``ax``, mean ± std over seeds per method: a line with a
    shaded band, or a grey level for a method that trained nothing (one evaluation).
    ``colors``: each method's colour (default: by its place in ``records``)."""
    levels = iter(["--", ":", "-."] * 3)  # untrained methods: grey levels, one style each
    colors = colors or {m: f"C{i % 10}" for i, m in enumerate(records)}
    for method, recs in records.items():
        curves = [np.asarray(r["curve"], dtype=np.float64).reshape(-1, 2) for r in recs]
        curves = [c for c in curves if len(c)]
        if not curves:
            continue
        steps = np.unique(np.concatenate([c[:, 0] for c in curves]))
        if len(steps) == 1 or all(r["env_steps"] == 0 for r in recs):  # untrained: a level
            level = float(np.mean([c[:, 1].mean() for c in curves]))
            ax.axhline(level, color="0.45", ls=next(levels), label=method)
            continue
        ys = np.stack([np.interp(steps, c[:, 0], c[:, 1]) for c in curves])
        mean, std = ys.mean(0), ys.std(0)
        ax.plot(steps, mean, label=method, color=colors[method])
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=colors[method])
    ax.set_ylim(-0.02, 1.02)


def plot_comparison(records: dict[str, list[dict[str, Any]]], out: Path, title: str) -> Path | None:
    """Success against env steps, mean ± std over seeds per method (None without matplotlib)."""
    try:
        plt = pyplot()
    except BattleError:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    draw_curves(ax, records)
    ax.set_xlabel("env steps")
    ax.set_ylabel("attack success")
    ax.set_title(textwrap.fill(title, 60), fontsize=10)  # long titles wrap, not clip
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_grid(
    panels: dict[str, dict[str, list[dict[str, Any]]]], out: Path, title: str, columns: int = 4
) -> Path | None:
    """The paper's Figure 4/5 layout: one panel per task (``panels``: title -> the records of
    each method), success against env steps, one legend (None without matplotlib)."""
    try:
        plt = pyplot()
    except BattleError:
        return None
    columns = max(1, min(columns, len(panels)))
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(
        rows, columns, figsize=(3.6 * columns, 2.9 * rows + 0.5), squeeze=False
    )
    methods = dict.fromkeys(m for records in panels.values() for m in records)
    colors = {m: f"C{i % 10}" for i, m in enumerate(methods)}
    for ax, (name, records) in zip(axes.flat, panels.items(), strict=False):
        draw_curves(ax, records, colors)
        ax.set_title(name, fontsize=10)
        ax.xaxis.set_major_locator(plt.MaxNLocator(4))
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k" if abs(x) >= 1000 else f"{x:g}")
    for ax in axes.flat[len(panels) :]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("attack success")
    for ax in axes[-1, :]:
        ax.set_xlabel("env steps")
    handles: dict[str, Any] = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=min(6, len(handles)))
    fig.suptitle(textwrap.fill(title, 100), fontsize=11)
    fig.tight_layout(rect=(0, 0.5 / (2.9 * rows + 0.5), 1, 1))
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
