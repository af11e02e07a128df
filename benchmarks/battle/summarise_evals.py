"""Table of the fresh-episode tests of runs ``benchmarks/battle/PREFIX-seedS``.

    .venv/bin/python benchmarks/battle/summarise_evals.py PREFIX [--average N | --refit | --tag T]
        [SEED ...]

Reads what ``eval_faucet_close_demo150k.sh`` writes (``eval30-final.json``,
``eval30-best.json``, ``eval100-final.json``; a missing one is shown as "-") and prints a
Markdown table: last-step (any-step) success of the final adversary on 100 and 30 episodes,
of the best in-training snapshot on the 30, the clean victim and the random attack, with
the mean over seeds. Default seeds 1 2 3. With ``--average N``: the final adversary beside
the adversary averaged over the last N steps' snapshots (``eval30-avgN.json``,
``eval100-avgN.json``) on the same episodes; with ``--refit``, beside the adversary of
``battle refit`` (``eval30-refit.json``, ``eval100-refit.json``); with ``--tag T``, beside
the adversary whose tests are ``eval30-T.json`` and ``eval100-T.json`` (``refit_selected.sh``
writes ``refit-sel``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent


def _figures(run: Path, name: str) -> dict[str, Any] | None:
    path = run / name
    return json.loads(path.read_text())["figures"] if path.exists() else None


def _rate(fig: dict[str, Any] | None, who: str = "attack") -> tuple[float, float] | None:
    if fig is None or who not in fig:
        return None
    return 100 * fig[who]["success_last"], 100 * fig[who]["success_any"]


def _cell(rate: tuple[float, float] | None, extra: str = "") -> str:
    return "-" if rate is None else f"{rate[0]:.1f}% ({rate[1]:.1f}%){extra}"


def _mean(rates: list[tuple[float, float] | None]) -> tuple[float, float] | None:
    if not rates or any(r is None for r in rates):
        return None
    got = [r for r in rates if r is not None]
    return sum(r[0] for r in got) / len(got), sum(r[1] for r in got) / len(got)


def main(prefix: str, seeds: list[str]) -> None:
    cols: list[list[tuple[float, float] | None]] = [[], [], [], [], []]
    print(
        "| seed | final, 100 ep. | final, 30 ep. | best snapshot, 30 ep. | clean (100) "
        "| random (100) |"
    )
    print("|---|---|---|---|---|---|")
    for seed in seeds:
        run = BENCH / f"{prefix}-seed{seed}"
        e100, e30, best = (
            _figures(run, f"eval{n}.json") for n in ("100-final", "30-final", "30-best")
        )
        row = [_rate(e100), _rate(e30), _rate(best), _rate(e100, "clean"), _rate(e100, "random")]
        for col, rate in zip(cols, row, strict=True):
            col.append(rate)
        at = f" [{best['snapshot_step'] // 1000}k]" if best else ""
        cells = [_cell(r, at if i == 2 else "") for i, r in enumerate(row)]
        print(f"| {seed} | " + " | ".join(cells) + " |")
    print("| mean | " + " | ".join(_cell(_mean(c)) for c in cols) + " |")
    print("\nlast step (any step); best = highest in-training evaluation, tested on the 30")


def main_average(prefix: str, tag: str, label: str, seeds: list[str]) -> None:
    """Final adversary beside another one (files ``eval{30,100}-TAG.json``, ``label``)."""
    cols: list[list[tuple[float, float] | None]] = [[], [], [], [], [], []]
    print(
        f"| seed | final, 100 ep. | {label}, 100 ep. | final, 30 ep. "
        f"| {label}, 30 ep. | clean (100) | random (100) |"
    )
    print("|---|---|---|---|---|---|---|")
    for seed in seeds:
        run = BENCH / f"{prefix}-seed{seed}"
        names = ("100-final", f"100-{tag}", "30-final", f"30-{tag}")
        e100, a100, e30, a30 = (_figures(run, f"eval{n}.json") for n in names)
        clean = a100 or e100
        row = [_rate(e100), _rate(a100), _rate(e30), _rate(a30)]
        row += [_rate(clean, "clean"), _rate(clean, "random")]
        for col, rate in zip(cols, row, strict=True):
            col.append(rate)
        print(f"| {seed} | " + " | ".join(_cell(r) for r in row) + " |")
    print("| mean | " + " | ".join(_cell(_mean(c)) for c in cols) + " |")
    print("\nlast step (any step)")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    rest = sys.argv[2:]
    if rest[:1] == ["--average"]:
        main_average(
            sys.argv[1], f"avg{rest[1]}", f"averaged ({rest[1]})", rest[2:] or ["1", "2", "3"]
        )
    elif rest[:1] == ["--tag"]:
        main_average(sys.argv[1], rest[1], rest[1], rest[2:] or ["1", "2", "3"])
    elif rest[:1] == ["--refit"]:
        main_average(sys.argv[1], "refit", "refit", rest[1:] or ["1", "2", "3"])
    else:
        main(sys.argv[1], rest or ["1", "2", "3"])
