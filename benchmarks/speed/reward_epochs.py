"""Do a label round's 30 reward epochs buy accuracy that fewer would not?

Replays a finished run's label rounds (its ``labels.sqlite``, in the order asked) into a fresh
reward ensemble of the run's own configuration, trained after each round for at most ``E``
epochs (the run's early stop kept), for each ``E`` given. Before a round is trained on, the
model is scored on that round's new labels, which it has not seen: the prequential accuracy
(hard labels predicted right) and the Pearson correlation of its segment returns with the true
ones the store keeps. Prints one line per ``E``: mean prequential accuracy and correlation over
rounds 2.., over the last half of the rounds, and the training seconds. Run with
``OMP_NUM_THREADS=1``.

    python benchmarks/speed/reward_epochs.py RUN [--epochs 3,10,30] [--seed 0] [--batch B --lr LR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sqlite3
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from battle.preferences.labels import FILE_NAME, LabelledPairs, LabelStore
from battle.preferences.losses import preference_accuracy
from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig


def load_rounds(run: Path) -> tuple[LabelledPairs, np.ndarray, np.ndarray]:
    """(labelled pairs, each one's round, their true segment returns (n, 2)) of ``run``."""
    config = json.loads((run / "config.json").read_text())["pebble"]
    with tempfile.TemporaryDirectory() as tmp:  # read a copy: the run's store stays untouched
        shutil.copy(run / FILE_NAME, Path(tmp) / FILE_NAME)
        db = sqlite3.connect(Path(tmp) / FILE_NAME)
        shape = json.loads(db.execute("SELECT value FROM meta WHERE key='shape'").fetchone()[0])
        db.close()
        store = LabelStore(
            Path(tmp),
            **shape,
            budget=config["max_feedback"],
            batch_size=config["queries_per_round"],
        )
        pairs = store.labelled()
        rows = [r for r in store.records() if r["label"] is not None]
        store.close()
    rounds = np.asarray([r["round"] for r in rows])
    returns = np.asarray([[r["ret0"], r["ret1"]] for r in rows], dtype=np.float64)
    return pairs, rounds, returns


def subset(pairs: LabelledPairs, mask: np.ndarray) -> LabelledPairs:
    return LabelledPairs(*(x[mask] for x in pairs))


@torch.no_grad()
def segment_returns(model: RewardEnsemble, obs: np.ndarray, act: np.ndarray) -> torch.Tensor:
    """``(n,)`` ensemble-mean summed reward of ``n`` segments."""
    rewards = model.member_rewards(torch.as_tensor(obs), torch.as_tensor(act))
    return rewards.sum(-1).mean(0)


def replay(run: Path, epochs: int, seed: int, batch: int = 0, lr: float = 0.0) -> dict[str, float]:
    """Prequential scores of the run's rounds with at most ``epochs`` epochs a round (and
    minibatches of ``batch`` pairs at learning rate ``lr``; 0: the run's own)."""
    pairs, rounds, returns = load_rounds(run)
    fields = json.loads((run / "config.json").read_text())["pebble"]["reward"]
    fields["hidden"] = tuple(fields["hidden"])
    config = replace(RewardModelConfig(**fields), max_epochs=epochs)
    config = replace(config, batch_size=batch or config.batch_size, lr=lr or config.lr)
    gen = torch.Generator().manual_seed(seed)
    model = RewardEnsemble(
        pairs.obs0.shape[-1], pairs.act0.shape[-1], config, torch.device("cpu"), gen
    )
    rng = np.random.default_rng(seed)
    acc, corr, spent = [], [], 0.0
    for r in sorted(set(rounds.tolist())):
        new = rounds == r
        if r != rounds.min():
            fresh = subset(pairs, new)
            ret0, ret1 = (
                segment_returns(model, o, a)
                for o, a in ((fresh.obs0, fresh.act0), (fresh.obs1, fresh.act1))
            )
            acc.append(preference_accuracy(ret0, ret1, torch.as_tensor(fresh.label)))
            pred = torch.stack([ret0, ret1], 1).numpy().ravel()
            corr.append(float(np.corrcoef(pred, returns[new].ravel())[0, 1]))
        start = time.perf_counter()
        model.train(subset(pairs, rounds <= r), rng)
        spent += time.perf_counter() - start
    half = len(acc) // 2
    return {
        "epochs": epochs,
        "batch": config.batch_size,
        "lr": config.lr,
        "rounds": len(acc) + 1,
        "accuracy": float(np.mean(acc)),
        "accuracy_last_half": float(np.mean(acc[half:])),
        "correlation": float(np.mean(corr)),
        "correlation_last_half": float(np.mean(corr[half:])),
        "train_s": spent,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--epochs", default="3,10,30")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=0, help="minibatch (0: the run's)")
    parser.add_argument("--lr", type=float, default=0.0, help="learning rate (0: the run's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    for e in (int(x) for x in args.epochs.split(",")):
        print(json.dumps(replay(args.run, e, args.seed, args.batch, args.lr)), flush=True)


if __name__ == "__main__":
    main()
