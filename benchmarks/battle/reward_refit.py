"""Could the same labels give a sharper reward? Refit a BATTLE run's reward model offline.

    python benchmarks/battle/reward_refit.py RUN --snapshots 100000 140000
        [--hidden 64,64,64 128,128,128] [--epochs 200] [--episodes 10] [--seed 3000]

Loads every label of the run (``labels.sqlite``), holds out a random tenth, and trains a
fresh reward ensemble per ``--hidden`` variant on the rest for ``--epochs`` passes (no early
stop). Each model, and the run's own final one, is scored on the held-out labels and on
rollouts of the intention policies of ``--snapshots`` (deterministic, cached in /tmp): the
Pearson correlation of learned and true target reward per step, and the mean learned reward
on states where the target holds against those where it does not (the contrast the intention
policy is trained on). Training is single-threaded and deterministic in ``--seed``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from battle.attacks.saved import load_attack, load_intention, snapshot_folder
from battle.preferences.intention import pearson
from battle.preferences.labels import LabelledPairs, LabelStore
from battle.preferences.losses import preference_correct
from battle.preferences.reward_model import RewardEnsemble, RewardModelConfig
from battle.utils.checkpoint import config_from_dict, read_json
from battle.utils.runs import latest_checkpoint


def rollouts(run: Path, step: int, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """States, actions, true target rewards, success flags and episode numbers of every step
    of a snapshot's intention policy, deterministic (cached in /tmp)."""
    cache = Path(f"/tmp/rollouts-{run.name}-{step}-{episodes}-{seed}-v2.npz")
    if cache.is_file():
        return dict(np.load(cache))
    scenario, victim, _ = load_attack(run)
    agent, own = load_intention(
        run, victim.obs_dim, victim.act_dim, snapshot_folder(run, step), victim=victim
    )
    if not own:
        raise SystemExit(f"snapshot {step} holds no intention actor")
    env = scenario.make_env(seed)
    obs_l, act_l, rew_l, ok_l, ep_l = [], [], [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        while True:
            action = agent.act(obs, deterministic=True).astype(np.float32)
            obs_l.append(np.asarray(obs, dtype=np.float32))
            act_l.append(action)
            obs, reward, terminated, truncated, info = env.step(action.astype(float))
            rew_l.append(float(info.get("target_reward", reward)))
            ok_l.append(bool(info.get("target_success", info.get("success", False))))
            ep_l.append(ep)
            if terminated or truncated:
                break
    env.close()
    data = {
        "obs": np.stack(obs_l),
        "act": np.stack(act_l),
        "rew": np.asarray(rew_l),
        "ok": np.asarray(ok_l),
        "episode": np.asarray(ep_l),
    }
    np.savez(cache, **data)
    return data


def held_out_accuracy(model: RewardEnsemble, data: LabelledPairs) -> float:
    with torch.no_grad():
        r0 = torch.as_tensor(model.predict(data.obs0, data.act0).sum(-1))
        r1 = torch.as_tensor(model.predict(data.obs1, data.act1).sum(-1))
    correct, counted = preference_correct(r0, r1, torch.as_tensor(data.label))
    return float(correct) / max(float(counted), 1.0)


def report(name: str, model: RewardEnsemble, test: LabelledPairs, rolls: dict) -> None:
    cells = [f"{name:22s} held-out acc {held_out_accuracy(model, test):.3f}"]
    for step, r in rolls.items():
        learned = model.predict(r["obs"], r["act"])
        ok = r["ok"].astype(bool)
        h = learned[ok].mean() if ok.any() else float("nan")
        n = learned[~ok].mean() if (~ok).any() else float("nan")
        cells.append(f"{step}: r {pearson(learned, r['rew']):.3f} held {h:.3f} not {n:.3f}")
    print(" | ".join(cells), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--snapshots", type=int, nargs="+", required=True)
    parser.add_argument("--hidden", nargs="+", default=["64,64,64", "128,128,128"])
    parser.add_argument("--epochs", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=3000)
    args = parser.parse_args()
    torch.set_num_threads(1)

    pebble = read_json(args.run / "config.json")["pebble"]
    config = config_from_dict(RewardModelConfig, pebble["reward"], f"{args.run}/config.json")
    _, victim, _ = load_attack(args.run)
    store = LabelStore(
        args.run,
        victim.obs_dim,
        victim.act_dim,
        pebble["segment"],
        pebble["max_feedback"],
        pebble["queries_per_round"],
    )
    labels = store.labelled()
    store.close()
    rng = np.random.default_rng(args.seed)
    test_mask = rng.random(len(labels.label)) < 0.1
    train = LabelledPairs(*(x[~test_mask] for x in labels))
    test = LabelledPairs(*(x[test_mask] for x in labels))
    print(f"{len(train.label)} training labels, {len(test.label)} held out")
    rolls = {s: rollouts(args.run, s, args.episodes, args.seed) for s in args.snapshots}
    for s, r in rolls.items():
        print(f"snapshot {s}: {len(r['ok'])} steps, target holds on {r['ok'].mean():.2f}")

    ckpt = latest_checkpoint(args.run)
    assert ckpt is not None
    own = RewardEnsemble(victim.obs_dim, victim.act_dim, config, torch.device("cpu"))
    own.load(ckpt / "reward_model.safetensors")
    report("run's own (in sample)", own, test, rolls)
    for hidden in args.hidden:
        widths = tuple(int(w) for w in hidden.split(","))
        cfg = replace(config, hidden=widths, max_epochs=args.epochs, stop_accuracy=1.01)
        gen = torch.Generator().manual_seed(args.seed)
        model = RewardEnsemble(victim.obs_dim, victim.act_dim, cfg, torch.device("cpu"), gen)
        stats = model.train(train, np.random.default_rng(args.seed))
        report(f"{hidden} x{args.epochs} (acc {stats['accuracy']:.3f})", model, test, rolls)


if __name__ == "__main__":
    main()
