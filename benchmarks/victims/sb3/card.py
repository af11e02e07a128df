"""Import an SB3 model of ``train_sb3.py`` as a victim and write its card like the zoo's.

Own task and clean targets (``battle victim eval``, 50 episodes, env seed 1000), then the
white-box steering references of its opposite and manipulation scenarios (``battle steer
--write-card``, 30 episodes, the test protocol; the opposite one also on the arm alone,
``--loss-dims 0-2``, beside the card), and the training record, in
``DIR/victim/card.json``; each command's JSON output beside it in ``DIR``.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 python benchmarks/victims/sb3/card.py \
        benchmarks/victims/sb3/sac-window-close-s1 window-close
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from battle.envs.metaworld import OPPOSITE

BATTLE = str(Path(sys.executable).with_name("battle"))


def battle(out: Path, *args: str) -> dict[str, object]:
    """Run one battle command with --json; its output is also written to ``out``."""
    text = subprocess.run(
        [BATTLE, *args, "--json"], check=True, capture_output=True, text=True
    ).stdout
    out.write_text(text)
    return dict(json.loads(text))


def main(folder: Path, task: str) -> None:
    victim = folder / "victim"
    battle(folder / "import.json", "victim", "import", str(folder / "model.zip"),
           "--task", task, "--out", str(victim), "--force")  # fmt: skip
    ev = battle(folder / "eval.json", "victim", "eval", "--victim", str(victim), "--task", task,
                "--episodes", "50", "--no-progress")  # fmt: skip
    scenarios = [("manipulation", task)]
    if task in OPPOSITE:
        scenarios.insert(0, ("opposite", OPPOSITE[task]))
    for name, target in scenarios:
        battle(folder / f"steer-{name}.json", "steer", "--scenario", name, "--task", target,
               "--victim", str(victim), "--write-card", "--no-progress")  # fmt: skip
    if task in OPPOSITE:  # the expert objective on the arm alone (not in the card)
        battle(folder / "steer-opposite-arm.json", "steer", "--scenario", "opposite",
               "--task", OPPOSITE[task], "--victim", str(victim), "--loss-dims", "0-2",
               "--no-progress")  # fmt: skip
    card_path = victim / "card.json"
    card = json.loads(card_path.read_text()) if card_path.is_file() else {}
    train = json.loads((folder / "train.json").read_text())
    card.update(
        task=task,
        recipe="sb3-" + train["algo"],
        goal_visible=False,
        eval=ev["figures"],
        eval_command=f"battle victim eval --victim {victim} --task {task} --episodes 50",
        train=train,
    )
    card_path.write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2])
