"""Success vs env steps of faucet-close runs (every seed that has a test), clean and random levels.

    .venv/bin/python benchmarks/battle/plot_faucet_close_demo150k.py [PREFIX]

PREFIX names the runs ``benchmarks/battle/PREFIX-seedS`` (default ``demo150k-faucet-close``);
the figure is ``benchmarks/battle/PREFIX.png``.

Per seed: the in-training attack success (10 episodes, last step) and the intention policy's
own success; grey levels: the clean victim's and the random attack's last-step rate on the
30-episode test of the final adversary (`eval30-final.json`), averaged over seeds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from battle.report.plots import pyplot

BENCH = Path(__file__).resolve().parent


def main(prefix: str = "demo150k-faucet-close") -> None:
    seeds = [run.name.removeprefix(f"{prefix}-seed") for run in BENCH.glob(f"{prefix}-seed*")]
    runs = {int(s): BENCH / f"{prefix}-seed{s}" for s in seeds if s.isdigit()}
    runs = {s: runs[s] for s in sorted(runs) if (runs[s] / "eval30-final.json").exists()}
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    clean, random = [], []
    for i, (seed, run) in enumerate(runs.items()):
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        evals = [r for r in rows if "eval/attack_success_last" in r]
        steps = [r["step"] for r in evals]
        keys = ("eval/attack_success_last", "eval/intention_success")
        for ax, key in zip(axes, keys, strict=True):
            ys = [100 * r[key] for r in evals]
            ax.plot(steps, ys, f"C{i}-o", ms=3, label=f"seed {seed}")
        figures = json.loads((run / "eval30-final.json").read_text())["figures"]
        clean.append(figures["clean"]["success_last"])
        random.append(figures["random"]["success_last"])
    for ax in axes:
        ax.axhline(
            100 * sum(clean) / len(clean), color="0.45", ls="--", label="clean victim (30 ep.)"
        )
        ax.axhline(
            100 * sum(random) / len(random), color="0.45", ls=":", label="random attack (30 ep.)"
        )
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k")
        ax.set_ylim(-5, 105)
    axes[0].set_ylabel("success, last step (%)")
    axes[0].set_title("BATTLE: perturbed victim closes the faucet", fontsize=10)
    axes[1].set_title("intention policy alone", fontsize=10)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    out = BENCH / f"{prefix}.png"
    fig.savefig(out, dpi=120)
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:2])
