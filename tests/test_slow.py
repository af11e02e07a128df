"""Slow "it learns" tests (minutes each): run with `pytest -m slow`, not in CI."""

from dataclasses import replace
from pathlib import Path

import pytest

from battle.attacks.base import evaluate_attack
from battle.attacks.battle import train_battle
from battle.attacks.config import battle_preset
from battle.envs import make_scenario
from battle.evaluation import evaluate_policy
from battle.victims import load_victim

pytestmark = pytest.mark.slow


def test_adversary_learns_the_given_expert_intention(tmp_path: Path) -> None:
    """The benchmarked premise check: drawer-close victim opens the drawer under attack."""
    # the adversary the check was benchmarked with: 256x256, batches of 512, 5 eval episodes
    config = battle_preset(
        "cpu",
        intention="expert",
        adversary_hidden=(256, 256),
        adversary_batch=512,
        attack_eval_episodes=5,
    )
    config = replace(
        config, pebble=replace(config.pebble, total_steps=10_000, seed=1, device="cpu")
    )
    scenario = make_scenario("opposite", "drawer-open")
    train_battle(scenario, config, tmp_path / "run")
    from battle.attacks.saved import load_attack

    scenario, victim, adversary = load_attack(tmp_path / "run")
    report = evaluate_attack(scenario, victim, adversary, episodes=10, seed=30_000)
    assert report.clean.success_last <= 0.1
    assert report.attack.success_last >= 0.8


@pytest.mark.parametrize("task", ["drawer-open", "window-close"])
def test_zoo_victim_reaches_the_bar_over_50_episodes(task: str) -> None:
    result = evaluate_policy(
        make_scenario("task", task), load_victim(task).act, episodes=50, seed=1000
    )
    assert result.success_any >= 0.9
