"""Export the intention policy a BATTLE run learned as a `battle pbrl`-style run folder, so a
new attack can take it as a fixed target (`--intention pretrained --intention-run OUT`).

    python benchmarks/battle/export_intention.py BATTLE_RUN OUT [--checkpoint SNAPSHOT]

Copies the SAC weights (actor, critics, temperature) of the run's final checkpoint, or of a
snapshot folder, with the run's scenario, its PEBBLE config and its label count. Used to ask
whether the same learned target, fixed, can be imitated by the adversary under a different
inner loss, without re-learning it from preferences.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from battle.utils.checkpoint import read_json, write_json

SAC_FILES = ("actor", "critic", "critic_target", "alpha")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--checkpoint", type=Path, default=None)
    args = parser.parse_args()
    ckpt = args.checkpoint or args.run / "checkpoint"
    missing = [n for n in SAC_FILES if not (ckpt / f"{n}.safetensors").is_file()]
    if missing:
        raise SystemExit(f"{ckpt} lacks {', '.join(missing)}: not a BATTLE checkpoint")
    target = args.out / "checkpoint"
    target.mkdir(parents=True, exist_ok=True)
    for name in SAC_FILES:
        shutil.copyfile(ckpt / f"{name}.safetensors", target / f"{name}.safetensors")
    write_json(target / "state.json", {"exported_from": str(ckpt)})
    shutil.copyfile(args.run / "scenario.json", args.out / "scenario.json")
    write_json(args.out / "config.json", read_json(args.run / "config.json")["pebble"])
    labels = int(read_json(args.run / "summary.json").get("labels", 0))
    write_json(args.out / "summary.json", {"labelled": labels, "exported_from": str(ckpt)})
    print(f"wrote {args.out} ({labels} labels, weights of {ckpt})")


if __name__ == "__main__":
    main()
