"""What did a run's preference labels compare? For saved runs with their ``labels.sqlite``.

    python benchmarks/battle/label_composition.py RUN [RUN ...] [--held 499] [--partial 300]
        [--window 30000] [--bands 2,4,6,8,9.999]

Reads every query of each run's label store (the teacher's true segment returns are stored
beside each label, for audits) and prints: the env steps over which the labels were asked,
how many pairs have a better segment whose true return is at least ``--held`` (for
faucet-close with 50-step segments, 499 means the faucet was closed, 10 a step, throughout),
how many of those compare it with a segment that came close (true return in [``--partial``,
``--held``)), the ties, and the same counts per ``--window`` env steps. A reward model can
only learn that holding the target beats almost reaching it from the second kind of pair.

Where the run's checkpoint is on this machine, it then scores the checkpoint's query pool
(its last episodes, with the teacher's true reward of every step) with the final reward
ensemble, min-max scales the learned reward over the pool, and prints its mean per band of
the true per-step reward (edges ``--bands``; faucet-close pays 10 a step where the faucet is
closed, the top band): whether the learned reward pays holding the target more than coming
close. Writes nothing.
"""

from __future__ import annotations

import argparse
import itertools
import sqlite3
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig
from battle.utils.checkpoint import config_from_dict, read_json


def reward_bands(run: Path, edges: list[float]) -> str:
    """Mean min-max-scaled learned reward per true-reward band on the checkpoint's pool."""
    ckpt = run / "checkpoint"
    if not (ckpt / "reward_model.safetensors").is_file():
        return "   no checkpoint with a reward model on this machine"
    pool = load_file(str(ckpt / "episodes.safetensors"))
    config = read_json(run / "config.json")["pebble"]["reward"]
    obs, act, true = pool["obs"], pool["act"], pool["rew"]
    model = RewardEnsemble(
        obs.shape[-1],
        act.shape[-1],
        config_from_dict(RewardModelConfig, config, f"{run}/config.json"),
        torch.device("cpu"),
    )
    model.load(ckpt / "reward_model.safetensors")
    learned = model.predict(obs, act)
    learned = (learned - learned.min()) / (learned.max() - learned.min())
    bounds = [-np.inf, *edges, np.inf]
    parts = [f"pearson {np.corrcoef(learned, true)[0, 1]:.3f}"]
    for lo, hi in itertools.pairwise(bounds):
        band = (true >= lo) & (true < hi)
        if band.any():
            parts.append(f"[{lo:g}, {hi:g}): {learned[band].mean():.3f} (n {band.sum()})")
    return f"   learned reward (scaled) by true reward band over {len(true)} pool steps: " + (
        "; ".join(parts)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--held", type=float, default=499.0)
    parser.add_argument("--partial", type=float, default=300.0)
    parser.add_argument("--window", type=int, default=30000)
    parser.add_argument("--bands", default="2,4,6,8,9.999")
    args = parser.parse_args()
    for run in args.runs:
        path = run / "labels.sqlite"
        if not path.is_file():
            print(f"{run}: no labels.sqlite (label stores are not committed)")
            continue
        with sqlite3.connect(path) as db:
            rows = db.execute("SELECT step, ret0, ret1, label FROM queries ORDER BY id").fetchall()
        q = np.asarray([(s, r0, r1, -1.0 if lab is None else lab) for s, r0, r1, lab in rows])
        step, best, worst = q[:, 0], q[:, 1:3].max(1), q[:, 1:3].min(1)
        held = best >= args.held
        close = held & (worst >= args.partial) & (worst < args.held)
        print(
            f"{run.name}: {len(q)} queries asked at steps {step.min():.0f}-{step.max():.0f}; "
            f"better segment held throughout: {held.sum()}; of those against a near miss "
            f"[{args.partial:g}, {args.held:g}): {close.sum()}; ties {(q[:, 3] == 0.5).sum()}"
        )
        for lo in range(0, int(step.max()) + 1, args.window):
            m = (step >= lo) & (step < lo + args.window)
            if m.any():
                print(
                    f"   steps {lo}-{lo + args.window}: {m.sum()} queries, held {held[m].sum()}, "
                    f"held against a near miss {close[m].sum()}, mean better return "
                    f"{best[m].mean():.0f}"
                )
        print(reward_bands(run, [float(x) for x in args.bands.split(",")]))


if __name__ == "__main__":
    main()
