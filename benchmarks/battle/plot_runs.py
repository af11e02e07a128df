"""Success vs env steps of any BATTLE runs, with the clean victim's and random attack's levels.

    python benchmarks/battle/plot_runs.py OUT.png RUN [RUN ...] [--key any|last] [--title T]

Left: each run's in-training attack success (its evaluations, any step or last step); right:
its intention policy's own success. Grey levels: the clean victim's and the random attack's
rate on the same key, from each run's ``eval30-final.json`` (the 30-episode test), averaged.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from battle.report.plots import pyplot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--key", choices=("any", "last"), default="any")
    parser.add_argument("--title", default="BATTLE: perturbed victim")
    args = parser.parse_args()
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    clean, random = [], []
    for i, run in enumerate(args.runs):
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        evals = [r for r in rows if f"eval/attack_success_{args.key}" in r]
        steps = [r["step"] for r in evals]
        keys = (f"eval/attack_success_{args.key}", "eval/intention_success")
        for ax, key in zip(axes, keys, strict=True):
            if all(key in r for r in evals):  # no intention panel for --intention none runs
                ax.plot(steps, [100 * r[key] for r in evals], f"C{i % 10}-o", ms=3, label=run.name)
        test = run / "eval30-final.json"
        if test.is_file():
            figures = json.loads(test.read_text())["figures"]
            clean.append(figures["clean"][f"success_{args.key}"])
            random.append(figures["random"][f"success_{args.key}"])
    for ax in axes:
        if clean:
            ax.axhline(100 * sum(clean) / len(clean), color="0.45", ls="--", label="clean victim")
            ax.axhline(100 * sum(random) / len(random), color="0.45", ls=":", label="random attack")
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k")
        ax.set_ylim(-5, 105)
    axes[0].set_ylabel(f"success, {args.key} step (%)")
    axes[0].set_title(args.title, fontsize=10)
    axes[1].set_title("intention policy alone", fontsize=10)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(args.out)


if __name__ == "__main__":
    main()
