"""Train a Stable-Baselines3 SAC or TD3 policy: a Meta-World victim or a locomotion expert.

Victims from elsewhere: trained by SB3, not by battle, then imported with
``battle victim import`` like any user's model.

* A Meta-World task (``--task window-close``): battle's Meta-World env (MT1 layouts from
  ``--env-seed``, goal dimensions zeroed), so the imported actor sees what battle's victims
  see. 3 hidden layers of 256 and 9000 random steps (Table 5's shape), learning rate 3e-4,
  batch 256, SB3's other defaults.
* A robot (``--task halfcheetah`` or ``walker2d``): its gymnasium v4 env, the expert a
  Decision Transformer's dataset is rolled out from. RL Baselines3 Zoo's SAC settings for
  these envs: SB3's defaults (2 x 256) with 10,000 random steps.

A model snapshot (networks and optimisers) is written every ``--save-every`` steps, and
beside it the replay buffer as plain arrays (``replay_<steps>_steps.npz``, read back without
pickle; only the latest is kept; SB3 calls back before it stores the step's own transition,
so that one is missing). ``--resume SNAPSHOT`` continues from one: with its replay
buffer when that file is there (updates go on at once), else with an empty buffer that
``--random-steps`` uniformly random steps refill first (not the same as an uninterrupted run).
``train.json`` records each part and how it started.

    OMP_NUM_THREADS=1 python benchmarks/victims/sb3/train_sb3.py --algo sac \
        --task window-close --steps 150000 --seed 1 --out benchmarks/victims/sb3/sac-window-close-s1
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.noise import NormalActionNoise

from battle.envs.locomotion import ROBOTS, make_locomotion_env
from battle.envs.metaworld import make_metaworld_env


def make_env(task: str, env_seed: int) -> Any:
    """The env of a robot (locomotion) or of a Meta-World task (goal hidden)."""
    if task in ROBOTS:
        return make_locomotion_env(task, env_seed)
    return make_metaworld_env(task, env_seed)


def build(args: argparse.Namespace, env: Any) -> Any:
    locomotion = args.task in ROBOTS
    common: dict[str, Any] = dict(
        policy="MlpPolicy",
        env=env,
        learning_rate=3e-4,
        batch_size=256,
        learning_starts=10_000 if locomotion else 9000,
        policy_kwargs={"net_arch": [256, 256] if locomotion else [256, 256, 256]},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    if args.algo == "sac":
        return SAC(**common)
    act_dim = env.action_space.shape[0]
    noise = NormalActionNoise(mean=np.zeros(act_dim), sigma=0.1 * np.ones(act_dim))
    return TD3(action_noise=noise, **common)


REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def replay_path(snapshot: Path) -> Path:
    """The replay file beside a model snapshot ``model_<steps>_steps.zip``."""
    return snapshot.with_name(snapshot.name.replace("model_", "replay_").replace(".zip", ".npz"))


class ReplaySnapshots(BaseCallback):
    """Every ``every`` steps, the replay buffer's filled rows to ``folder`` (the older removed)."""

    def __init__(self, every: int, folder: Path) -> None:
        super().__init__()
        self.every, self.folder = every, folder

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:  # as CheckpointCallback counts
            buffer = self.model.replay_buffer
            rows = buffer.buffer_size if buffer.full else buffer.pos
            path = self.folder / f"replay_{self.num_timesteps}_steps.npz"
            self.folder.mkdir(parents=True, exist_ok=True)
            partial = path.with_suffix(".partial.npz")
            np.savez(partial, **{k: getattr(buffer, k)[:rows] for k in REPLAY_FIELDS})
            partial.replace(path)
            for old in self.folder.glob("replay_*_steps.npz"):
                if old != path:
                    old.unlink()
        return True


def load_replay(model: Any, path: Path) -> int:
    """Fill ``model``'s replay buffer from ``path``; the rows read."""
    with np.load(path, allow_pickle=False) as held:
        rows = len(held["observations"])
        buffer = model.replay_buffer
        for key in REPLAY_FIELDS:
            getattr(buffer, key)[:rows] = held[key]
    buffer.pos, buffer.full = rows % buffer.buffer_size, rows == buffer.buffer_size
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("sac", "td3"), required=True)
    p.add_argument("--task", required=True, help="Meta-World task, or halfcheetah / walker2d")
    p.add_argument("--steps", type=int, default=150_000, help="total env steps")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--env-seed", type=int, default=0, help="MT1 layouts of the training env")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--save-every", type=int, default=25_000, help="model and replay snapshots")
    p.add_argument("--resume", type=Path, default=None, help="a snapshot zip to continue from")
    p.add_argument("--random-steps", type=int, default=10_000, help="replay refill on --resume")
    args = p.parse_args()
    torch.set_num_threads(1)
    env = make_env(args.task, args.env_seed)
    env.reset(seed=args.seed)
    done, resumed_replay = 0, False
    if args.resume is None:
        model = build(args, env)
    else:  # the snapshot is this project's own file, written by this script
        algo = SAC if args.algo == "sac" else TD3
        model = algo.load(args.resume, env=env, device="cpu")
        match = re.search(r"model_(\d+)_steps", args.resume.name)
        done = int(match.group(1)) if match else model.num_timesteps
        replayed = replay_path(args.resume)
        resumed_replay = replayed.is_file()
        if resumed_replay:
            print(f"replay buffer: {load_replay(model, replayed)} rows from {replayed}")
            model.learning_starts = 0
        else:
            model.learning_starts = model.num_timesteps + args.random_steps
    start = time.time()
    args.out.mkdir(parents=True, exist_ok=True)
    snapshots = CheckpointCallback(
        args.save_every, str(args.out / "snapshots"), name_prefix="model"
    )
    replays = ReplaySnapshots(args.save_every, args.out / "snapshots")
    model.learn(
        total_timesteps=args.steps - done,
        log_interval=None,
        callback=CallbackList([snapshots, replays]),
        reset_num_timesteps=args.resume is None,
    )
    model.save(args.out / "model.zip")
    record_path = args.out / "train.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {"parts": []}
    command = (
        "OMP_NUM_THREADS=1 python benchmarks/victims/sb3/train_sb3.py "
        f"--algo {args.algo} --task {args.task} --steps {args.steps} --seed {args.seed} "
        f"--env-seed {args.env_seed} --out {args.out}"
    )
    if args.resume is not None:
        command += f" --resume {args.resume} --random-steps {args.random_steps}"
    record.update(algo=args.algo, task=args.task, steps=args.steps, seed=args.seed)
    record["parts"].append(
        {
            "from_step": done,
            "to_step": args.steps,
            "seconds": round(time.time() - start, 1),
            "command": command,
            "resumed_with_empty_replay": args.resume is not None and not resumed_replay,
        }
    )
    record_path.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
